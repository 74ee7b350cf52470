"""Every page of the dashboard in headless Chromium against the served world: the right
content, a screenshot each, plots that zoom, a tablet's width, nothing fetched from outside
127.0.0.1; and a plain `adt serve` (no service, no tokens) saying what it lacks."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from dashboard_world import Browser, World

pytestmark = pytest.mark.xdist_group("dashboard")  # one world, one browser per run


def _visit(b: Browser, url: str, status: int = 200) -> None:
    answer = b.page.goto(url)
    assert answer is not None and answer.status == status, (url, answer and answer.status)


def test_each_page_loads_with_its_content(world: World, open_browser: Callable[..., Browser]
                                          ) -> None:
    from playwright.sync_api import expect

    b = open_browser()
    page = b.page
    reg = world.registry
    versions = reg.list()
    assert [v.name for v in versions] == ["v1", "v2", "v3"]  # v3: the retrain's candidate
    retrain = world.service.db.job(world.jobs["retrain"])
    decision = world.service.site_status("quarry").last_decision
    assert decision is not None

    _visit(b, world.url + "/")
    expect(page.locator("h1")).to_have_text("Overview")
    expect(page.locator("#overview-models")).to_contain_text("3")
    expect(page.locator("#overview-aliases")).to_contain_text("site-quarry-canary")
    expect(page.locator("#overview-service")).to_contain_text("succeeded")
    b.shot("overview")

    _visit(b, world.url + "/ui/sites")
    row = page.locator("#sites tr[data-site=quarry]")
    expect(row).to_contain_text("site-quarry")
    expect(row).to_contain_text("site-quarry-canary")  # a canary shown as any alias
    expect(row).to_contain_text(decision["version"])
    expect(page.locator("#sites tr[data-site=badunits]")).to_contain_text("1")
    b.shot("sites")

    _visit(b, world.url + "/ui/sites/quarry")
    expect(page.locator("#site-title")).to_have_text("Site quarry")
    expect(page.locator("#decision-reason")).to_have_text(decision["reason"])
    expect(page.locator("#last-decision")).to_contain_text("lat_err_rms_m")  # closed loop
    expect(page.locator("#last-decision")).to_contain_text("alpha_mae_deg")
    expect(page.locator("#site-aliases")).to_contain_text("min_new_minutes")  # its policy
    rec = world.service.db.recordings("quarry")[0]
    expect(page.locator("#recordings")).to_contain_text(rec.id)
    datasets = page.locator("#datasets")
    expect(datasets).to_contain_text(world.dataset)
    expect(datasets.locator(".badge.ok")).to_have_count(1)  # its quality result
    b.shot("site")

    _visit(b, world.url + "/ui/sites/badunits")
    expect(page.locator("#recordings")).to_contain_text("rejected")
    b.shot("site-rejected")

    _visit(b, world.url + "/ui/models")
    expect(page.locator("#versions tr[data-version]")).to_have_count(3)
    expect(page.locator("#metric-chart canvas")).to_have_count(1)
    b.shot("models")
    _visit(b, world.url + "/ui/models?tag=stage%3Dcanary")
    expect(page.locator("#versions tr[data-version]")).to_have_count(1)
    expect(page.locator("#versions tr[data-version]")).to_have_attribute("data-version", "v2")

    _visit(b, world.url + "/ui/models/v1")
    expect(page.locator("#version-title")).to_contain_text("production")
    expect(page.locator("#version-title")).to_contain_text("site-quarry")
    mae = versions[0].metadata.validation_metrics["alpha_mae_deg"]
    expect(page.locator("#metrics")).to_contain_text(f"{mae:.4g}")
    expect(page.locator("#alpha-chart")).to_have_attribute("data-drawn", world.dataset)
    expect(page.locator("#vy-chart canvas")).to_have_count(1)
    expect(page.locator("#trace-note")).to_contain_text("inside its 95 % band")
    b.shot("version")

    _visit(b, world.url + f"/ui/models/{decision['version']}")
    expect(page.locator("#gate-decision")).to_contain_text("against v1")
    expect(page.locator("#metrics")).to_contain_text("lat_err_rms_m")
    b.shot("version-candidate")

    _visit(b, world.url + "/ui/compare?a=v1&b=v2")
    expect(page.locator("#compare-title")).to_have_text("v1 and v2")
    expect(page.locator("tr.differs", has_text="max_points")).to_have_count(1)
    expect(page.locator("#alpha-chart")).to_have_attribute("data-drawn", world.dataset)
    b.shot("compare")
    b.shot("compare-viewport", full_page=False)  # what a 1280x800 screen shows (README's)

    _visit(b, world.url + "/ui/aliases")
    for name in ("production", "site-quarry", "site-quarry-canary"):
        expect(page.locator(f"#aliases tr[data-alias='{name}']")).to_have_count(1)
    b.shot("aliases")
    _visit(b, world.url + "/ui/aliases/site-quarry")
    expect(page.locator("#history")).to_contain_text("lead")
    b.shot("alias")

    _visit(b, world.url + "/ui/jobs")
    for job_id in world.jobs.values():
        expect(page.locator(f"#jobs tr[data-job='{job_id}']")).to_have_count(1)
    b.shot("jobs")
    _visit(b, world.url + f"/ui/jobs/{retrain.id}")
    expect(page.locator("#job-state")).to_have_text("succeeded")
    expect(page.locator("#job-log")).to_contain_text(retrain.outputs["version"])
    b.shot("job")
    _visit(b, world.url + f"/ui/jobs/{world.jobs['rejected']}")
    expect(page.locator("#job-state")).to_have_text("failed")
    expect(page.locator("#retry-button")).to_be_visible()
    expect(page.locator("#cancel-button")).to_be_hidden()

    _visit(b, world.url + "/ui/events")
    for kind in ("recording.accepted", "recording.rejected", "dataset.created",
                 "retrain.decided"):
        expect(page.locator("#events")).to_contain_text(kind)
    b.shot("events")

    _visit(b, world.url + "/ui/trucks")
    expect(page.locator("#trucks tr[data-truck]")).to_have_count(2)  # tests/dashboard/test_fleet.py

    _visit(b, world.url + "/ui/models/v9", status=404)
    expect(page.locator("#error-message")).to_contain_text("v9")

    assert b.errors == []
    assert b.outside_loopback() == []
    assert any(u.endswith(".js?v=0.1.0") and "/ui/static/vendor/uplot/" in u
               for u in b.requests), b.requests  # the plot library came from adt itself


def test_plots_zoom_together(world: World, open_browser: Callable[..., Browser]) -> None:
    """A drag across the alpha plot zooms it and the lateral-velocity plot to that span; a
    double-click zooms out again."""
    from playwright.sync_api import expect

    b = open_browser()
    _visit(b, world.url + "/ui/models/v2")
    expect(b.page.locator("#alpha-chart")).to_have_attribute("data-drawn", world.dataset)

    def spans() -> list[list[float]]:
        return b.page.evaluate(
            "window.adtCharts().filter(c => c.syncGroup === 'trace')"
            ".map(c => [c.scales.x.min, c.scales.x.max])")

    full = spans()
    assert len(full) == 2 and full[0] == full[1]
    over = b.page.locator("#alpha-chart .u-over")
    over.scroll_into_view_if_needed()
    box = over.bounding_box()
    assert box is not None
    y = box["y"] + box["height"] / 2
    b.page.mouse.move(box["x"] + 0.3 * box["width"], y)
    b.page.mouse.down()
    b.page.mouse.move(box["x"] + 0.5 * box["width"], y, steps=5)
    b.page.mouse.up()
    zoomed = spans()
    width = full[0][1] - full[0][0]
    assert zoomed[0] == pytest.approx(zoomed[1])
    assert 0.1 * width < zoomed[0][1] - zoomed[0][0] < 0.3 * width
    assert zoomed[0][0] == pytest.approx(full[0][0] + 0.3 * width, abs=0.05 * width)
    b.shot("version-zoomed")
    b.page.mouse.dblclick(box["x"] + 0.4 * box["width"], y)
    assert spans()[0] == pytest.approx(full[0])
    assert b.errors == [] and b.outside_loopback() == []


@pytest.mark.parametrize("path", ["/ui/models/v1", "/ui/sites/quarry", "/ui/jobs", "/ui/trucks"])
def test_a_tablet_needs_no_sideways_scrolling(world: World,
                                              open_browser: Callable[..., Browser],
                                              path: str) -> None:
    """At 768x1024 the page fits the width (wide tables scroll inside their box)."""
    b = open_browser(768, 1024)
    _visit(b, world.url + path)
    b.page.wait_for_load_state("networkidle")
    overflow = b.page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert overflow <= 0
    b.shot("tablet" + path.replace("/", "-"))
    assert b.errors == [] and b.outside_loopback() == []


def test_a_plain_serve_says_the_service_is_not_running(
        world: World, open_browser: Callable[..., Browser]) -> None:
    """`adt serve` without --service and without --tokens: models and aliases are there, the
    service's pages say it is not running, and a change is refused as read-only."""
    from playwright.sync_api import expect

    from adt.dashboard import dashboard_app
    from adt.registry.server import BackgroundServer

    server = BackgroundServer(world.registry, app=dashboard_app(
        world.registry, None, datasets=world.home / "datasets"))
    try:
        b = open_browser()
        for path in ("/ui/sites", "/ui/jobs", "/ui/events", f"/ui/jobs/{world.jobs['ingest']}"):
            _visit(b, server.url + path, status=503)
            expect(b.page.locator("#no-service")).to_contain_text(
                "The training service is not running")
        b.shot("plain-jobs")
        _visit(b, server.url + "/")
        expect(b.page.locator("#no-service")).to_contain_text("Not running")
        expect(b.page.locator("#read-only-notice")).to_be_visible()
        _visit(b, server.url + "/ui/models/v2")
        b.page.fill("#move-form input[name=alias]", "production")
        b.page.click("#move-button")
        expect(b.page.locator("#toast")).to_contain_text("403")
        expect(b.page.locator("#toast")).to_contain_text("read-only")
        assert world.registry.aliases()["production"] == 1
        assert b.errors == [] and b.outside_loopback() == []
    finally:
        server.stop()
