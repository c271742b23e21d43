"""The README is the user's front door and the docs hold together: size, no development-diary words, and
every relative link (files and heading anchors) resolves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").rglob("*.md"))
PAGES = [README, *DOCS]

LINK = re.compile(r"!?\[(?:[^\]\n]|\n(?!\n))*?\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
ISSUE_REF = re.compile(r"(?<![\w/&#])#\d+\b")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
CODE_SPAN = re.compile(r"`[^`\n]*`")


def _prose(text: str) -> str:
    """The text outside fenced code blocks and code spans (links in code are not links)."""
    return CODE_SPAN.sub("", FENCE.sub("", text))


def links(text: str) -> list[str]:
    """The targets of every Markdown link and image in ``text``, code excluded."""
    return LINK.findall(_prose(text))


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, markup and punctuation dropped, spaces to dashes."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading keeps its text
    text = text.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a Markdown file (a repeated heading gets ``-1``, ``-2``, ... as on GitHub)."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    for line in FENCE.sub("", path.read_text(encoding="utf-8")).splitlines():
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def broken_links(page: Path) -> list[str]:
    """The relative links of ``page`` whose file, or heading anchor, does not exist."""
    bad = []
    for target in links(page.read_text(encoding="utf-8")):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):  # http:, https:, mailto:
            continue
        path_part, _, anchor = target.partition("#")
        dest = page if not path_part else (page.parent / path_part).resolve()
        if not dest.exists():
            bad.append(f"{target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            where = dest.relative_to(ROOT) if dest.is_relative_to(ROOT) else dest.name
            bad.append(f"{target} (no heading #{anchor} in {where})")
    return bad


def test_readme_is_a_front_door_not_a_diary() -> None:
    size = README.stat().st_size
    assert size < 40_000, f"README.md is {size} bytes"
    text = README.read_text(encoding="utf-8")
    assert "session" not in text.lower()
    assert not ISSUE_REF.findall(text), ISSUE_REF.findall(text)
    for section in (
        "## Two commands",
        "## The dashboard",
        "## The command line",
        "## Results",
        "## Reliability",
    ):
        assert section in text, section
    assert "(docs/dashboard.png)" in text


@pytest.mark.parametrize("page", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_carry_no_issue_numbers_or_rounds(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert "session" not in text.lower()
    assert not ISSUE_REF.findall(text), ISSUE_REF.findall(text)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page: Path) -> None:
    assert broken_links(page) == []


def test_the_screenshot_is_small() -> None:
    png = ROOT / "docs" / "dashboard.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size < 300_000


def test_the_link_checker_finds_what_it_should(tmp_path: Path) -> None:
    """The checker itself can fail: a missing file, a missing anchor and a link in code are told apart."""
    (tmp_path / "b.md").write_text(
        "# Seeds and what each was used for\n\n## Seeds and what each was used for\n"
    )
    page = tmp_path / "a.md"
    page.write_text(
        "[ok](b.md) [ok](b.md#seeds-and-what-each-was-used-for) [ok](b.md#seeds-and-what-each-was-used-for-1)\n"
        "[gone](missing.md) [no anchor](b.md#nowhere) [web](https://example.org/x.md)\n"
        "`[in code](missing2.md)`\n```\n[in a fence](missing3.md)\n```\n![img](pic.png)\n## Top\n[self](#top)\n"
    )
    assert broken_links(page) == [
        "missing.md (no such file)",
        "b.md#nowhere (no heading #nowhere in b.md)",
        "pic.png (no such file)",
    ]
    assert slug("The late box's gain") == "the-late-boxs-gain"
    assert slug("The first test on this camera, and its replication") == (
        "the-first-test-on-this-camera-and-its-replication"
    )
    assert ISSUE_REF.findall("see #4 and issue #31, not [x](a.md#seeds) or &#39;") == ["#4", "#31"]
