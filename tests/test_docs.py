"""README and docs/ hold together: decision records share one template, links and cited
scripts and tests exist, and no page cites an issue number a reader cannot see."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
DECISIONS = sorted((ROOT / "docs" / "decisions").glob("*.md"))
TEMPLATE = ["Status", "Context", "Decision", "Consequences", "Reproduce"]


def _rel(page: Path) -> str:
    return str(page.relative_to(ROOT))


@pytest.mark.parametrize("record", DECISIONS, ids=_rel)
def test_each_decision_record_has_the_template(record: Path) -> None:
    text = record.read_text(encoding="utf-8")
    assert re.match(r"# \d{4}: \S", text), f"{_rel(record)}: title is not '# NNNN: ...'"
    headings = re.findall(r"^## (.+)$", text, flags=re.M)
    assert headings == TEMPLATE, f"{_rel(record)}: sections {headings}, not {TEMPLATE}"
    reproduce = text.split("\n## Reproduce\n", 1)[1]
    assert re.search(r"benchmarks/\w+\.py|pytest|adt \w+", reproduce), (
        f"{_rel(record)}: Reproduce names no command")


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_no_page_cites_an_issue(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert not re.findall(r"(?<![\w(\]])#\d+", text), f"{_rel(page)}: an issue number"
    assert not re.findall(r"\bissues?\b", text, flags=re.I), f"{_rel(page)}: cites an issue"


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_links_and_cited_files_exist(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    missing = []
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" not in target and not (page.parent / target).exists():
            missing.append(target)
    for path, name in re.findall(r"\b((?:benchmarks|tests)/[\w/]+\.py)(?:::(\w+))?", text):
        if not (ROOT / path).exists():
            missing.append(path)
        elif name and f"def {name}(" not in (ROOT / path).read_text(encoding="utf-8"):
            missing.append(f"{path}::{name}")
    assert not missing, f"{_rel(page)} cites what the repository lacks: {missing}"
