"""The documentation points only inside the repository and speaks of the product, not its making."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")  # markdown links and images: [text](target)
# A development diary's phrases: numbered sessions, numbers from scripts outside the repository.
DIARY = re.compile(r"sessions? [0-9]+|session [0-9]+'s|/tmp script|earlier (round|session)|no session was lent",
                   re.IGNORECASE)


def links(text: str) -> list[str]:
    """The relative targets of a markdown text's links, anchors and queries cut off."""
    out = []
    for target in LINK.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL (https:, mailto:) or an anchor in the same file
        out.append(target.split("#")[0].split("?")[0])
    return out


def test_links_finds_relative_targets_only():
    text = "[a](docs/x.md#part) ![b](img.png) [c](https://example.org/y.md) [d](#top) [e](../z.md)"
    assert links(text) == ["docs/x.md", "img.png", "../z.md"]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_link_resolves_inside_the_repository(doc: Path):
    for target in links(doc.read_text()):
        path = (doc.parent / target).resolve()
        assert path.is_relative_to(ROOT), f"{doc.name}: {target} points outside the repository"
        assert path.exists(), f"{doc.name}: {target} does not exist"


@pytest.mark.parametrize("path", [*DOCS, *sorted((ROOT / "configs").glob("*/*.yaml"))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_and_configs_keep_no_diary(path: Path):
    hits = [f"{path.relative_to(ROOT)}:{n}: {line.strip()}" for n, line in enumerate(path.read_text().splitlines(), 1)
            if DIARY.search(line)]
    assert not hits, "\n".join(hits)
