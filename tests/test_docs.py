"""The repository refers only to itself: no outside document, and every doc anchor resolves.

A user who clones the project has only the repository, so every reference in it must lead to a
file of the repository, and a ``docs/<page>.md#<anchor>`` reference to a heading of that page.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

OUTSIDE = re.compile(
    "|".join(
        (
            r"\b" + "DESIGN" + r"\.md\b",  # the design brief kept outside the repository
            r"(?<![\w.])\.\./shared\b",  # a sibling folder of the checkout
            r"/" + r"work/\w",  # the development machine's workspace
        )
    )
)
"""References that lead out of the repository (split so that this file does not match)."""

CODE_REF = re.compile(r"docs/([\w-]+\.md)((?:#[\w-]+)(?:,\s*#[\w-]+)*)")
"""``docs/<page>.md#<anchor>`` in any file, also ``docs/<page>.md#<a>, #<b>``."""

MD_LINK = re.compile(r"\]\(([^)\s]+)\)")
"""The target of a Markdown link ``[text](target)``."""


def tracked_files() -> list[Path]:
    """The text files git tracks in the repository (symlinks and binaries left out)."""
    out = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=False
    ).stdout
    names = [n for n in out.decode().split("\0") if n]
    if not names:
        pytest.skip("not a git checkout")
    files = []
    for name in names:
        path = ROOT / name
        if path.is_symlink() or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" not in data[:8192]:
            files.append(path)
    return files


def slug(heading: str) -> str:
    """GitHub's anchor for a Markdown heading: lower case, punctuation dropped, spaces -> ``-``."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of every heading of a Markdown page (outside code blocks)."""
    found: set[str] = set()
    fenced = False
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and (m := re.match(r"#{1,6}\s+(.*)", line)):
            found.add(slug(m.group(1)))
    return found


def doc_refs(text: str) -> list[tuple[str, str]]:
    """``(page, anchor)`` for every ``docs/<page>.md#<anchor>`` reference in ``text``."""
    refs = []
    for m in CODE_REF.finditer(text):
        refs += [(m.group(1), a) for a in re.findall(r"#([\w-]+)", m.group(2))]
    return refs


def test_slug_follows_the_heading_rule() -> None:
    assert slug("Frames and units") == "frames-and-units"
    assert slug("`[orbit]`: the target's (chief's) orbit") == "orbit-the-targets-chiefs-orbit"
    assert doc_refs("see docs/design.md#layers, #fdir and docs/fdir.md") == [
        ("design.md", "layers"),
        ("design.md", "fdir"),
    ]


def test_no_file_refers_outside_the_repository() -> None:
    bad = [
        f"{path.relative_to(ROOT)}:{i}: {line.strip()}"
        for path in tracked_files()
        for i, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert not bad, "references outside the repository:\n" + "\n".join(bad)


def test_every_doc_anchor_reference_names_a_heading() -> None:
    known: dict[str, set[str]] = {}
    bad = []
    for path in tracked_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for page, anchor in doc_refs(text):
            target = ROOT / "docs" / page
            if page not in known:
                known[page] = anchors(target) if target.is_file() else set()
            if anchor not in known[page]:
                bad.append(f"{path.relative_to(ROOT)}: docs/{page}#{anchor}")
    assert not bad, "unresolved doc references:\n" + "\n".join(bad)
    assert known.get("design.md"), "the code cites docs/design.md"


def test_markdown_links_stay_inside_the_repository() -> None:
    """Every relative link of a Markdown file names a file of the repository (and its heading)."""
    bad = []
    for path in tracked_files():
        if path.suffix != ".md":
            continue
        for target in MD_LINK.findall(path.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue  # a URL, or a heading of the same page
            name, _, anchor = target.partition("#")
            dest = (path.parent / name).resolve()
            inside = dest.is_relative_to(ROOT) and dest.exists()
            if not inside or (anchor and dest.suffix == ".md" and anchor not in anchors(dest)):
                bad.append(f"{path.relative_to(ROOT)}: {target}")
    assert not bad, "links that lead nowhere in the repository:\n" + "\n".join(bad)
