"""``adt serve --service``: the training service, its drop folder and webhooks started for
the server's lifetime (stopped in reverse order when it ends)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

from adt.registry import LocalRegistry, TokenStore


def start_service(stack: contextlib.ExitStack, home: Path, registry: LocalRegistry,
                  tokens: TokenStore | None, *, executor: str, workers: int,
                  ray_address: str | None, watch: Path | None, webhooks: Path | None,
                  max_object_bytes: int, max_recording_bytes: int, dashboard: bool = True
                  ) -> Any:
    """Start the service on ``home`` (its jobs on ``executor`` with ``workers``), the drop
    folder ``watch`` and the ``webhooks``; each is stopped by ``stack``. The app to serve
    (with the web UI unless ``dashboard`` is False)."""
    from adt.dashboard import dashboard_app
    from adt.service import (
        DropFolder,
        Event,
        TrainingService,
        WebhookDispatcher,
        create_service_app,
        load_webhooks,
    )
    from adt.workflows import make_executor

    hooks = load_webhooks(webhooks) if webhooks is not None else []
    dispatcher = WebhookDispatcher(hooks)
    pool = make_executor(executor, jobs=workers, ray_address=ray_address)
    stack.callback(pool.close)
    dispatcher.start()
    stack.callback(dispatcher.stop)

    def forward(ev: Event) -> None:
        dispatcher.send(ev.kind, f"evt-{ev.id}", ev.model_dump_json().encode())

    service = TrainingService(home, registry, pool, on_event=forward)
    service.start()
    stack.callback(service.stop)
    if watch is not None:
        drop = DropFolder(watch, service)
        drop.start()
        stack.callback(drop.stop)
    options = {"max_object_bytes": max_object_bytes, "max_recording_bytes": max_recording_bytes}
    if dashboard:
        return dashboard_app(registry, tokens, service=service, datasets=service.paths.datasets,
                             **options)
    return create_service_app(service, tokens, **options)
