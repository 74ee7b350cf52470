"""The model-training service behind ``adt serve --service``: recordings in (pushed or
dropped), durable jobs (ingest per recording, retrain per site) run on the executor seam,
each site's retraining policy, events and signed webhooks."""
