"""A job's page while the job runs: opened while it waits, it follows the job to its end
without a reload (state, times, outputs, log lines as they are written)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from adt.service.client import ServiceClient
from dashboard_world import TOKENS, Browser, Idle

pytestmark = pytest.mark.xdist_group("dashboard")  # one world, one browser per run

_WATCH = """() => {
  const el = document.getElementById('job-state');
  window.seenStates = [el.textContent];
  new MutationObserver(() => {
    const s = el.textContent;
    if (window.seenStates[window.seenStates.length - 1] !== s) { window.seenStates.push(s); }
  }).observe(el, {childList: true, characterData: true, subtree: true});
  return performance.timeOrigin;
}"""


def test_the_job_page_updates_while_the_job_runs(
        idle_service: Idle, drives: dict[str, Path],
        open_browser: Callable[..., Browser]) -> None:
    from playwright.sync_api import expect

    receipt = ServiceClient(idle_service.url, TOKENS["depot"]).push(drives["quarry"], "quarry")
    job = receipt.job
    assert job is not None
    b = open_browser()
    b.page.goto(f"{idle_service.url}/ui/jobs/{job}")
    expect(b.page.locator("#job-state")).to_have_text("queued")
    expect(b.page.locator("#job-live")).to_have_text("updating")
    assert "rows" not in b.page.locator("#job-log").inner_text()
    document = b.page.evaluate(_WATCH)
    b.shot("job-queued")

    idle_service.start()  # the dispatcher takes the job to the (warm) worker
    expect(b.page.locator("#job-state")).to_have_text("succeeded", timeout=120_000)
    expect(b.page.locator("#job-log")).to_contain_text("attempt 1: started")
    done = idle_service.service.db.job(job)
    expect(b.page.locator("#job-log")).to_contain_text(f"dataset {done.outputs['dataset']}")
    expect(b.page.locator("#job-outputs")).to_contain_text(done.outputs["dataset"])
    expect(b.page.locator("#job-finished")).not_to_have_text("")
    expect(b.page.locator("#job-live")).to_have_text("")
    seen = b.page.evaluate("window.seenStates")
    assert seen[0] == "queued" and seen[-1] == "succeeded", seen
    assert set(seen) <= {"queued", "running", "succeeded"}, seen
    assert b.page.evaluate("performance.timeOrigin") == document  # the same page: no reload
    b.shot("job-done")
    assert b.errors == [] and b.outside_loopback() == []
