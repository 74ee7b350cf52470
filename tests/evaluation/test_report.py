"""The report folder: atomic, valid JSON, and never deletes what it did not write."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from adt.errors import ConfigError
from adt.evaluation.comparison import evaluate
from adt.evaluation.report import write_report
from adt.evaluation.settings import ClosedLoopSettings
from adt.tracks.files import load_track


@pytest.fixture(scope="module")
def result():  # type: ignore[no-untyped-def]
    return evaluate(load_track("haul-road"), ["kinematic"],
                    closed_loop=ClosedLoopSettings(duration=6.0))


def test_report_is_valid_json_and_replaces_an_old_report(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "report"
    write_report(result, out)
    data = json.loads((out / "metrics.json").read_text())  # strict JSON: no NaN
    assert "kinematic" in data["controllers"]
    (out / "lateral_error.png").unlink()
    write_report(result, out)  # an older adt report is replaced whole
    assert (out / "lateral_error.png").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no leftovers


def test_report_refuses_a_folder_with_other_files(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not empty"):
        write_report(result, out)
    assert (out / "notes.txt").read_text() == "keep me"


def test_summary_renders_as_one_table_with_units(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from markdown_it import MarkdownIt

    from adt.evaluation.report import SUMMARY_COLUMNS

    write_report(result, tmp_path / "r")
    html = MarkdownIt("commonmark").enable("table").render(
        (tmp_path / "r" / "summary.md").read_text())
    assert html.count("<table>") == 1
    head = html.split("<thead>")[1].split("</thead>")[0]
    assert head.count("<th>") == len(SUMMARY_COLUMNS) + 1
    assert "max |e| [m]" in head and "step median [ms]" in head
    assert "positive left" in html  # the sign convention of e is stated


def test_terminal_table_keeps_units(result) -> None:  # type: ignore[no-untyped-def]
    from rich.console import Console

    from adt.cli.evaluate import _terminal_table

    console = Console(width=250, record=True)
    console.print(_terminal_table(result))
    text = console.export_text()
    assert "max |e| [m]" in text and "max heading err [deg]" in text and "[ms]" in text


def test_summary_shows_the_out_of_domain_share(result) -> None:  # type: ignore[no-untyped-def]
    from adt.evaluation.report import SUMMARY_COLUMNS, summary_rows

    m = result.metrics["kinematic"]
    assert m.out_of_domain_share is None  # no model, no domain: "-", not "0.0 %"
    keys = [k for k, _, _ in SUMMARY_COLUMNS]
    cells = dict(summary_rows(result))["kinematic"]
    assert cells[keys.index("out_of_domain_share")] == "-"
