"""Child process of the concurrency and crash tests, run with ``runpy.run_path``.

The parent passes ``ROOT`` (registry folder or server URL; the token comes from
``ADT_REGISTRY_TOKEN``), ``INDEX`` (worker number) and ``START`` (an
event to wait for, or None) as ``init_globals``; running a file by path keeps the child free of
``sys.path`` tricks.
"""

from __future__ import annotations

from adt.registry import ModelMetadata, open_registry


def run(root: str, index: int, start: object) -> None:
    """Register one version whose artifact and metadata name this worker."""
    registry = open_registry(root)
    if start is not None:
        start.wait(30)  # type: ignore[attr-defined]
    metadata = ModelMetadata(
        method="exact", labels="truth", git_commit=None, extra={"worker": index}
    )
    registry.register({"weights.bin": f"worker {index}".encode(), "notes.json": b"{}"}, metadata)


if __name__ == "__main__":
    run(globals()["ROOT"], globals()["INDEX"], globals()["START"])
