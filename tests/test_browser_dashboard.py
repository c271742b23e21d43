"""Dashboard end to end in a real headless Chromium (Debian's, via Playwright): load the page, pick the
sample, play, step, screenshot the canvas; the canvas is not blank and the frame index moved."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.server.main import Dashboard
from app.server.state import ServerConfig
from tests.browser import BrowserUnavailable, canvas_stats, chromium_page, main_canvas
from tests.server_support import write_recording

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _frame_index(page) -> int:
    text = page.get_by_text("Frame ", exact=False).filter(has_text=" / ").first.inner_text()
    return int(text.split("Frame ", 1)[1].split(" ", 1)[0])


def test_load_pick_play_step_screenshot(tmp_path: Path) -> None:
    root = tmp_path / "recordings"
    write_recording(root / "a_other.mcap", frames=10, width=320, height=240, with_depth=False)
    write_recording(root / "sample.mcap", frames=90, width=640, height=480)
    dash = Dashboard(ServerConfig(recordings_dir=root, port=0), pipelines={}).start()
    try:
        try:
            ctx = chromium_page(1280, 800)
            browser_page = ctx.__enter__()
        except BrowserUnavailable as e:
            pytest.skip(str(e))
        try:
            _, page = browser_page
            page.goto(f"http://127.0.0.1:{dash.port}/")
            page.get_by_text("Frame 0 /").first.wait_for(timeout=60_000)
            # pick the sample in the recording picker
            page.get_by_label("Recording", exact=True).first.click()
            page.get_by_role("option", name="sample.mcap", exact=False).first.click()
            page.get_by_text("Frame 0 / 89").first.wait_for(timeout=20_000)
            page.wait_for_timeout(800)
            canvas = main_canvas(page)
            first = canvas.screenshot()
            (tmp_path / "first.png").write_bytes(first)
            stats = canvas_stats(first)
            assert stats["std"] > 15 and stats["colors"] > 30, stats
            # play for a moment, then pause
            page.get_by_role("button", name="Play").click()
            # playback advances: wait until it is past frame 5, however fast this machine plays
            # (a fixed second reached frame 3 on a cold CI start), then pause
            page.wait_for_function(
                "() => { const m = document.body.innerText.match(/Frame (\\d+) \\//); return m && +m[1] > 5; }",
                timeout=30_000,
            )
            page.get_by_role("button", name="Pause").click()
            page.get_by_role("button", name="Play").wait_for(timeout=10_000)
            page.wait_for_timeout(600)  # the last frame sent before the pause has arrived
            played = _frame_index(page)
            assert played > 5
            # step with the buttons and with the F hotkey
            page.get_by_role("button", name="+1", exact=True).click()
            page.get_by_text(f"Frame {played + 1} /").first.wait_for(timeout=10_000)
            page.keyboard.press("f")
            page.get_by_text(f"Frame {played + 2} /").first.wait_for(timeout=10_000)
            page.wait_for_timeout(500)
            shot = canvas.screenshot()
            (tmp_path / "stepped.png").write_bytes(shot)
            assert canvas_stats(shot)["std"] > 15
            assert shot != first
            page.screenshot(path=str(tmp_path / "page.png"))
        finally:
            ctx.__exit__(None, None, None)
    finally:
        dash.stop()


# Runs before the page's own scripts: records anything a payload could add or run, even for a moment.
_WATCH = """
window.__seen = [];
new MutationObserver((records) => {
  for (const r of records) for (const n of r.addedNodes) {
    if (!(n instanceof Element)) continue;
    for (const e of [n, ...n.querySelectorAll("*")]) {
      const tag = e.tagName.toLowerCase();
      const href = e.getAttribute("href") || "", src = e.getAttribute("src") || "";
      if ((e.id || "").startsWith("pwned") || tag === "iframe" || (tag === "script" && e.closest("body"))
          || href.startsWith("javascript") || href.includes("evil.example") || src.includes("pwned")
          || (tag === "style" && /body\\s*\\{\\s*visibility:\\s*hidden|\\*\\s*\\{\\s*display:\\s*none/.test(e.textContent || "")))
        window.__seen.push(`${tag}#${e.id} href=${href.slice(0, 80)} src=${src.slice(0, 80)} ${(e.textContent || "").slice(0, 80)}`);
    }
  }
}).observe(document, {childList: true, subtree: true});
"""


def _one_line(s: str) -> str:
    return " ".join(s.split())


def _text_field(page, label: str):
    """The text input or textarea of the control labelled ``label``. viser's text controls do not give
    the input the id their label's ``for`` names, so ``get_by_label`` finds nothing: the field is the
    one in the label's row."""
    exact = page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$"))
    return exact.locator("xpath=ancestor::div[.//input or .//textarea][1]").locator("input, textarea").first


def test_hostile_text_from_files_and_the_label_database_is_text_in_chromium(tmp_path: Path) -> None:
    """A folder whose first recording (it opens without a click) carries script, markup and markdown in
    its file name, topics, schemas, frame id and metadata, and whose label database carries them in a
    track name, raters, notes and score attributes: nothing runs, nothing is added, the page stays
    visible, and each text reads as itself."""
    from tests import payloads as P

    folder = P.write_hostile_folder(tmp_path / "recordings")
    t = folder.texts
    dash = Dashboard(ServerConfig(recordings_dir=folder.root, port=0), pipelines={}).start()
    try:
        try:
            ctx = chromium_page(1400, 900)
            _, page = ctx.__enter__()
        except BrowserUnavailable as e:
            pytest.skip(str(e))
        try:
            page.add_init_script(_WATCH)
            page.goto(dash.url)
            streams = page.get_by_text(_one_line(P.FILE_IFRAME), exact=False).first
            streams.wait_for(timeout=120_000)  # visible: no payload hid the page
            page.wait_for_timeout(1500)  # time for anything that would run to run
            body = page.evaluate("document.body.innerText")
            text = _one_line(body)
            for place in ("file name", "color topic", "topic", "topic 2", "schema", "schema 2"):
                assert _one_line(t[place]) in text, place
            for place in (
                "metadata name",
                "metadata key",
                "metadata value",
                "metadata value 2",
                "metadata value 3",
            ):
                assert _one_line(t[place]) in text, place
            # the picker lists every file by its name, the corrupt one as unreadable; the role dropdowns
            # list the topics (Mantine keeps the options of a closed dropdown in the page)
            options = page.evaluate("[...document.querySelectorAll('[role=option]')].map(e => e.textContent)")
            for name in (P.FILE_IFRAME, P.FILE_IMG, P.FILE_STYLE):
                assert any(o.startswith(name + " — ") and "frames" in o for o in options), name
            assert P.FILE_CORRUPT + " — unreadable (DashboardError)" in options
            for place in ("color topic", "topic", "topic 2"):
                assert t[place] in options, place
            # a notification naming a hostile file
            _text_field(page, "Open path").fill(P.FILE_CORRUPT)
            page.get_by_role("button", name="Open", exact=True).click()
            page.get_by_text("Cannot open recording", exact=False).first.wait_for(timeout=30_000)
            assert _one_line(P.FILE_CORRUPT) in _one_line(page.evaluate("document.body.innerText"))
            # the Labels tab: the track's name (the status line shows its first 80 characters)
            page.get_by_role("tab", name="Labels").click()
            page.get_by_text(f"track 1 ({t['track'][:60]}", exact=False).first.wait_for(timeout=30_000)
            # the Scores tab: the stored note and attributes in their fields, the attributes in the summary
            page.get_by_role("tab", name="Scores").click()
            note = _text_field(page, "Note")
            note.wait_for(timeout=30_000)
            page.wait_for_function(
                "v => [...document.querySelectorAll('textarea')].some(e => e.value === v)",
                arg=t["note"],
                timeout=30_000,
            )
            assert note.input_value() == t["note"]
            summary = _one_line(page.evaluate("document.body.innerText"))
            for g in ("pose", "object", "height", "depth"):
                assert _one_line(t[f"attribute {g}"]) in summary, g
            page.get_by_text("Trial attributes", exact=True).first.click()
            for g in ("pose", "object", "height", "depth"):
                field = _text_field(page, f"Trial {g}")
                field.wait_for(timeout=30_000)
                assert field.input_value() == t[f"attribute {g}"], g
            # a rater typed in (the one stored with the second score) loads that score's note
            _text_field(page, "Rater").fill(t["rater"])
            page.wait_for_function(
                "v => [...document.querySelectorAll('textarea')].some(e => e.value === v)",
                arg=t["note 2"],
                timeout=30_000,
            )
            page.wait_for_timeout(1000)
            # nothing ran, nothing was added, the page is visible
            assert page.evaluate("window.__pwned") is None
            assert page.evaluate("document.title") != "pwned"
            assert page.evaluate("window.__seen") == []
            assert page.evaluate("document.querySelectorAll('iframe, [id^=pwned]').length") == 0
            assert page.evaluate("getComputedStyle(document.body).visibility") == "visible"
            assert page.get_by_role("tab", name="Scores").is_visible()
        finally:
            ctx.__exit__(None, None, None)
    finally:
        dash.stop()
