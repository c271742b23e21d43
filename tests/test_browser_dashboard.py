"""Dashboard end to end in a real headless Chromium (Debian's, via Playwright): load the page, pick the
sample, play, step, screenshot the canvas; the canvas is not blank and the frame index moved."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.server.main import Dashboard
from app.server.state import ServerConfig
from tests.browser import BrowserUnavailable, canvas_stats, chromium_page
from tests.server_support import write_recording

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _main_canvas(page):
    """The 3D viewport's canvas (the largest one on the page)."""
    canvases = page.locator("canvas")
    best, area = canvases.first, -1.0
    for i in range(canvases.count()):
        box = canvases.nth(i).bounding_box()
        if box and box["width"] * box["height"] > area:
            best, area = canvases.nth(i), box["width"] * box["height"]
    return best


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
            canvas = _main_canvas(page)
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
