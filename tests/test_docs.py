"""The repository stands alone: every citation of ``docs/<page>.md#<section>`` resolves.

Code, help texts and docs cite the design, the models and the protocol facts as
``docs/<page>.md`` or ``docs/<page>.md#<section>``; Markdown pages link each other with
``[text](page.md#section)``. A page that is missing, or a heading renamed under a citation,
fails here with the file that cites it. Headings become anchors as GitHub makes them:
lower case, punctuation dropped, spaces to hyphens; a heading may also name its own
(``## Title {#id}``).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
SOURCES = ("planner", "sim", "bridge", "gcs", "tests", "bench")
_CITATION = re.compile(r"(?<![\w/.-])docs/([\w-]+\.md)(#[\w-]+)?")
_MD_LINK = re.compile(r"\]\(([^)\s#]*)(#[^)\s]+)?\)")


def anchor(heading: str) -> str:
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """Every heading's anchor, and the explicit ``{#id}`` a heading may carry."""
    out = set()
    for m in re.finditer(r"^#+\s+(.+?)\s*(?:\{#([\w-]+)\})?\s*$", page.read_text(), re.M):
        out.add(anchor(m.group(1)))
        if m.group(2):
            out.add(m.group(2))
    return out


def cited_files() -> list[Path]:
    files = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
    for top in SOURCES:
        files += sorted((ROOT / top).rglob("*.py"))
    return files


def citations(path: Path) -> list[tuple[Path, str | None, str]]:
    """(page, anchor or None, the text as written) for every citation in ``path``."""
    text = path.read_text(encoding="utf-8")
    out = [(DOCS / m.group(1), m.group(2), m.group(0)) for m in _CITATION.finditer(text)]
    if path.suffix == ".md":
        for m in _MD_LINK.finditer(text):
            target = m.group(1)
            if target.startswith(("http:", "https:", "mailto:")):
                continue
            page = (path.parent / target) if target else path
            if page.suffix == ".md":
                out.append((page, m.group(2), m.group(0)))
    return out


def test_anchor_follows_githubs_rule() -> None:
    assert anchor("Fixes to the paper") == "fixes-to-the-paper"
    assert anchor("What a MAVLink vehicle must do") == "what-a-mavlink-vehicle-must-do"
    assert anchor("Ports and transport") == "ports-and-transport"


def test_every_docs_citation_resolves() -> None:
    broken = []
    for path in cited_files():
        for page, section, written in citations(path):
            if not page.is_file():
                broken.append(f"{path.relative_to(ROOT)}: {written}: no such page")
            elif section is not None and section[1:] not in anchors(page):
                broken.append(f"{path.relative_to(ROOT)}: {written}: no such section")
    assert not broken, "\n".join(broken)


def test_nothing_cites_the_material_outside_the_repository() -> None:
    outside = re.compile(r"DESIGN §|\.\./shared|reference/(?:tello|mavlink|planner)")
    hits = [
        f"{path.relative_to(ROOT)}:{n}"
        for path in cited_files()
        if path.name != "test_docs.py"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if outside.search(line)
    ]
    assert not hits, hits
