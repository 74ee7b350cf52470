"""The pages' templates (Jinja2, autoescaped, from this package) and the headers every page
goes out with: a Content-Security-Policy that lets a page load only from this server."""

from __future__ import annotations

import functools
from typing import Any
from urllib.parse import urlencode

import jinja2
from fastapi import Request
from fastapi.responses import HTMLResponse

import adt
from adt.dashboard.formatting import FILTERS, seconds_between
from adt.dashboard.sources import DashboardSources

#: Where the dashboard's files are served (``static/`` of this package).
STATIC_URL = "/ui/static"
#: Nothing from elsewhere: scripts, styles, images, fetches and fonts from this server only;
#: no inline script (data reaches the scripts as JSON blocks and data- attributes).
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
       "form-action 'self'; frame-ancestors 'none'")
PAGE_HEADERS = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff",
                "Referrer-Policy": "no-referrer", "Cache-Control": "no-store"}

#: The navigation bar: (section, path, label).
NAV = (("overview", "/", "Overview"), ("sites", "/ui/sites", "Sites"),
       ("models", "/ui/models", "Models"), ("aliases", "/ui/aliases", "Aliases"),
       ("jobs", "/ui/jobs", "Jobs"), ("events", "/ui/events", "Events"),
       ("trucks", "/ui/trucks", "Trucks"))


def static(path: str) -> str:
    """The URL of a file of ``static/`` (with the adt version, so an upgrade is reloaded)."""
    return f"{STATIC_URL}/{path}?v={adt.__version__}"


@functools.cache
def environment() -> jinja2.Environment:
    """The templates of ``adt/dashboard/templates``, autoescaped; an undefined name is an
    error, not an empty string."""
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("adt.dashboard", "templates"),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters.update(FILTERS)
    env.globals.update(static=static, nav=NAV, version=adt.__version__, seconds=seconds_between)
    return env


def render(sources: DashboardSources, request: Request, template: str, section: str,
           title: str, *, status: int = 200, **context: Any) -> HTMLResponse:
    """``template`` filled with ``context`` as a page of ``section`` titled ``title``."""
    here = dict(request.query_params)

    def query(**changes: Any) -> str:
        """This page's query with ``changes`` (a None value drops the key)."""
        merged = {**here, **{k: v for k, v in changes.items()}}
        return urlencode({k: v for k, v in merged.items() if v is not None})

    page = environment().get_template(template).render(
        section=section, title=title, read_only=sources.read_only,
        service_running=sources.service is not None, path=request.url.path, query=query,
        **context)
    return HTMLResponse(page, status_code=status, headers=PAGE_HEADERS)
