"""docs/*.md and every tracked file: the docs stand on their own: no tracked file points at notes
outside the repository, and every "docs/design.md §N" a file cites is a section docs/design.md
has."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"

# Names of the notes the project was built from, which are not part of it. Built from
# pieces so that this file does not match itself.
OUTSIDE = [
    "shared" + "/",
    "DESIGN" + ".md",
    "DESIGN" + " §",
    "FIELD" + "-NOTES",
    "EXAMPLES" + ".md",
]
OUTSIDE_RE = re.compile("|".join(map(re.escape, OUTSIDE)))
CITATION_RE = re.compile(r"docs/design\.md (?:§|section )(\d+)")


def tracked_texts() -> dict[str, str]:
    """Every tracked file that reads as UTF-8 text, by its path."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    texts = {}
    for name in filter(None, out.decode().split("\0")):
        path = ROOT / name
        if path.is_file():
            try:
                texts[name] = path.read_text(encoding="utf-8")
            except UnicodeDecodeError:
                continue
    return texts


def lines_matching(texts: dict[str, str], pattern: re.Pattern[str]) -> list[str]:
    return [f"{name}:{n}: {line.strip()}" for name, text in texts.items()
            for n, line in enumerate(text.splitlines(), 1) if pattern.search(line)]


def test_no_tracked_file_refers_to_notes_outside_the_repository() -> None:
    hits = lines_matching(tracked_texts(), OUTSIDE_RE)
    assert not hits, "\n".join(hits)


def test_the_outside_check_sees_a_reference() -> None:
    line = "see " + OUTSIDE[1] + " §3"
    assert lines_matching({"x.py": f"ok\n{line}\n"}, OUTSIDE_RE) == [f"x.py:2: {line}"]


def test_every_cited_design_section_exists() -> None:
    sections = {m.group(1) for m in re.finditer(r"^## (\d+)\. ", DESIGN.read_text(), re.MULTILINE)}
    cited = {(name, m.group(1)) for name, text in tracked_texts().items() for m in CITATION_RE.finditer(text)}
    assert cited, "nothing cites docs/design.md"
    missing = sorted(f"{name} cites §{n}" for name, n in cited if n not in sections)
    assert not missing, missing
