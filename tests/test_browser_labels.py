"""A real Chromium draws a box by mouse (shift-drag) on the dashboard's image, reloads, finds it again.

It also measures how long the drawn box takes to reach the browser after the mouse button goes up:
the time until the page's websocket receives the frame with the box drawn in it (decoded and checked
here). Screenshots are not used for timing: under software WebGL one takes 0.5-1.5 s. Frame arrival times
are when Playwright hands the websocket frame to Python while the test waits inside Playwright.
Run: ``.venv/bin/pytest tests/test_browser_labels.py -s`` (prints the latency).
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]

P0, P1 = (200.0, 150.0), (360.0, 300.0)  # image pixels of the box to draw
GREEN = np.array([40, 230, 90])  # the panel's keyframe colour (C_KEY), drawn into the frame


def _tab(d: Any, after: set[int]) -> Any:
    for cs in d.app.client_states():
        tab = cs.extras.get("labels")
        if cs.client_id not in after and tab is not None and tab.view2d is not None and tab.view2d.fitted:
            return tab
    return None


def _wait(pred: Any, timeout: float, what: str, page: Any = None) -> Any:
    """Poll ``pred``; with ``page``, wait inside Playwright so its events (websocket frames) keep flowing."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        out = pred()
        if out:
            return out
        if page is not None:
            page.wait_for_timeout(5)
        else:
            time.sleep(0.02)
    raise TimeoutError(f"timed out waiting for {what}")


def _screen(tab: Any, uv: Any, canvas: dict[str, float]) -> tuple[float, float]:
    from app.labels.geometry import world_to_screen

    cam = tab.client.camera
    world = tab.view2d.frame_pixel_to_world(np.array([uv], dtype=float))[0]
    s = world_to_screen(
        world,
        position=cam.position,
        look_at=cam.look_at,
        up=cam.up_direction,
        fov_y_rad=cam.fov,
        aspect=cam.aspect,
    )
    return canvas["x"] + s[0] * canvas["width"], canvas["y"] + s[1] * canvas["height"]


def _fitted(tab: Any, canvas: dict[str, float]) -> bool:
    """The browser's camera looks at the image so that the box to draw lies inside the canvas."""
    try:
        pts = [_screen(tab, p, canvas) for p in (P0, P1)]
    except Exception:  # noqa: BLE001 - no camera state yet
        return False
    return all(
        canvas["x"] + 10 < x < canvas["x"] + canvas["width"] - 10
        and canvas["y"] + 10 < y < canvas["y"] + canvas["height"] - 10
        for x, y in pts
    )


def _canvas(page: Any) -> dict[str, float] | None:
    boxes = [b for b in (c.bounding_box() for c in page.locator("canvas").all()) if b]
    return max(boxes, key=lambda b: b["width"] * b["height"]) if boxes else None


class FrameLog:
    """Every websocket frame the page receives: (arrival perf_counter, payload)."""

    def __init__(self, page: Any) -> None:
        self.frames: list[tuple[float, bytes]] = []
        self.lock = threading.Lock()
        page.on("websocket", self._socket)

    def _socket(self, ws: Any) -> None:
        ws.on("framereceived", self._frame)

    def _frame(self, payload: Any) -> None:
        if isinstance(payload, bytes | bytearray):
            with self.lock:
                self.frames.append((time.perf_counter(), bytes(payload)))

    def images_after(self, t0: float) -> list[tuple[float, np.ndarray]]:
        from app.server.browser import decode_window

        out = []
        with self.lock:
            frames = [(t, p) for t, p in self.frames if t >= t0]
        for t, payload in frames:
            try:
                messages = decode_window(payload)
            except Exception:  # noqa: BLE001 - not a viser message window
                continue
            for m in messages:
                data = None
                if m.get("type") == "ImageMessage" and m.get("name") == "/view2d/image":
                    data = m["props"]["_data"]
                elif m.get("type") == "SceneNodeUpdateMessage" and m.get("name") == "/view2d/image":
                    data = m.get("updates", {}).get("_data")
                if data:
                    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
                    if img is not None:
                        out.append((t, img[:, :, ::-1]))
        return out


def _has_box(img: np.ndarray) -> bool:
    """The keyframe-green top edge of the P0-P1 box is in this (640x480) frame."""
    y = int(round(P0[1]))
    band = img[y - 2 : y + 3, int(P0[0]) + 6 : int(P1[0]) - 6].astype(int)
    return bool((np.abs(band - GREEN).sum(axis=2) < 120).any(axis=0).mean() > 0.8)


def test_draw_box_by_mouse_reload_and_find_it(tmp_path: Path) -> None:
    from app.server.main import Dashboard
    from app.server.state import ServerConfig
    from tests.browser import BrowserUnavailable, chromium_page
    from tests.server_support import write_recording

    write_recording(tmp_path / "scene.mcap", frames=10, width=640, height=480)
    d = Dashboard(ServerConfig(recordings_dir=tmp_path, port=0, initial_recording="scene.mcap")).start()
    try:
        with chromium_page(1400, 860) as (_browser, page):
            log = FrameLog(page)
            page.goto(d.url)
            tab = _wait(lambda: _tab(d, set()), 60, "the tab's 2D view", page)
            canvas = _wait(lambda: _canvas(page), 30, "the canvas")
            try:
                # the dashboard's own fit, not pushed again: a look-at lost in the fit (seen: (-3, -3.7,
                # -3), the browser's default view direction) is a black tab for a user too
                _wait(lambda: _fitted(tab, canvas), 30, "the camera fitted to the image", page)
            except TimeoutError:
                cam = tab.client.camera
                raise AssertionError(
                    f"camera {cam.position} -> {cam.look_at} fov {cam.fov} aspect {cam.aspect}; canvas {canvas}; "
                    f"image {tab.view2d.size}"
                ) from None
            time.sleep(0.3)
            a, b = _screen(tab, P0, canvas), _screen(tab, P1, canvas)
            page.mouse.move(*a)
            page.keyboard.down("Shift")
            page.mouse.down()
            for k in range(1, 11):
                page.mouse.move(a[0] + (b[0] - a[0]) * k / 10, a[1] + (b[1] - a[1]) * k / 10)
                time.sleep(0.03)
            t_up = time.perf_counter()
            page.mouse.up()
            page.keyboard.up("Shift")
            try:
                shown = _wait(
                    lambda: next(((t, im) for t, im in log.images_after(t_up) if _has_box(im)), None),
                    10,
                    "a frame with the drawn box at the browser",
                    page,
                )
            except TimeoutError:
                ims = log.images_after(t_up)
                if ims:
                    cv2.imwrite(str(tmp_path / "last.png"), ims[-1][1][:, :, ::-1])
                raise AssertionError(
                    f"{len(ims)} frames after mouse-up, none with the box; keys {tab.store.keys('scene.mcap', 1)}; "
                    f"screen points {a} {b}; see {tmp_path}"
                ) from None
            latency_ms = (shown[0] - t_up) * 1e3
            key = _wait(lambda: tab.store.keys("scene.mcap", 1), 5, "the stored key")[0]
            # a screen pixel is under an image pixel here: the box is where the mouse drew it
            assert key.box_xywh == pytest.approx((P0[0], P0[1], P1[0] - P0[0], P1[1] - P0[1]), abs=1.5)
            print(f"\ndrawn box reached the browser {latency_ms:.0f} ms after mouse-up")
            (tmp_path / "latency_ms.txt").write_text(f"{latency_ms:.1f}\n")
            assert latency_ms < 1000, f"the box took {latency_ms:.0f} ms to reach the browser"

            first = tab.cs.client_id
            t_reload = time.perf_counter()
            page.reload()
            tab2 = _wait(lambda: _tab(d, {first}), 60, "the reloaded tab", page)
            # the reloaded page's websocket receives a frame with the box drawn in it
            _wait(
                lambda: any(_has_box(im) for _t, im in log.images_after(t_reload)),
                30,
                "the box in the reloaded page",
                page,
            )
            with contextlib.suppress(Exception):  # for a person to look at; slow under software WebGL
                page.screenshot(path=str(tmp_path / "after_reload.png"), timeout=20_000)
            lab = tab2.label()
            assert lab is not None and lab.box_xywh == key.box_xywh and lab.keyframe
            assert not d.app.errors, d.app.errors
    except BrowserUnavailable as e:
        pytest.skip(str(e))
    finally:
        d.stop()
