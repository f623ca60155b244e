"""The docs as a reader meets them: no paragraph printed twice. A stop's README edit once pasted
~440 lines a second time (an older copy of the Benchmarks sections) and nobody saw it for a stop."""

from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LONG = 200   # characters: a heading, a table's header or a short shared line may well repeat


def paragraphs(text):
    """Blank-line separated blocks, each line stripped, kept if long enough to be prose."""
    blocks = (" ".join(line.strip() for line in block.splitlines()) for block in text.split("\n\n"))
    return [block for block in blocks if len(block) >= LONG]


def test_paragraphs_are_found_and_a_repeat_is_seen():
    text = "short\n\n" + "a" * LONG + "\n\n" + "b" * (LONG - 1)
    assert paragraphs(text) == ["a" * LONG]
    assert Counter(paragraphs(text + "\n\n  " + "a" * LONG)).most_common(1)[0][1] == 2


@pytest.mark.parametrize("doc", DOCS, ids=lambda path: str(path.relative_to(ROOT)))
def test_no_paragraph_appears_twice(doc):
    twice = [block[:80] for block, n in Counter(paragraphs(doc.read_text())).items() if n > 1]
    assert not twice, f"{doc.name}: these paragraphs appear more than once (a paste?): {twice}"
