"""Text from files and users, made inert for the dashboard's GUI.

How viser 1.1.1's browser client shows a string decides what it needs:

- **Markdown** (``add_markdown``, ``.content``) goes through react-markdown with GFM and a rehype
  plugin that parses *raw HTML* with the browser's ``DOMParser`` and renders it unsanitised: an
  ``<iframe srcdoc="<script>...">`` in a file name ran its script. Markdown syntax is live too (links,
  images, emphasis, code spans, tables, autolinked ``www.`` / ``http://`` / e-mail addresses). Every
  string from outside goes into markdown through :func:`inert` (inline text) or :func:`inert_code`
  (a code span). GFM finds autolinks in the parsed text, after backslash escapes are resolved
  (``http\\://x``, ``www\\.x`` and ``a\\@b.c`` were links in Chromium), so :func:`inert` also
  splits them with an empty HTML comment, which the page does not show.
- **Raw HTML** (``add_html``) is set as ``innerHTML``: :func:`inert_html`.
- **Everything else** (notification titles and bodies, labels, hints, dropdown and button options,
  text input values) is put into the page by React as text, so markup cannot run there;
  :func:`plain` only takes out control and bidirectional-override characters (a name that reverses
  itself on screen) and bounds the length.

:func:`inert` escapes only what the markdown parser could read as syntax, so the text reads as
itself: ``gen_0.mcap`` stays ``gen_0.mcap`` in the markdown source, and ``_x_`` or ``a*b`` show their
underscores and stars instead of italics.
"""

from __future__ import annotations

import html
import re
import unicodedata

__all__ = ["MAX_TEXT", "inert", "inert_code", "inert_html", "plain"]

MAX_TEXT = 400  # characters of one string from outside shown in the GUI (the rest is cut with "…")

# Characters that start or end inline markdown/GFM syntax anywhere in a line: escapes, code spans,
# emphasis, strikethrough, links and images, raw HTML and autolinks, entities, table cells.
_ALWAYS = frozenset("\\`*~[]<>&|")
# Bidirectional embeddings, overrides and isolates: they reorder the text around them on screen.
_BIDI = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")
_LINE_START = re.compile(r"^(?:[#>+=\-]|\d{1,9}[.)])")
_AUTOLINK_DOT = re.compile(r"(?i)(?<=www)\.")
_AUTOLINK_COLON = re.compile(r"(?<=.):(?=//)")
_AUTOLINK_AT = re.compile(r"(?<=.)\\@")
# GFM's autolink finder matches within one text node: an empty comment splits the node and shows
# nothing. Never first in the string, where a line starting "<!--" would begin an HTML block.
_SPLIT = "<!---->"


def plain(text: object, limit: int = MAX_TEXT) -> str:
    """``text`` as one clean line for a place the browser shows as text (labels, options, notifications).

    Line breaks and tabs become spaces, other control characters and bidirectional overrides become
    U+FFFD, and the string is cut at ``limit`` characters (with "…").
    """
    s = text if isinstance(text, str) else str(text)
    out: list[str] = []
    for ch in s:
        if ch in "\n\r\t\v\f\u2028\u2029\x85":
            out.append(" ")
        elif ch in _BIDI or (unicodedata.category(ch) == "Cc"):
            out.append("\ufffd")
        else:
            out.append(ch)
    s = "".join(out)
    if len(s) > limit:
        s = s[: max(limit - 1, 0)] + "…"
    return s


def inert(text: object, limit: int = MAX_TEXT) -> str:
    """``text`` as inline markdown that shows exactly these characters, wherever in a line it goes.

    On top of :func:`plain` (one line, no control characters, bounded): runs of spaces become one (as
    the browser shows them anyway), and a backslash goes before every character that could start
    markdown or HTML: ``\\ ` * ~ [ ] < > & |`` always, ``_`` unless it sits between two letters or
    digits (where it cannot be emphasis), the ``.`` of ``www.`` and the ``:`` of ``://`` (autolinks),
    ``@`` (e-mail autolinks), and a heading, quote, list or rule marker at the start. Before those
    three autolink characters (not at the very start) goes an empty HTML comment, ``<!---->``.
    """
    s = " ".join(plain(text, limit).split())
    out: list[str] = []
    n = len(s)
    for i, ch in enumerate(s):
        if ch in _ALWAYS or ch == "@":
            out.append("\\" + ch)
        elif ch == "_":
            prev = s[i - 1] if i > 0 else " "
            nxt = s[i + 1] if i + 1 < n else " "
            out.append("_" if prev.isalnum() and nxt.isalnum() else "\\_")
        else:
            out.append(ch)
    s = "".join(out)
    s = _AUTOLINK_DOT.sub(_SPLIT + r"\\.", s)
    s = _AUTOLINK_COLON.sub(_SPLIT + r"\\:", s)
    s = _AUTOLINK_AT.sub(_SPLIT + r"\\@", s)
    m = _LINE_START.match(s)
    if m:
        s = s[: m.end() - 1] + "\\" + s[m.end() - 1 :]
    return s


def inert_code(text: object, limit: int = MAX_TEXT) -> str:
    """``text`` as a markdown code span (monospace; nothing inside a code span is syntax or HTML).

    The fence is one backtick longer than the longest run of backticks in the text. Not for GFM table
    cells, where a ``|`` still splits the cell: use :func:`inert` there.
    """
    s = " ".join(plain(text, limit).split())
    longest = max((len(r) for r in re.findall(r"`+", s)), default=0)
    fence = "`" * (longest + 1)
    return f"{fence} {s} {fence}" if s else ""


def inert_html(text: object, limit: int = MAX_TEXT) -> str:
    """``text`` for HTML (``add_html``): :func:`plain`, then ``& < > " '`` as character references."""
    return html.escape(plain(text, limit), quote=True)
