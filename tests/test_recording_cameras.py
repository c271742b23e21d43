"""Stream roles keep a camera together: colour, depth and CameraInfo from one camera (topic prefix,
frame_id or a depth CameraInfo registered to the colour one), on the real Spot bags and made-up rigs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.recording import Recording
from app.recording.cameras import camera_key, camera_names, same_camera
from app.recording.convert import convert_bag
from app.recording.writer import RecordingWriter
from pipelines.common.camera import pinhole_camera


def test_camera_keys() -> None:
    assert camera_key("/spot/camera/hand_color/image") == "spot/hand"
    assert camera_key("/spot/camera/hand_mono/image/compressed") == "spot/hand"
    assert (
        camera_key("/spot/depth/frontleft/image")
        == camera_key("/spot/camera/frontleft/image")
        == "spot/frontleft"
    )
    assert camera_key("/camera/color/image_raw/compressed") == camera_key(
        "/camera/aligned_depth_to_color/image_raw"
    )
    assert camera_key("/camera/color/camera_info") == camera_key("/camera/depth/image_raw") == ""
    names = camera_names(["/spot/camera/hand_color/image", "/spot/depth/frontleft/image"])
    assert names == {"/spot/camera/hand_color/image": "hand", "/spot/depth/frontleft/image": "frontleft"}
    assert not same_camera("/spot/camera/hand_color/image", "/spot/depth/frontleft/image")


@pytest.mark.parametrize("bag", ["raw", "compressed"])
def test_spot_bag_roles_keep_one_camera(
    shared_dir: Path, tmp_path: Path, bag: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """The Spot bags: hand colour and mono, frontleft grey and depth. The colour is the hand camera's,
    which has no depth: no depth role (it used to take frontleft's). --camera frontleft takes both."""
    out = tmp_path / f"{bag}.mcap"
    convert_bag(shared_dir / "data" / "spot" / f"{bag}.bag", out)
    suffix = "" if bag == "raw" else "/compressed"
    with Recording.open(out) as rec:
        assert rec.roles == {"color": f"/spot/camera/hand_color/image{suffix}"}
        cams = {c.name: c.streams for c in rec.cameras()}
    assert cams == {
        "frontleft": {
            "image": [f"/spot/camera/frontleft/image{suffix}"],
            "depth": [f"/spot/depth/frontleft/image{suffix}"],
        },
        "hand": {
            "image": [f"/spot/camera/hand_color/image{suffix}", f"/spot/camera/hand_mono/image{suffix}"]
        },
    }
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    table = capsys.readouterr().out
    assert (
        "camera frontleft: depth /spot/depth/frontleft" in table
        and "camera hand: image /spot/camera/hand_color" in table
    )
    assert main(["info", str(out), "--camera", "frontleft", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["roles"] == {
        "color": f"/spot/camera/frontleft/image{suffix}",
        "depth": f"/spot/depth/frontleft/image{suffix}",
    }
    with Recording.open(out, roles=info["roles"]) as rec:  # one frame: grey 640x480 and its depth 424x240
        frame = rec.frame(0)
        assert frame.color is not None and frame.color.shape[:2] == (480, 640)
        assert frame.depth_m is not None and frame.depth_m.shape == (240, 424)
    assert main(["info", str(out), "--camera", "back"]) == 2
    assert "no such camera; cameras: frontleft, hand" in capsys.readouterr().err


def _rig(path: Path, depth_frame: str) -> None:
    """A stereo rig: colour on the left, grey on the right, depth computed on the right camera's topics
    whose CameraInfo says ``depth_frame``; each camera with its own CameraInfo."""
    left = pinhole_camera(64, 48, 60.0, frame_id="left_optical")
    right = pinhole_camera(64, 48, 70.0, frame_id="right_optical")
    depth_cam = pinhole_camera(64, 48, 60.0 if depth_frame == "left_optical" else 70.0, frame_id=depth_frame)
    rgb = np.zeros((48, 64, 3), np.uint8)
    with RecordingWriter(path) as w:
        for i in range(2):
            t = 1_000_000_000 + i * 33_333_333
            w.write_camera_info("/rig/left/camera_info", t, left)
            w.write_compressed_image("/rig/left/color/image_raw/compressed", t, rgb, frame_id="left_optical")
            w.write_camera_info("/rig/right/camera_info", t, right)
            w.write_image(
                "/rig/right/mono/image_raw",
                t,
                rgb[:, :, 0].copy(),
                encoding="mono8",
                frame_id="right_optical",
            )
            w.write_camera_info("/rig/right/depth/camera_info", t, depth_cam)
            w.write_depth_mm("/rig/right/depth/image_raw", t, np.ones((48, 64)), frame_id=depth_frame)


def test_a_depth_registered_to_the_colour_camera_pairs_with_it(tmp_path: Path) -> None:
    # depth in the right camera's frame: another camera than the colour, not paired
    _rig(tmp_path / "apart.mcap", "right_optical")
    with Recording.open(tmp_path / "apart.mcap") as rec:
        assert rec.roles == {
            "color": "/rig/left/color/image_raw/compressed",
            "camera_info": "/rig/left/camera_info",
        }
    # the same topics, the depth registered to the colour camera (its CameraInfo's frame_id is the left's)
    _rig(tmp_path / "registered.mcap", "left_optical")
    with Recording.open(tmp_path / "registered.mcap") as rec:
        assert rec.roles == {
            "color": "/rig/left/color/image_raw/compressed",
            "depth": "/rig/right/depth/image_raw",
            "camera_info": "/rig/left/camera_info",
            "depth_camera_info": "/rig/right/depth/camera_info",
        }
