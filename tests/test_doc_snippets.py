"""Every Python block of the README and of the site's guides runs alone and prints what its text says.

The convention (CONTRIBUTING.md, "Documentation"):

* each ```` ```python ```` block of ``README.md``, ``docs/getting-started/*.md`` and
  ``docs/guides/*.md`` runs by itself in a fresh interpreter (from an empty directory, with
  ``CORRIDOR_NMPC_COMPILE=0`` and ``MPLBACKEND=Agg``), so it must hold its own imports and set-up;
* a block that should not run has ``<!-- snippet: skip: REASON -->`` on the line before it; the
  reason is required;
* a line ending in ``# prints: TEXT`` states a line the block prints: the printed lines must
  contain every such TEXT, in order, and every number in TEXT must appear in the prose around the
  block (the paragraphs between the previous and the next block or heading), so the text quotes
  what the code printed;
* each block has ``CORRIDOR_NMPC_SNIPPET_TIMEOUT`` seconds (default 120); a slower one fails.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [ROOT / "README.md", *sorted((ROOT / "docs" / "getting-started").glob("*.md")),
           *sorted((ROOT / "docs" / "guides").glob("*.md"))]
TIMEOUT_S = float(os.environ.get("CORRIDOR_NMPC_SNIPPET_TIMEOUT", "120"))

_FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
_SKIP = re.compile(r"<!--\s*snippet:\s*skip\b:?\s*(.*?)\s*-->\s*$")
_PRINTS = re.compile(r"#\s*prints:\s*(.+?)\s*$")
_NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e-?\d+)?(?![\w])")


@dataclass
class Snippet:
    path: Path
    line: int
    code: str
    skip: str | None
    context: str

    @property
    def id(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"

    @property
    def expected(self) -> list[str]:
        return [m.group(1) for m in map(_PRINTS.search, self.code.splitlines()) if m]


def snippets(path: Path) -> list[Snippet]:
    """The Python blocks of ``path`` with their skip marker and surrounding prose."""
    text = path.read_text()
    matches = list(_FENCE.finditer(text))
    out = []
    for i, m in enumerate(matches):
        before = text[:m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        skip = _SKIP.search(before)
        start = matches[i - 1].end() if i else 0
        end = matches[i + 1].start() if i + 1 < len(matches) else len(text)
        # the prose around the block: up to the neighbouring blocks, and not past a heading
        head = re.split(r"^#{1,6} .*$", text[start:m.start()], flags=re.M)[-1]
        tail = re.split(r"^#{1,6} .*$", text[m.end():end], flags=re.M)[0]
        out.append(Snippet(path, text.count("\n", 0, m.start()) + 2, m.group(1),
                           None if skip is None else skip.group(1), head + "\n" + tail))
    return out


ALL = [s for p in SOURCES for s in snippets(p)]


def test_the_sources_have_blocks():
    assert len(ALL) >= 10, [s.id for s in ALL]
    assert any(s.expected for s in ALL)


def test_every_block_of_the_readme_and_the_guides_runs():
    # a block that trains, sweeps or starts a cluster runs too, on a small budget its text states
    assert not [s.id for s in ALL if s.skip is not None]


@pytest.mark.parametrize("snippet", [s for s in ALL if s.skip is not None], ids=lambda s: s.id)
def test_a_skipped_block_says_why(snippet):
    assert len(snippet.skip.split()) >= 3, f"{snippet.id}: say why the block is skipped"


def problems(snippet: Snippet, cwd: Path) -> list[str]:
    """What is wrong with a block: a number its ``# prints:`` states that the text does not
    quote, a failed or slow run, a stated line it did not print."""
    found = []
    context = snippet.context.replace("\u2212", "-")  # the prose's minus sign is the printed hyphen
    for text in snippet.expected:
        for number in _NUMBER.findall(text):
            if not re.search(rf"(?<![\w.]){re.escape(number)}(?![\w])", context):
                found.append(f"the text around the block does not quote {number} (# prints: {text})")
    env = {**os.environ, "CORRIDOR_NMPC_COMPILE": "0", "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    try:
        run = subprocess.run([sys.executable, "-c", snippet.code], cwd=cwd, env=env, capture_output=True,
                             text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return found + [f"over the {TIMEOUT_S:g} s budget (CORRIDOR_NMPC_SNIPPET_TIMEOUT); shorten it "
                        "or mark it <!-- snippet: skip: REASON -->"]
    if run.returncode != 0:
        return found + [f"failed:\n{run.stderr[-3000:]}"]
    lines = [line.strip() for line in run.stdout.splitlines()]
    position = 0
    for text in snippet.expected:
        while position < len(lines) and lines[position] != text:
            position += 1
        if position == len(lines):
            found.append(f"did not print {text!r} (in order); printed:\n{run.stdout}")
            break
        position += 1
    return found


@pytest.mark.parametrize("snippet", [s for s in ALL if s.skip is None], ids=lambda s: s.id)
def test_block_runs_alone_and_prints_what_the_text_quotes(snippet, tmp_path):
    found = problems(snippet, tmp_path)
    assert not found, f"{snippet.id}: " + "\n".join(found)


def test_the_convention_catches_wrong_numbers(tmp_path):
    """A printed line that differs from its ``# prints:``, a number the text does not quote, a
    failing block: each is a problem; a right block is none."""
    page = tmp_path / "page.md"
    page.write_text("Three: 3.\n\n```python\nprint(1 + 2)  # prints: 3\n```\n\n## Next\n\nFour.\n\n"
                    "```python\nprint(2 + 3)  # prints: 4\n```\n\n"
                    "<!-- snippet: skip: needs a robot -->\n```python\nimport robot\n```\n\n"
                    "```python\nraise SystemExit(1)\n```\n")
    right, wrong, skipped, failing = snippets(page)
    assert right.expected == ["3"] and skipped.skip == "needs a robot" and skipped.code == "import robot\n"
    assert problems(right, tmp_path) == []
    assert "3" not in wrong.context.replace("3.", "")  # the heading ends the first block's prose
    found = problems(wrong, tmp_path)
    assert len(found) == 2 and "does not quote 4" in found[0] and "did not print '4'" in found[1]
    assert problems(failing, tmp_path)[0].startswith("failed")
