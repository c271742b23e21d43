"""Text from files and users is text in the dashboard: :mod:`app.server.text` against a CommonMark parser,
and every place of a running dashboard fed the payloads of :mod:`tests.payloads` (what the server sends,
parsed as the browser's markdown renderer would; the real-Chromium check is in test_browser_dashboard)."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from app.server.text import MAX_TEXT, inert, inert_code, inert_html, plain
from tests import payloads as P

markdown_it = pytest.importorskip("markdown_it")

# CommonMark with raw HTML on (as viser renders it) plus the GFM tables and strikethrough it uses.
MD = markdown_it.MarkdownIt("commonmark", {"html": True}).enable(["table", "strikethrough"])


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, list[tuple[str, str | None]]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, attrs))

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def rendered(markdown: str) -> tuple[list[tuple[str, list[Any]]], str]:
    """(tags with attributes, visible text with runs of whitespace as one space) of rendered markdown."""
    p = _Tags()
    p.feed(MD.render(markdown))
    return p.tags, " ".join("".join(p.text).split())


def one_line(s: str) -> str:
    return " ".join(s.split())


# --------------------------------------------------------------------------------------------------
# The functions
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("payload", P.PAYLOADS + (P.FILE_IFRAME, P.FILE_IMG, P.FILE_STYLE, P.FILE_CORRUPT))
def test_inert_markdown_is_one_paragraph_of_exactly_the_text(payload: str) -> None:
    tags, text = rendered(inert(payload))
    assert tags == [("p", [])]
    assert text == one_line(payload)
    # inside emphasis, a list item and a table cell it stays text too
    tags, text = rendered(f"**{inert(payload)}**")
    assert [t for t, _ in tags] == ["p", "strong"] and text == one_line(payload)
    tags, text = rendered(f"- {inert(payload)}")
    assert [t for t, _ in tags] == ["ul", "li"] and text == one_line(payload)
    tags, text = rendered(f"| a | b |\n|---|---|\n| {inert(payload)} | 1 |")
    assert [t for t, _ in tags] == ["table", "thead", "tr", "th", "th", "tbody", "tr", "td", "td"]
    assert text == f"a b {one_line(payload)} 1"


@pytest.mark.parametrize("payload", P.PAYLOADS)
def test_inert_code_is_one_code_span_of_exactly_the_text(payload: str) -> None:
    tags, text = rendered("- " + inert_code(payload))
    assert [t for t, _ in tags] == ["ul", "li", "code"]
    assert text == one_line(payload)


# What GFM's autolink finder (mdast-util-gfm-autolink-literal) matches in one text node, once escapes
# are resolved: markdown-it's CommonMark above does not autolink, viser's renderer does.
_GFM_URL = re.compile(r"(?i)(?:https?://|www(?=\.))[-.\w]+")
_GFM_EMAIL = re.compile(r"[-.\w+]+@[-\w]+(?:\.[-\w]+)+")


@pytest.mark.parametrize(
    "text",
    [
        P.AUTOLINK,
        P.MD_IMAGE,
        "mailto:x@evil.example",
        "xmpp:y@evil.example",
        "HTTPS://evil.example",
        "WwW.a.b",
    ],
)
def test_inert_leaves_no_autolink_within_one_text_node(text: str) -> None:
    out = inert(text)
    for node in out.split("<!---->"):
        shown = re.sub(r"\\(.)", r"\1", node)
        assert not _GFM_URL.search(shown) and not _GFM_EMAIL.search(shown), (out, shown)
    tags, shown = rendered(out)
    assert tags == [("p", [])] and shown == text
    assert not inert("@x").startswith("<!--") and not inert("://x").startswith("<!--")


@pytest.mark.parametrize(
    "line_start", ["# h", "## h", "> q", "- l", "+ l", "* l", "1. l", "3) l", "---", "===", "    code", "***"]
)
def test_inert_at_the_start_of_a_line_is_no_block(line_start: str) -> None:
    tags, text = rendered("para\n" + inert(line_start))  # a setext underline needs a paragraph above
    assert tags == [("p", [])]
    assert text == "para " + one_line(line_start)


def test_ordinary_names_read_as_themselves_in_the_markdown_source() -> None:
    """Only what could be syntax is escaped: file names and topics stay as they are."""
    for name in (
        "gen_0.mcap",
        "sample_approach.mcap",
        "trial 3 (left).mcap",
        "/camera/color/image_raw/compressed",
        "scene-01.bag",
        "Ωmega_ü.db3",
    ):
        assert inert(name) == name
    assert inert("_x_ a*b") == r"\_x\_ a\*b"


def test_plain_is_one_bounded_line_without_control_or_bidi_characters() -> None:
    assert plain("a\nb\tc\r\nd") == "a b c  d"
    assert plain("evil\u202egpj.exe\x00\x1b[31m") == "evil\ufffdgpj.exe\ufffd\ufffd[31m"
    assert plain("<b>kept as text</b>") == "<b>kept as text</b>"  # shown as text by the browser
    long = "x" * (MAX_TEXT + 50)
    assert plain(long) == "x" * (MAX_TEXT - 1) + "…" and len(plain(long)) == MAX_TEXT
    assert len(inert(long)) == MAX_TEXT
    assert plain(123) == "123"


def test_inert_html_is_text_in_html() -> None:
    for payload in P.PAYLOADS:
        p = _Tags()
        p.feed(f"<div>{inert_html(payload)}</div>")
        assert p.tags == [("div", [])] and "".join(p.text) == plain(payload)


# --------------------------------------------------------------------------------------------------
# Every place of a running dashboard
# --------------------------------------------------------------------------------------------------

ALLOWED_TAGS = {"p", "strong", "em", "code", "ul", "li", "table", "thead", "tbody", "tr", "th", "td", "h3"}


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from app.server.main import Dashboard
    from app.server.state import ServerConfig
    from tests.server_support import ViserTestClient

    folder = P.write_hostile_folder(tmp_path_factory.mktemp("hostile") / "recordings")
    dash = Dashboard(ServerConfig(recordings_dir=folder.root, port=0), pipelines={}).start()
    client = ViserTestClient(dash.port)
    try:
        client.wait_for(
            lambda: any(m.startswith("**" + inert(folder.recording)) for m in client.markdowns()),
            timeout=30,
            what="the hostile recording's streams",
        )
        client.wait_for(lambda: any("Trial **" in m for m in client.markdowns()), what="the scores panel")
        client.wait_for(lambda: any("| pose |" in m for m in client.markdowns()), what="the summary")
        client.wait_for(lambda: any("track **1** (" in m for m in client.markdowns()), what="labels")
        yield dash, client, folder
    finally:
        client.close()
        dash.stop()


def _gui_of(client: Any, type_name: str) -> list[dict[str, Any]]:
    with client._lock:
        return [dict(g) for g in client.gui.values() if g["type"] == type_name]


def test_every_markdown_the_server_sends_is_text_and_shows_each_payload(hostile: Any) -> None:
    dash, client, folder = hostile
    help_text = (Path(__file__).resolve().parents[1] / "static" / "help.md").read_text(encoding="utf-8")
    texts: list[str] = []
    for m in client.markdowns():
        if m == help_text:
            continue
        tags, text = rendered(m)
        bad = [(t, a) for t, a in tags if t not in ALLOWED_TAGS or a]
        assert not bad, (m, bad)
        texts.append(text)
    every = "\n".join(texts)
    t = folder.texts
    for place in (
        "file name",
        "color topic",
        "topic",
        "topic 2",
        "schema",
        "schema 2",
        "metadata name",
        "metadata key",
        "metadata value",
        "metadata value 2",
        "metadata value 3",
        "track",
        "attribute pose",
        "attribute object",
        "attribute height",
        "attribute depth",
    ):
        assert one_line(t[place]) in every, place
    # the frame id is used for geometry only: it is not shown anywhere
    assert not dash.app.errors, dash.app.errors


def test_text_inputs_hold_the_stored_text_exactly(hostile: Any) -> None:
    _, client, folder = hostile
    t = folder.texts
    assert client.value("Note") == t["note"]
    for g in ("pose", "object", "height", "depth"):
        assert client.value(f"Trial {g}") == t[f"attribute {g}"]


def test_picker_options_labels_and_hints_are_plain_text(hostile: Any) -> None:
    _, client, folder = hostile
    (picker,) = [g for g in _gui_of(client, "GuiDropdownMessage") if g.get("label") == "Recording"]
    options = picker["options"]
    for name in (P.FILE_IFRAME, P.FILE_IMG, P.FILE_STYLE, P.FILE_CORRUPT):
        assert any(o.startswith(plain(name) + " — ") for o in options), name
    assert any(o.endswith("unreadable (DashboardError)") or "unreadable" in o for o in options)
    roles = [g for g in _gui_of(client, "GuiDropdownMessage") if g.get("label") == "color"]
    assert roles and folder.color_topic in roles[0]["options"]
    for g in client.gui.values():
        for key in ("label", "hint"):
            value = g.get(key)
            if isinstance(value, str):
                assert value == plain(value, 10_000), (key, value)


def test_a_notification_shows_the_bad_file_name_as_one_line(hostile: Any) -> None:
    dash, client, folder = hostile
    before = len(client.of_type("NotificationShowMessage"))
    client.set_value("Open path", P.FILE_CORRUPT)
    client.click("Open")
    client.wait_for(lambda: len(client.of_type("NotificationShowMessage")) > before, what="the notification")
    note = client.of_type("NotificationShowMessage")[-1]["props"]
    assert note["title"] == "Cannot open recording"
    assert P.FILE_CORRUPT in note["body"] and "\n" not in note["body"]
    assert re.search(r"[\x00-\x08\x0b-\x1f]", note["body"]) is None


def test_state_notify_and_report_error_make_text_plain(hostile: Any) -> None:
    dash, client, _ = hostile
    (cs,) = list(dash.app.client_states())
    before = len(client.of_type("NotificationShowMessage"))
    dash.app.report_error("Frame\nlistener", RuntimeError("line1\nline2 \u202e" + "x" * 2000), cs)
    client.wait_for(lambda: len(client.of_type("NotificationShowMessage")) > before, what="notification")
    props = client.of_type("NotificationShowMessage")[-1]["props"]
    assert props["title"] == "Frame listener"
    assert props["body"].startswith("line1 line2 \ufffd") and len(props["body"]) == 600
    dash.app.errors.clear()


def test_the_failed_panel_line_is_inert() -> None:
    """A panel that fails to build says so in its tab, its error message as text."""
    from app.server.extensions import _PANELS, register_panel
    from app.server.state import ServerConfig

    def broken(client: Any, app: Any, cs: Any) -> None:
        raise RuntimeError(P.IFRAME)

    register_panel("Broken", broken, order=95)
    try:
        import tempfile

        from app.server.main import Dashboard
        from tests.server_support import ViserTestClient

        with tempfile.TemporaryDirectory() as tmp:
            dash = Dashboard(ServerConfig(recordings_dir=Path(tmp), port=0), pipelines={}).start()
            c = ViserTestClient(dash.port)
            try:
                md = c.wait_for(
                    lambda: next((m for m in c.markdowns() if "panel failed" in m), None), what="failed line"
                )
                tags, text = rendered(md)
                assert [t for t, _ in tags] == ["p", "em"]
                assert text == f"Broken panel failed: RuntimeError: {one_line(P.IFRAME)}"
            finally:
                c.close()
                dash.stop()
    finally:
        _PANELS[:] = [p for p in _PANELS if p.title != "Broken"]


def test_pipeline_status_lines_are_inert() -> None:
    """A pipeline's error text (it can hold a file name or a topic) goes into its status line as text."""
    from types import SimpleNamespace

    from app.server.panels.pipelines import latency_summary, update_pipeline_status

    class Handle:
        content = ""

    md = Handle()
    worker = SimpleNamespace(
        cached=lambda i: None,
        fatal=f"cannot read {P.IFRAME}",
        failed={},
        status="error",
        processed=0,
        dropped=0,
    )
    cs = SimpleNamespace(handles={"pipeline_p_status": md}, extras={"workers": {"p": worker}})
    pool = SimpleNamespace(specs={"p": None}, known=lambda n: True, availability=lambda n: None)
    update_pipeline_status(SimpleNamespace(workers=pool), cs, 3)  # type: ignore[arg-type]
    tags, text = rendered(md.content)
    assert tags == [("p", [])] and text == "⚠ " + one_line(f"cannot read {P.IFRAME}")
    tags, text = rendered(latency_summary([(0, {P.SCRIPT: 2.0})]))
    assert [t for t, _ in tags] == ["p", "strong"] and one_line(P.SCRIPT) + ": 2.0" in text
