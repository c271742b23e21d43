"""``make run``'s sample in a real headless Chromium with both pipelines on, their default backends and the
shared models: ticking the two "Run" boxes brings keypoints, the object mask, the Kalman box and the
translucent predicted robot; each layer is checked by toggling it and seeing the canvas change."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from app.server.main import Dashboard
from app.server.state import ServerConfig
from tests.browser import BrowserUnavailable, chromium_page, main_canvas

pytestmark = [pytest.mark.browser, pytest.mark.slow]

MODELS = Path(__file__).resolve().parents[1].parent / "shared" / "models"
SAMPLE = "sample_handover.mcap"
STATUS_JS = """() => {
  const t = document.body.innerText;
  return (t.match(/✓ frame 0\\b/g) || []).length;
}"""


def _changes_when_toggled(
    page, canvas, label: str, out: Path, wait_s: float = 15.0, shots: list | None = None
) -> tuple[float, float]:
    """Untick ``label``, then tick it again: the canvas changes both times (the mean absolute pixel
    difference of each change, 0..255). ``shots`` receives the canvas without the layer, then with it."""
    import cv2
    import numpy as np

    clip = canvas.bounding_box()

    def shot() -> np.ndarray:  # the page clipped to the canvas (the canvas itself never counts as stable)
        png = page.screenshot(clip=clip, timeout=120_000)  # software WebGL of two robots is slow
        return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE).astype(float)

    box = page.get_by_label(label, exact=True).first
    assert box.is_checked(), f"{label} is not on by default"
    diffs = []
    for state in (False, True):
        before = shot()
        box.set_checked(state)
        changed = 0.0
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:  # until the next frame with (or without) the layer arrives
            page.wait_for_timeout(300)
            now = shot()
            changed = float(np.abs(now - before).mean())
            if changed > 0.05:
                break
        cv2.imwrite(str(out / f"{label.split()[0].lower()}_{'on' if state else 'off'}.png"), now)
        diffs.append(changed)
        if shots is not None:
            shots.append(now)
    return diffs[0], diffs[1]


def _share_on_the_held_object(dash, recording: Path, canvas: dict, off, on) -> float:
    """The share of the canvas pixels the mask layer changes that lie on the held object: its labelled
    box in the shown frame (the recording's ``NAME.gt/``), mapped to the canvas through the tab's camera
    (as a click on the image maps back), grown by a tenth of its size for the outline's width."""
    import numpy as np

    from app.labels.geometry import world_to_screen

    cs = next(iter(dash.app.client_states()))
    boxes = np.loadtxt(recording.with_suffix(".gt") / "groundtruth.txt", delimiter=",", ndmin=2)
    x, y, w, h = boxes[max(cs.shown_index, 0)]
    cam = cs.client.camera
    corners = np.array([[x - 0.1 * w, y - 0.1 * h], [x + 1.1 * w, y + 1.1 * h]], float)
    world = cs.extras["view2d"].frame_pixel_to_world(corners)
    screen = [
        world_to_screen(p, position=cam.position, look_at=cam.look_at, up=cam.up_direction,
                        fov_y_rad=cam.fov, aspect=cam.aspect)
        for p in world
    ]  # fmt: skip
    (u0, v0), (u1, v1) = ((s[0] * canvas["width"], s[1] * canvas["height"]) for s in screen)
    changed = np.abs(on - off) > 40
    assert changed.sum() >= 20, "the mask layer changes almost nothing"
    vs, us = np.nonzero(changed)
    inside = (us >= min(u0, u1)) & (us <= max(u0, u1)) & (vs >= min(v0, v1)) & (vs <= max(v0, v1))
    return float(inside.mean())


def test_both_pipelines_show_every_layer(tmp_path: Path) -> None:
    pytest.importorskip("mediapipe")
    pytest.importorskip("torch")
    if not (MODELS / "nanotrack_v2_backbone.onnx").is_file():
        pytest.skip(f"no NanoTrack weights in {MODELS}")
    from app.generate.sample import generate_sample

    root = tmp_path / "recordings"
    generate_sample(root / SAMPLE, frames_per_variation=2)
    cfg = ServerConfig(recordings_dir=root, port=0, initial_recording=SAMPLE, models_dir=MODELS)
    dash = Dashboard(cfg).start()
    try:
        try:
            ctx = chromium_page(1200, 760)
            _, page = ctx.__enter__()
        except BrowserUnavailable as e:
            pytest.skip(str(e))
        try:
            page.goto(dash.url)
            page.get_by_text("Frame 0 / 7").first.wait_for(timeout=60_000)
            page.get_by_role("tab", name="Pipelines").click()
            runs = page.get_by_label("Run", exact=True)
            runs.nth(1).wait_for(timeout=60_000)
            deadline = time.monotonic() + 90.0  # enabled once each pipeline's runner has imported
            while not (runs.nth(0).is_enabled() and runs.nth(1).is_enabled()):
                assert time.monotonic() < deadline, "the pipelines' Run boxes stay disabled"
                page.wait_for_timeout(200)
            t0 = time.monotonic()
            runs.nth(0).check()
            runs.nth(1).check()
            page.wait_for_function(f"() => ({STATUS_JS})() >= 2", timeout=60_000)
            both_s = time.monotonic() - t0
            (tmp_path / "both_s.txt").write_text(f"{both_s:.2f}\n")
            page.screenshot(path=str(tmp_path / "pipelines.png"))
            assert "no person detected" not in page.inner_text("body")
            # 2D: each layer on the image
            page.get_by_role("tab", name="View").click()
            canvas = main_canvas(page)
            for label in ("Skeleton", "Object mask", "Kalman box ± 2σ"):
                shots: list = []
                off, on = _changes_when_toggled(page, canvas, label, tmp_path, shots=shots)
                assert off > 0.05 and on > 0.05, (label, off, on)
                if label == "Object mask":
                    share = _share_on_the_held_object(dash, root / SAMPLE, canvas.bounding_box(), *shots)
                    assert share >= 0.7, (
                        f"{share:.2f} of the mask layer lies on the held object; see {tmp_path}"
                    )
            # 3D: the predicted robot beside the recorded one (the point cloud off: software WebGL is slow)
            page.get_by_label("View", exact=True).first.click()
            page.get_by_role("option", name="3D scene", exact=False).first.click()
            page.get_by_text("3D layers").first.click()
            page.get_by_label("Predicted pose (translucent)", exact=True).first.wait_for(state="visible")
            page.get_by_label("Depth point cloud", exact=True).first.set_checked(False, timeout=60_000)
            page.wait_for_timeout(3000)  # the robots' meshes load
            off, on = _changes_when_toggled(
                page, canvas, "Predicted pose (translucent)", tmp_path, wait_s=60.0
            )
            assert off > 0.05 and on > 0.05, ("Predicted pose", off, on)
            # the sample's aim is 10 s (measured 5-7 s here at a load average of 15, once 13 s); a loaded
            # CI machine gets three times that before this fails
            assert both_s <= 30.0, f"both pipelines' first results took {both_s:.1f} s"
        finally:
            ctx.__exit__(None, None, None)
    finally:
        dash.stop()
