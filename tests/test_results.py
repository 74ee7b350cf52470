"""README quotes only figures that ``benchmarks/results.py`` printed: its result blocks are
exactly the templates of ``docs/results.json`` filled with the figures stored there, and the
result section holds no other figure. (That the quick figures still hold on today's code is
``tests/test_headline.py``'s.)"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results.json"
PLACEHOLDER = re.compile(r"\{([a-z0-9_.\-]+)\}")


@pytest.fixture(scope="module")
def results() -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(RESULTS.read_text(encoding="utf-8"))
    return doc


def _render(template: str, figures: dict[str, dict[str, Any]]) -> str:
    return PLACEHOLDER.sub(lambda m: str(figures[m.group(1)]["shown"]), template)


def test_readme_blocks_are_the_stored_figures(results: dict[str, Any]) -> None:
    readme = README.read_text(encoding="utf-8")
    figures = results["figures"]
    assert results["readme_blocks"], "no README blocks in results.json"
    for name, template in results["readme_blocks"].items():
        used = PLACEHOLDER.findall(template)
        missing = [k for k in used if k not in figures or figures[k]["shown"] is None]
        assert not missing, f"block {name}: no figure {missing} in {RESULTS.name}"
        block = f"<!-- results:{name} -->\n{_render(template, figures)}\n<!-- /results:{name} -->"
        assert block in readme, (f"README.md's block '{name}' is not what results.json "
                                 "renders: run `benchmarks/results.py --readme`")


def test_each_stored_figure_is_shown_as_its_value(results: dict[str, Any]) -> None:
    for key, e in results["figures"].items():
        if e["value"] is None:
            assert e["shown"] is None, key
            continue
        digits = len(e["shown"].split(".")[1]) if "." in e["shown"] else 0
        assert f"{e['value']:.{digits}f}" == e["shown"], key
        if e["command"] != "reference":
            assert e["tolerance"] == pytest.approx(e["relative_tolerance"] * abs(e["value"])), key
            assert 0.0 < e["relative_tolerance"] <= 0.05, key


def test_the_result_section_quotes_no_other_figure() -> None:
    readme = README.read_text(encoding="utf-8")
    section = readme.split("\n## The result\n", 1)[1].split("\n## ", 1)[0]
    outside = re.sub(r"<!-- results:(\w+) -->.*?<!-- /results:\1 -->", "", section,
                     flags=re.S)
    stray = re.findall(r"\d+\.\d+(?! s\b)|\d+(?:\.\d+)? ?%|\d+(?:\.\d+)?x\b", outside)
    # the settings of the chain (0.3 s lag, 800 s drives) are not results
    assert not stray, f"README's result section has figures outside its blocks: {stray}"
