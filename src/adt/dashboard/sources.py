"""What the dashboard reads: the served registry, the training service when it runs, the
workspace's datasets (for the plots), and whether the server takes tokens at all."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from adt.registry import LocalRegistry

if TYPE_CHECKING:  # the service's module loads the training code: never imported here
    from adt.service import TrainingService


@dataclass(frozen=True)
class DashboardSources:
    """The dashboard's data: the same objects the server's API routes read.

    Attributes
    ----------
    registry : the registry the server serves.
    service : the training service (``adt serve --service``), or None: its pages say it is
        not running.
    datasets : the workspace's datasets folder (``<home>/datasets``), where the plots read a
        version's drives; None or missing: no plots.
    read_only : the server was started without tokens, so every admin action is refused.
    """

    registry: LocalRegistry
    service: TrainingService | None = None
    datasets: Path | None = None
    read_only: bool = True
