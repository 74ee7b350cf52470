"""The fleet in the browser: the trucks page's table and plots of the telemetry the world's
trucks sent through the API, a site's rollout of a canary with its figures, and an admin
who stops it from the page (a visitor and a truck cannot), recorded with the token's name."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from adt.service.client import ServiceClient
from dashboard_world import CANARY, OTHER, TOKENS, Browser, World

pytestmark = pytest.mark.xdist_group("dashboard")  # one world, one browser per run



def test_the_trucks_page_shows_each_trucks_telemetry(
        world: World, open_browser: Callable[..., Browser]) -> None:
    from playwright.sync_api import expect

    fleet = world.service.fleet
    drives = fleet.telemetry.drives(final=None)
    assert len(drives) == 9
    rollout = fleet.store.active("quarry")
    assert rollout is not None
    b = open_browser()
    page = b.page
    answer = page.goto(world.url + "/ui/trucks")
    assert answer is not None and answer.status == 200
    expect(page.locator("#trucks-count")).to_have_text("2 trucks, 9 drives")
    canary = page.locator(f"#trucks tr[data-truck={CANARY}]")
    expect(canary).to_contain_text("v2")
    expect(canary).to_contain_text("canary")
    expect(canary.locator("td.num").first).to_have_text("5")  # its drives, one not ended
    expect(canary.locator("td.num").last).to_have_text("4")
    expect(page.locator(f"#trucks tr[data-truck={OTHER}]")).to_contain_text(
        f"v{world.registry.aliases()['site-quarry']}")
    # the site's medians are over its model's ended drives, the canary's left out
    expect(page.locator("#site-medians tr[data-site=quarry] td.num").first).to_have_text("6")
    expect(page.locator(f"#rollouts tr[data-rollout='{rollout.id}']")).to_contain_text("active")
    for key in ("discrepancy_rms_rad", "lat_err_rms_m", "outside_share"):
        expect(page.locator(f"#fleet-{key}")).to_have_attribute("data-drawn", "9")
    # one line per truck, drawn at its drives, and the plots zoom together
    series = page.evaluate("window.adtCharts().filter(c => c.syncGroup === 'fleet')"
                           ".map(c => c.series.map(s => s.label))")
    assert len(series) == 3 and series[0][1:] == [f"{CANARY} (quarry)", f"{OTHER} (quarry)"]
    over = page.locator("#fleet-discrepancy_rms_rad .u-over")
    box = over.bounding_box()
    assert box is not None
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + 0.1 * box["width"], y)
    page.mouse.down()
    page.mouse.move(box["x"] + 0.6 * box["width"], y, steps=5)
    page.mouse.up()
    spans = page.evaluate("window.adtCharts().filter(c => c.syncGroup === 'fleet')"
                          ".map(c => [c.scales.x.min, c.scales.x.max])")
    assert spans[0] == spans[1] == spans[2] and spans[0][1] - spans[0][0] < 6 * 3600
    page.mouse.dblclick(box["x"] + 0.4 * box["width"], y)
    b.shot("trucks")

    page.goto(world.url + "/ui/trucks?site=badunits")
    expect(page.locator("#no-telemetry")).to_contain_text("No telemetry yet from badunits")
    answer = page.goto(world.url + "/ui/trucks?site=nowhere")
    assert answer is not None and answer.status == 400

    page.goto(world.url + "/ui/sites")
    expect(page.locator("#sites tr[data-site=quarry]")).to_contain_text(
        f"rollout {rollout.id} active to {CANARY}")
    page.goto(world.url + "/ui/sites/quarry")
    row = page.locator(f"#site-rollouts tr[data-rollout='{rollout.id}']")
    expect(row).to_contain_text("v2 on site-quarry-canary")
    expect(row).to_contain_text(CANARY)
    expect(row).to_contain_text("of 10 canary drives ended")
    expect(row.locator("button[data-action=stop-rollout]")).to_be_visible()
    row.scroll_into_view_if_needed()
    b.shot("site-rollout", full_page=False)
    assert b.errors == [] and b.outside_loopback() == []


def test_an_admin_stops_a_rollout_and_nobody_else_can(
        world: World, open_browser: Callable[..., Browser]) -> None:
    from playwright.sync_api import expect

    fleet = world.service.fleet
    reg = world.registry
    rollout = fleet.store.active("quarry")
    assert rollout is not None and rollout.incumbent is not None
    assert reg.aliases()["site-quarry-canary"] == 2
    site = world.url + "/ui/sites/quarry"
    button = f"#site-rollouts tr[data-rollout='{rollout.id}'] button[data-action=stop-rollout]"
    try:
        visitor = open_browser()
        visitor.page.goto(site)
        visitor.page.click(button)
        expect(visitor.page.locator("#toast")).to_contain_text("refused, 401")
        truck = open_browser()
        truck.use_token(world.url, CANARY)
        truck.page.goto(site)
        truck.page.click(button)
        expect(truck.page.locator("#toast")).to_contain_text("403")
        assert fleet.store.rollout(rollout.id).state == "active"

        admin = open_browser()
        admin.use_token(world.url, "lead")
        admin.page.goto(site)
        with admin.page.expect_navigation():  # done: the page shows it again
            admin.page.click(button)
            expect(admin.page.locator("#toast")).to_contain_text(
                f"rollout {rollout.id} is stopped")
        row = admin.page.locator(f"#site-rollouts tr[data-rollout='{rollout.id}']")
        expect(row.locator(".badge.stopped")).to_have_text("stopped")
        expect(row).to_contain_text(f"lead: rollout {rollout.id} stopped")
        expect(row.locator("button")).to_have_count(0)
        stopped = fleet.store.rollout(rollout.id)
        assert stopped.state == "stopped" and stopped.reason is not None
        assert stopped.reason.startswith("lead: ")
        move = reg.alias_history("site-quarry-canary")[-1]
        assert move.to_version == int(rollout.incumbent[1:])  # the canary trucks are back
        assert move.who.startswith(f"lead: rollout {rollout.id} stopped")
        assert move.token == "lead"  # the token that authorised it, as an alias move's
        (event,) = [e for e in world.service.db.latest_events(20)
                    if e.kind == "rollout.stopped" and e.subject["rollout"] == rollout.id]
        assert event.subject["who"] == "lead"
        row.scroll_into_view_if_needed()
        admin.shot("rollout-stopped", full_page=False)
        for b in (visitor, truck, admin):
            assert b.errors == [] and b.outside_loopback() == []
    finally:  # the world keeps an active rollout of v2 for the other tests
        if fleet.store.active("quarry") is None:
            ServiceClient(world.url, TOKENS["lead"]).start_rollout(
                "quarry", "v2", [CANARY], who="lead: v2 to one truck again")
