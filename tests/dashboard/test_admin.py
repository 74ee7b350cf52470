"""Admin actions from the page, through the API with the token typed into it: an admin
promotes a version and rolls it back, recorded with the token's name; a visitor, a truck's
token and a training token are refused with the API's answer and nothing moves; a job is
cancelled and queued again from its page; the token stays in the tab."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from adt.service.client import ServiceClient
from dashboard_world import TOKENS, Browser, Idle, World

pytestmark = pytest.mark.xdist_group("dashboard")  # one world, one browser per run



def _move(b: Browser, url: str, alias: str, who: str = "") -> None:
    b.page.goto(url)
    b.page.fill("#move-form input[name=alias]", alias)
    if who:
        b.page.fill("#move-form input[name=who]", who)
    b.page.click("#move-button")


def test_an_admin_promotes_a_version_and_nobody_else_can(
        world: World, open_browser: Callable[..., Browser]) -> None:
    from playwright.sync_api import expect

    reg = world.registry
    assert reg.aliases()["production"] == 1
    moves = len(reg.alias_history("production"))
    v2 = world.url + "/ui/models/v2"

    visitor = open_browser()
    _move(visitor, v2, "production")
    expect(visitor.page.locator("#toast")).to_contain_text("refused, 401: a bearer token is needed")
    truck = open_browser()
    truck.use_token(world.url, "truck-07")
    _move(truck, v2, "production")
    expect(truck.page.locator("#toast")).to_contain_text("403: token 'truck-07' (read) may not")
    depot = open_browser()
    depot.use_token(world.url, "depot")
    _move(depot, v2, "production")
    expect(depot.page.locator("#toast")).to_contain_text("admin only")
    depot.shot("refused")
    assert reg.aliases()["production"] == 1 and len(reg.alias_history("production")) == moves

    admin = open_browser()
    admin.use_token(world.url, "lead")
    with admin.page.expect_navigation():  # done: the page shows it again
        _move(admin, v2, "production", who="lead: the canary drove well")
        expect(admin.page.locator("#toast")).to_contain_text("production now points at v2")
    expect(admin.page.locator("#version-title")).to_contain_text("production")
    assert reg.aliases()["production"] == 2
    last = reg.alias_history("production")[-1]
    assert (last.from_version, last.to_version, last.who, last.token) == (
        1, 2, "lead: the canary drove well", "lead")

    # the history shows it; rolled back from the alias's page
    admin.page.goto(world.url + "/ui/aliases/production")
    first = admin.page.locator("#history tr").nth(1)
    expect(first).to_contain_text("lead: the canary drove well")
    expect(admin.page.locator("#alias-current")).to_have_text("v2")
    admin.shot("alias-promoted")
    admin.page.fill("#rollback-who", "lead: back for now")
    with admin.page.expect_navigation():
        admin.page.click("button[data-action=move-alias][data-ref=v1]")
    expect(admin.page.locator("#alias-current")).to_have_text("v1")
    assert reg.aliases()["production"] == 1
    back = reg.alias_history("production")[-1]
    assert (back.from_version, back.to_version, back.token) == (2, 1, "lead")

    # the token was kept in this tab's session storage only, never in a cookie
    assert admin.page.evaluate("window.localStorage.length") == 0
    assert admin.page.context.cookies() == []
    stored = admin.page.evaluate("window.sessionStorage.getItem('adt-dashboard-token')")
    assert stored == TOKENS["lead"]
    other_tab = admin.page.context.new_page()
    other_tab.goto(world.url + "/")
    expect(other_tab.locator("#token-state")).to_have_text("read-only")
    for b in (visitor, truck, depot, admin):
        assert b.errors == [] and b.outside_loopback() == []


def test_a_move_the_page_did_not_see_coming_is_refused(
        world: World, open_browser: Callable[..., Browser]) -> None:
    """The page moves an alias only if it is still where the page saw it (compare-and-set):
    moved meanwhile by someone else, the move is refused and says so."""
    from playwright.sync_api import expect

    reg = world.registry
    admin = open_browser()
    admin.use_token(world.url, "lead")
    admin.page.goto(world.url + "/ui/models/v3")
    reg.set_alias("v2", "site-quarry-canary", who="someone else")  # where it is already
    reg.set_alias("v3", "site-quarry-canary", who="someone else")
    try:
        admin.page.fill("#move-form input[name=alias]", "site-quarry-canary")
        admin.page.click("#move-button")
        expect(admin.page.locator("#toast")).to_contain_text("409")
        assert reg.alias_history("site-quarry-canary")[-1].who == "someone else"
    finally:
        reg.set_alias("v2", "site-quarry-canary", who="lead")


def test_an_admin_cancels_and_retries_a_job_and_a_visitor_cannot(
        idle_service: Idle, drives: dict[str, Path],
        open_browser: Callable[..., Browser]) -> None:
    from playwright.sync_api import expect

    receipt = ServiceClient(idle_service.url, TOKENS["depot"]).push(drives["quarry"], "quarry")
    job = receipt.job
    assert job is not None
    page_url = f"{idle_service.url}/ui/jobs/{job}"
    db = idle_service.service.db

    visitor = open_browser()
    visitor.page.goto(page_url)
    expect(visitor.page.locator("#job-state")).to_have_text("queued")
    visitor.page.click("#cancel-button")
    expect(visitor.page.locator("#toast")).to_contain_text("401")
    truck = open_browser()
    truck.use_token(idle_service.url, "truck-07")
    truck.page.goto(page_url)
    truck.page.click("#cancel-button")
    expect(truck.page.locator("#toast")).to_contain_text("403")
    assert db.job(job).state == "queued"

    admin = open_browser()
    admin.use_token(idle_service.url, "lead")
    admin.page.goto(page_url)
    with admin.page.expect_navigation():  # done: the page shows it again
        admin.page.click("#cancel-button")
        expect(admin.page.locator("#toast")).to_contain_text(f"job {job} is cancelled")
    expect(admin.page.locator("#job-state")).to_have_text("cancelled")
    expect(admin.page.locator("#job-log")).to_contain_text("cancelled by token 'lead'")
    expect(admin.page.locator("#cancel-button")).to_be_hidden()
    assert db.job(job).state == "cancelled"
    admin.shot("job-cancelled")
    with admin.page.expect_navigation():
        admin.page.click("#retry-button")
        expect(admin.page.locator("#toast")).to_contain_text(f"job {job} is queued")
    expect(admin.page.locator("#job-state")).to_have_text("queued")
    expect(admin.page.locator("#job-log")).to_contain_text("queued again by token 'lead'")
    assert db.job(job).state == "queued"
    for b in (visitor, truck, admin):
        assert b.errors == [] and b.outside_loopback() == []
