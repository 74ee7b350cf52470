"""The model-training service behind ``adt serve --service``: recordings in (pushed or
dropped), durable jobs (ingest per recording, retrain per site) run on the executor seam,
each site's retraining policy, events and signed webhooks, rollouts and trucks' telemetry.

Public names are loaded on first use (the HTTP app's FastAPI only when asked for).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.service.app import create_service_app
    from adt.service.client import LocalService, ServiceClient, wait_for
    from adt.service.db import ServiceDb
    from adt.service.records import (
        FINAL_STATES,
        Event,
        EventKind,
        Job,
        JobState,
        Recording,
        SiteStatus,
    )
    from adt.service.rollouts import Rollout
    from adt.service.runner import TrainingService
    from adt.service.telemetry import DrivePoint, TruckSummary
    from adt.service.watch import DropFolder
    from adt.service.webhooks import WebhookDispatcher, load_webhooks

_EXPORTS = {
    "DrivePoint": "adt.service.telemetry",
    "DropFolder": "adt.service.watch",
    "Event": "adt.service.records",
    "EventKind": "adt.service.records",
    "FINAL_STATES": "adt.service.records",
    "Job": "adt.service.records",
    "JobState": "adt.service.records",
    "LocalService": "adt.service.client",
    "Recording": "adt.service.records",
    "Rollout": "adt.service.rollouts",
    "ServiceClient": "adt.service.client",
    "ServiceDb": "adt.service.db",
    "SiteStatus": "adt.service.records",
    "TrainingService": "adt.service.runner",
    "TruckSummary": "adt.service.telemetry",
    "WebhookDispatcher": "adt.service.webhooks",
    "create_service_app": "adt.service.app",
    "load_webhooks": "adt.service.webhooks",
    "wait_for": "adt.service.client",
}

__all__ = [
    "FINAL_STATES",
    "DrivePoint",
    "DropFolder",
    "Event",
    "EventKind",
    "Job",
    "JobState",
    "LocalService",
    "Recording",
    "Rollout",
    "ServiceClient",
    "ServiceDb",
    "SiteStatus",
    "TrainingService",
    "TruckSummary",
    "WebhookDispatcher",
    "create_service_app",
    "load_webhooks",
    "wait_for",
]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
