"""adt.dashboard: the web UI of ``adt serve`` (``/``): server-rendered pages (Jinja2) of the
sites, models, aliases, jobs and events, read from the same registry and training service as
the HTTP API; interactive plots (uPlot, served from this package, no CDN); admin actions sent
by the page to the API with a token the visitor types (``docs/dashboard.md``).

:func:`mount_dashboard` adds the pages to a server's app; :func:`dashboard_app` makes a
registry's (or a training service's) app with them. Importing it never loads torch: the
service is used through the object the server already runs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from adt.lazy import attach

if TYPE_CHECKING:
    from adt.dashboard.app import dashboard_app, mount_dashboard
    from adt.dashboard.sources import DashboardSources

_EXPORTS = {
    "DashboardSources": "adt.dashboard.sources",
    "dashboard_app": "adt.dashboard.app",
    "mount_dashboard": "adt.dashboard.app",
}

__all__ = ["DashboardSources", "dashboard_app", "mount_dashboard"]

__getattr__, __dir__ = attach(__name__, _EXPORTS)
