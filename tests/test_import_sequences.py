"""import-video on image folders (OTB, GOT-10k) and without a calibration, import-rgbd, and their bad input."""

from __future__ import annotations

import json
import math
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from app.constants import (
    ROLE_CAMERA_INFO,
    ROLE_COLOR,
    ROLE_DEPTH,
    ROLE_DEPTH_CAMERA_INFO,
    ROLE_GT_BOX,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_GT_BOX,
)
from app.recording import Recording
from app.recording.calibration import META_CALIBRATION
from app.recording.errors import RecordingError
from app.recording.import_output import META_SOURCE
from app.recording.import_sources import image_header_size
from app.recording.import_video import import_sequence


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run the CLI; argparse usage errors (SystemExit) count as their exit code."""
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = int(e.code or 0)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _mcap_read(path: Path) -> tuple[dict[str, int], dict[str, dict[str, str]], dict[str, list]]:
    """Counts per topic, metadata and decoded messages, read with the mcap library itself."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts = {
            summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()
        }
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        decoded: dict[str, list] = {}
        for _schema, channel, message, ros in reader.iter_decoded_messages(
            topics=[TOPIC_COLOR_INFO, TOPIC_DEPTH]
        ):
            decoded.setdefault(channel.topic, []).append((message.log_time, ros))
        for _schema, channel, message in reader.iter_messages(topics=[TOPIC_GT_BOX, TOPIC_COLOR]):
            decoded.setdefault(channel.topic, []).append((message.log_time, message.data))
    return counts, meta, decoded


def _only_one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# --- OTB ------------------------------------------------------------------------------------------


def test_otb_coke_imports_with_its_boxes(
    shared_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seq = shared_dir / "data" / "otb_coke"
    out = tmp_path / "coke.mcap"
    rc, stdout, err = _cli(["import-video", str(seq), "--out", str(out)], capsys)
    assert rc == 0, err
    assert "nominal pinhole (60 deg horizontal field of view), fx = fy = 554.3 px" in err
    assert "frames are 30 fps apart" in err
    assert "291 frames 640x480" in stdout
    rows = [
        [float(v) for v in line.replace("\t", ",").replace(" ", ",").split(",") if v]
        for line in (seq / "groundtruth_rect.txt").read_text().splitlines()
        if line.strip()
    ]
    assert len(rows) == 291
    want0 = [rows[0][0] - 1, rows[0][1] - 1, rows[0][2], rows[0][3]]

    # NAME.gt/ in GOT-10k form, 0-based, where track / eval look for it
    from app.eval.tracking import gt_from_got10k

    gt = gt_from_got10k(out.with_suffix(".gt"), 291)
    assert gt is not None
    np.testing.assert_allclose(gt.boxes[0], want0)
    np.testing.assert_allclose(gt.boxes[:, :2], np.asarray(rows)[:, :2] - 1)
    np.testing.assert_allclose(gt.boxes[:, 2:], np.asarray(rows)[:, 2:])
    assert not gt.absent.any()
    assert (out.with_suffix(".gt") / "cover.label").read_text().split() == ["8"] * 291

    with Recording.open(out) as rec:
        assert len(rec) == 291
        assert {ROLE_COLOR, ROLE_CAMERA_INFO, ROLE_GT_BOX} <= set(rec.roles)
        f0 = rec.frame(0)
        assert f0.camera is not None
        assert f0.camera.fx == pytest.approx(320 / math.tan(math.radians(30)))
        assert (f0.camera.cx, f0.camera.cy) == (319.5, 239.5)
        # the JPEG is stored as it was: the decoded frame is the file's decoded pixels
        want = cv2.cvtColor(cv2.imread(str(seq / "img" / "0001.jpg")), cv2.COLOR_BGR2RGB)
        assert f0.color is not None
        np.testing.assert_array_equal(f0.color, want)
        assert f0.extras[ROLE_GT_BOX]["box_xywh"] == want0
        assert rec.metadata[META_CALIBRATION]["nominal"] == "true"
        assert rec.metadata[META_SOURCE]["kind"] == "otb"

    # the mcap library's own reader: every topic, the bytes of frame 0, K and the nominal flag
    counts, meta, msgs = _mcap_read(out)
    assert counts == {TOPIC_COLOR: 291, TOPIC_COLOR_INFO: 291, TOPIC_GT_BOX: 291}
    assert meta[META_CALIBRATION]["nominal"] == "true" and meta[META_CALIBRATION]["hfov_deg"] == "60"
    assert meta[META_SOURCE]["fps_assumed"] == "true"
    t0, info0 = msgs[TOPIC_COLOR_INFO][0]
    assert list(info0.k) == pytest.approx([554.256, 0, 319.5, 0, 554.256, 239.5, 0, 0, 1], abs=1e-3)
    assert msgs[TOPIC_COLOR_INFO][1][0] - t0 == round(1e9 / 30)
    assert json.loads(msgs[TOPIC_GT_BOX][0][1])["box_xywh"] == want0

    # info says the calibration is nominal
    rc, stdout, _ = _cli(["info", str(out)], capsys)
    assert rc == 0 and "handover_studio.calibration: nominal=true" in stdout


@pytest.mark.slow
def test_track_starts_from_the_imported_otb_box(
    shared_dir: Path, models_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "coke.mcap"
    r = import_sequence(
        shared_dir / "data" / "otb_coke" / "img", out, resize_width=320
    )  # its img/ also works
    assert r.frames == 291 and r.gt_dir == tmp_path / "coke.gt"
    rc, _, err = _cli(
        [
            "track",
            str(out),
            "--init-box",
            "gt",
            "--max-frames",
            "3",
            "--models-dir",
            str(models_dir),
            "--out",
            str(tmp_path / "trk"),
        ],
        capsys,
    )
    assert rc == 0, err
    first = (tmp_path / "trk" / "boxes.txt").read_text().splitlines()[0]
    x, y, w, h = (float(v) for v in first.split(","))
    assert (x, y, w, h) == pytest.approx((148.5, 79.5, 24, 40), abs=0.01)  # (298-1, 160-1, 48, 80) / 2
    assert json.loads((tmp_path / "trk" / "metrics.json").read_text())["n_frames"] == 3


def test_otb_layout_with_tab_and_space_separated_boxes(tmp_path: Path) -> None:
    seq = tmp_path / "Toy"
    (seq / "img").mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(seq / "img" / f"{i + 1:04d}.jpg"), np.full((40, 50, 3), 90, np.uint8))
    (seq / "groundtruth_rect.txt").write_text("11\t21\t8\t9\n12 22 8 9\n13,\t23, 8, 9\n")
    r = import_sequence(seq, tmp_path / "toy.mcap", fps=25)
    assert r.frames == 3 and r.gt_dir == tmp_path / "toy.gt"
    assert (tmp_path / "toy.gt" / "groundtruth.txt").read_text().split() == [
        "10,20,8,9",
        "11,21,8,9",
        "12,22,8,9",
    ]
    with Recording.open(r.out) as rec:
        assert rec.metadata[META_SOURCE]["ground_truth"] == (
            "toy.gt/ from groundtruth_rect.txt (OTB, 1-based, x and y less 1)"
        )


# --- GOT-10k --------------------------------------------------------------------------------------


def _got10k_folder(
    root: Path, n: int = 5, size: tuple[int, int] = (64, 48)
) -> tuple[Path, list[list[float]]]:
    seq = root / "GOT-10k_Val_000001"
    seq.mkdir(parents=True)
    w, h = size
    boxes = []
    for i in range(n):
        img = np.full((h, w, 3), 40, np.uint8)
        x, y = 4 + 6 * i, 10 + 2 * i
        img[y : y + 12, x : x + 10] = (0, 0, 250)
        cv2.imwrite(str(seq / f"{i + 1:08d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 98])
        boxes.append([x + 0.5, y + 0.25, 10.0, 12.0])
    (seq / "groundtruth.txt").write_text("".join(",".join(f"{v:.4f}" for v in b) + "\n" for b in boxes))
    (seq / "absence.label").write_text("0\n0\n0\n1\n0\n")
    (seq / "cover.label").write_text("8\n7\n5\n0\n8\n")
    return seq, boxes


def test_got10k_folder_imports_with_absence_and_cover(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seq, boxes = _got10k_folder(tmp_path)
    out = tmp_path / "out" / "val1.mcap"
    rc, stdout, err = _cli(
        ["import-video", str(seq), "--out", str(out), "--fps", "10", "--resize", "32"], capsys
    )
    assert rc == 0, err
    assert "no calibration given" in err and "fps apart" not in err  # the rate was given
    gt_dir = out.with_suffix(".gt")
    # 0-based boxes as given, halved by --resize 32; the absent frame written as 0,0,0,0
    lines = (gt_dir / "groundtruth.txt").read_text().splitlines()
    assert lines[0] == "2.25,5.125,5,6"
    assert lines[3] == "0,0,0,0"
    assert (gt_dir / "absence.label").read_text().split() == ["0", "0", "0", "1", "0"]
    assert (gt_dir / "cover.label").read_text().split() == ["8", "7", "5", "0", "8"]
    with Recording.open(out) as rec:
        assert len(rec) == 5
        assert rec.timeline_ns[1] - rec.timeline_ns[0] == 100_000_000
        f = rec.frame(4)
        assert f.color is not None and f.color.shape == (24, 32, 3)
        assert f.camera is not None and f.camera.width == 32
        assert f.camera.fx == pytest.approx(32 / 2 / math.tan(math.radians(30)), rel=1e-6)
        assert f.extras[ROLE_GT_BOX] == {"box_xywh": [b / 2 for b in boxes[4]], "absent": False, "cover": 8}
        assert rec.frame(3).extras[ROLE_GT_BOX]["absent"] is True
        assert rec.metadata[META_SOURCE]["kind"] == "got10k"
        assert rec.metadata[META_SOURCE]["fps_assumed"] == "false"


def test_got10k_first_box_only_labels_frame_zero(tmp_path: Path) -> None:
    seq, boxes = _got10k_folder(tmp_path)
    (seq / "groundtruth.txt").write_text(",".join(str(v) for v in boxes[0]) + "\n")  # the test split's file
    (seq / "absence.label").unlink()
    (seq / "cover.label").unlink()
    r = import_sequence(seq, tmp_path / "t.mcap")
    from app.eval.tracking import gt_from_got10k

    gt = gt_from_got10k(tmp_path / "t.gt", 5)
    assert gt is not None
    np.testing.assert_allclose(gt.boxes[0], boxes[0])
    assert gt.absent.tolist() == [False, True, True, True, True]
    with Recording.open(r.out) as rec:
        assert rec.frame(0).extras[ROLE_GT_BOX]["box_xywh"] == boxes[0]
        # unlabelled frames are absent in both forms (the reader holds a topic's last message)
        assert rec.frame(1).extras[ROLE_GT_BOX] == {"box_xywh": [0, 0, 0, 0], "absent": True, "cover": 0}


def test_boxes_outside_the_image_are_reported(tmp_path: Path) -> None:
    seq, boxes = _got10k_folder(tmp_path)
    rows = [*boxes]
    rows[1] = [60.0, 10.0, 10.0, 12.0]  # past the right edge (64 wide)
    rows[2] = [100.0, 10.0, 10.0, 12.0]  # wholly outside
    (seq / "groundtruth.txt").write_text("".join(",".join(str(v) for v in b) + "\n" for b in rows))
    r = import_sequence(seq, tmp_path / "o.mcap", fps=30)
    assert any(
        "1 boxes lie wholly outside the 64x48 image (first at frame 2); imported as absent" in w
        for w in r.warnings
    )
    assert any(
        "1 boxes reach past the 64x48 image's edge (first at frame 1); kept as given" in w for w in r.warnings
    )
    assert (tmp_path / "o.gt" / "absence.label").read_text().split() == ["0", "0", "1", "1", "0"]


# --- no calibration -------------------------------------------------------------------------------


def test_corsmal_benchmark_clip_imports_without_calibration(
    shared_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clip = shared_dir / "data" / "corsmal_benchmark" / "cup2_middle_cut.mp4"
    out = tmp_path / "cup2_middle.mcap"
    rc, stdout, err = _cli(["import-video", str(clip), "--out", str(out), "--resize", "320"], capsys)
    assert rc == 0, err
    assert _only_one_line(err).startswith("handover-studio import-video: warning: ")
    assert (
        "no calibration given: using a nominal pinhole (60 deg horizontal field of view), fx = fy = 1108.5 px"
        in err
    )
    cap = cv2.VideoCapture(str(clip))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    with Recording.open(out) as rec:
        assert len(rec) == n
        cam = rec.frame(0).camera
        assert cam is not None and (cam.width, cam.height) == (320, 180)
        # the nominal K of the 1280x720 clip, scaled to 320 wide: 60 degrees stays 60 degrees
        assert 2 * math.degrees(math.atan(cam.width / 2 / cam.fx)) == pytest.approx(60.0, abs=0.1)
        assert rec.metadata[META_CALIBRATION]["nominal"] == "true"
        assert rec.metadata[META_SOURCE]["fps"] == "30"


def test_tiny_mp4_without_calibration(tmp_path: Path) -> None:
    video = tmp_path / "t.mp4"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), 25, (160, 120))
    for i in range(6):
        vw.write(np.full((120, 160, 3), 30 * i, np.uint8))
    vw.release()
    r = import_sequence(video, tmp_path / "t.mcap", hfov_deg=90)
    assert r.frames == 6 and r.nominal_calibration and r.fps == 25
    assert r.camera.fx == pytest.approx(80.0)  # (w / 2) / tan(45 deg)
    assert len(r.warnings) == 1 and "nominal pinhole (90 deg horizontal field of view)" in r.warnings[0]
    with Recording.open(r.out) as rec:
        assert rec.timeline_ns[1] == 40_000_000


# --- RGB-D ----------------------------------------------------------------------------------------


def test_rgbd_mug_imports_colour_depth_and_k(
    shared_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = shared_dir / "data" / "rgbd_mug"
    out = tmp_path / "mug.mcap"
    rc, stdout, err = _cli(["import-rgbd", str(src), "--out", str(out)], capsys)
    assert rc == 0, err
    assert "129 colour + depth frames 1280x720" in stdout
    assert "frames are 30 fps apart" in _only_one_line(err)
    K = np.loadtxt(src / "cam_K.txt")
    names = sorted(p.stem for p in (src / "rgb").glob("*.jpg"))
    with Recording.open(out) as rec:
        assert len(rec) == 129
        assert {ROLE_COLOR, ROLE_DEPTH, ROLE_CAMERA_INFO, ROLE_DEPTH_CAMERA_INFO} <= set(rec.roles)
        for i in (0, 100):
            f = rec.frame(i)
            assert f.camera is not None and f.depth_camera is not None
            np.testing.assert_allclose(f.camera.K, K)
            np.testing.assert_allclose(f.depth_camera.K, K)
            png = cv2.imread(str(src / "depth" / f"{names[i]}.png"), cv2.IMREAD_UNCHANGED)
            assert f.depth_m is not None and f.depth_m.shape == (720, 1280)
            assert f.depth_m[360, 640] == pytest.approx(png[360, 640] / 1000.0)
            np.testing.assert_allclose(f.depth_m, png.astype(np.float32) / 1000.0, rtol=0, atol=1e-6)
            assert np.array_equal(f.depth_m == 0, png == 0)  # 0 stays "no measurement"
            jpg = cv2.cvtColor(cv2.imread(str(src / "rgb" / f"{names[i]}.jpg")), cv2.COLOR_BGR2RGB)
            assert f.color is not None
            np.testing.assert_array_equal(f.color, jpg)
        assert rec.timeline_ns[128] == round(128 * 1e9 / 30)
        assert rec.metadata[META_CALIBRATION]["nominal"] == "false"
    counts, meta, msgs = _mcap_read(out)
    assert counts[TOPIC_DEPTH] == 129 and counts[TOPIC_COLOR] == 129
    assert meta[META_SOURCE]["kind"] == "rgbd" and meta[META_SOURCE]["depth_scale_m"] == "0.001"
    _, depth0 = msgs[TOPIC_DEPTH][0]
    assert (depth0.encoding, depth0.width, depth0.height) == ("16UC1", 1280, 720)
    raw = np.frombuffer(bytes(depth0.data), "<u2").reshape(720, 1280)
    np.testing.assert_array_equal(
        raw, cv2.imread(str(src / "depth" / f"{names[0]}.png"), cv2.IMREAD_UNCHANGED)
    )
    np.testing.assert_allclose(np.asarray(msgs[TOPIC_COLOR_INFO][0][1].k).reshape(3, 3), K)


def _rgbd_folder(root: Path, n: int = 3) -> Path:
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(n):
        cv2.imwrite(str(root / "rgb" / f"frame_{i:05d}.png"), np.full((30, 40, 3), 50 * i, np.uint8))
        d = np.full((30, 40), 1000 + i, np.uint16)
        d[0, 0] = 0
        cv2.imwrite(str(root / "depth" / f"frame_{i:05d}.png"), d)
    (root / "cam_K.txt").write_text("50 0 19.5\n0 50 14.5\n0 0 1\n")
    return root


def test_rgbd_small_folder_compressed_depth_and_scale(tmp_path: Path) -> None:
    from app.recording.import_rgbd import import_rgbd

    src = _rgbd_folder(tmp_path / "src")
    r = import_rgbd(src, tmp_path / "a.mcap", fps=15, compressed_depth=True, depth_scale=0.0005)
    assert r.frames == 3 and r.warnings == [] and r.valid_depth_fraction == pytest.approx(1 - 1 / 1200)
    with Recording.open(r.out) as rec:
        f = rec.frame(2)
        assert f.depth_m is not None
        assert f.depth_m[5, 5] == pytest.approx(1002 * 0.0005, abs=1e-6) and f.depth_m[0, 0] == 0
        assert f.color is not None and f.color[0, 0].tolist() == [100, 100, 100]
        assert rec.timeline_ns[1] == round(1e9 / 15)
        assert rec.metadata[META_SOURCE]["fps_assumed"] == "false"


# --- bad input: one line, exit 2, nothing written --------------------------------------------------


def _calib(tmp_path: Path, **over: object) -> Path:
    d: dict[str, object] = {"K": [[100, 0, 32], [0, 100, 24], [0, 0, 1]], "width": 64, "height": 48}
    d.update(over)
    p = tmp_path / "calib.json"
    p.write_text(json.dumps(d))
    return p


def _assert_nothing_written(folder: Path, keep: set[str]) -> None:
    left = sorted(p.name for p in folder.iterdir() if p.name not in keep)
    assert left == [], left


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            lambda t: ["--calib", str(_calib(t, width=-5))],
            "calibration width must be a positive integer, got -5",
        ),
        (
            lambda t: ["--calib", str(_calib(t, width=0))],
            "calibration width must be a positive integer, got 0",
        ),
        (
            lambda t: ["--calib", str(_calib(t, height="720"))],
            "calibration height must be a positive integer",
        ),
        (lambda t: ["--calib", str(_calib(t, K=[[math.nan, 0, 1], [0, 1, 1], [0, 0, 1]]))], "K holds NaN"),
        (
            lambda t: ["--calib", str(_calib(t, K=[[-100, 0, 1], [0, 100, 1], [0, 0, 1]]))],
            "non-positive focal",
        ),
        (lambda t: ["--calib", str(_calib(t, K=[1, 2, 3]))], "K has 3 values; expected 3x3"),
        (lambda t: ["--resize", "-5"], "argument --resize: must be a positive integer, got '-5'"),
        (lambda t: ["--resize", "0"], "argument --resize: must be a positive integer, got '0'"),
        (
            lambda t: ["--resize", "100000"],
            "--resize 100000 makes 100000x75000 frames = 7500 MP, over the limit of 40 MP",
        ),
        (lambda t: ["--fps", "nan"], "argument --fps: must be"),
        (lambda t: ["--fps", "0"], "argument --fps: must be"),
        (lambda t: ["--quality", "101"], "argument --quality: must be an integer in 1..100"),
        (
            lambda t: ["--max-image-pixels", "1000"],
            "image header declares 64x48 = 3072 pixels, over the limit of 1000 pixels",
        ),
    ],
)
def test_import_video_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: object, message: str
) -> None:
    seq, _ = _got10k_folder(tmp_path)
    args = extra(tmp_path)  # type: ignore[operator]
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "o.mcap"
    rc, stdout, err = _cli(["import-video", str(seq), "--out", str(out), *args], capsys)
    assert rc == 2
    assert message in _only_one_line(err)
    _assert_nothing_written(tmp_path / "out", set())


def test_core_refuses_bad_resize(tmp_path: Path) -> None:
    seq, _ = _got10k_folder(tmp_path)
    with pytest.raises(RecordingError, match="--resize must be a positive width in pixels, got -5"):
        import_sequence(seq, tmp_path / "o.mcap", resize_width=-5)
    with pytest.raises(RecordingError, match="over the limit of 40 MP"):
        import_sequence(seq, tmp_path / "o.mcap", resize_width=100000)
    assert not (tmp_path / "o.mcap").exists() and not (tmp_path / "o.gt").exists()


def _png_header_only(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return b"\x89PNG\r\n\x1a\n" + chunk


def test_bad_image_folders(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "o.mcap"
    out.write_bytes(b"an earlier recording")

    def run(folder: Path, *extra: str) -> str:
        rc, _, err = _cli(["import-video", str(folder), "--out", str(out), *extra], capsys)
        assert rc == 2
        _assert_nothing_written(out_dir, {"o.mcap"})
        assert out.read_bytes() == b"an earlier recording"  # a failed import leaves the old output as it was
        return _only_one_line(err)

    # a PNG that declares 30000x30000: refused from its header, before any allocation
    seq, _ = _got10k_folder(tmp_path / "a")
    (seq / "00000003.jpg").unlink()
    (seq / "00000003.png").write_bytes(_png_header_only(30000, 30000))
    assert image_header_size(_png_header_only(30000, 30000)) == (30000, 30000)
    assert "00000003.png: image header declares 30000x30000 = 900 MP, over the limit of 40 MP" in run(seq)
    # a truncated JPEG in the middle: named, and the partial recording removed
    seq, _ = _got10k_folder(tmp_path / "b")
    data = (seq / "00000004.jpg").read_bytes()
    (seq / "00000004.jpg").write_bytes(data[:200])
    assert "00000004.jpg: cannot decode the 64x48 image" in run(seq)
    # frames of different sizes
    seq, _ = _got10k_folder(tmp_path / "c")
    cv2.imwrite(str(seq / "00000002.jpg"), np.zeros((10, 10, 3), np.uint8))
    assert "00000002.jpg is 10x10 but the first frame is 64x48" in run(seq)
    # ground truth: too few lines, not UTF-8, not numbers, cover out of range
    seq, _ = _got10k_folder(tmp_path / "d")
    (seq / "groundtruth.txt").write_text("1,2,3,4\n5,6,7,8\n")
    assert "groundtruth.txt: has 2 boxes but the sequence has 5 images" in run(seq)
    (seq / "groundtruth.txt").write_bytes(b"1,2,3,4\n\xff\xfe\n")
    assert "groundtruth.txt: not UTF-8 text" in run(seq)
    (seq / "groundtruth.txt").write_text("1,2,3,4\n" * 4 + "1,2,x,4\n")
    assert "groundtruth.txt: line 5: not numbers: '1,2,x,4'" in run(seq)
    (seq / "groundtruth.txt").write_text("1,2,3,4\n" * 5)
    (seq / "cover.label").write_text("8\n8\n9\n8\n8\n")
    assert "cover.label: line 3: expected an integer 0..8, got '9'" in run(seq)
    (seq / "groundtruth.txt").write_text("")
    assert "groundtruth.txt: holds no boxes" in run(seq)
    # no images at all, a missing source
    (tmp_path / "empty").mkdir()
    assert "no .jpg/.jpeg/.png images in this folder" in run(tmp_path / "empty")
    assert "no such video file or image folder" in run(tmp_path / "missing")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    assert "bad.mp4: " in run(bad)


def test_bad_rgbd_folders(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "o.mcap"

    def run(folder: Path, *extra: str) -> str:
        rc, _, err = _cli(["import-rgbd", str(folder), "--out", str(out), *extra], capsys)
        assert rc == 2
        _assert_nothing_written(out_dir, set())
        return _only_one_line(err)

    src = _rgbd_folder(tmp_path / "a")
    (src / "cam_K.txt").write_text("50 0 19.5 0 50 14.5 0 0\n")
    assert "cam_K.txt: K file holds 8 numbers; expected the 9 of a 3x3 matrix" in run(src)
    (src / "cam_K.txt").write_text("50 0 19.5 0 nan 14.5 0 0 1\n")
    assert "cam_K.txt: camera K or D holds NaN or infinity" in run(src)
    (src / "cam_K.txt").unlink()
    assert "no K file here (looked for cam_K.txt, K.txt, intrinsics.txt); name it with --K" in run(src)
    src = _rgbd_folder(tmp_path / "b")
    (src / "depth" / "frame_00001.png").unlink()
    assert "no depth for 1 of 3 colour frames (first: frame_00001.png, expected frame_00001.png)" in run(src)
    src = _rgbd_folder(tmp_path / "c")
    cv2.imwrite(str(src / "depth" / "frame_00002.png"), np.zeros((30, 40), np.uint8))
    assert "frame_00002.png: depth is a uint8 image; expected single-channel 16-bit" in run(src)
    cv2.imwrite(str(src / "depth" / "frame_00002.png"), np.zeros((15, 20), np.uint16))
    assert "depth is 20x15 but its colour frame is 40x30; depth must be aligned to colour" in run(src)
    src = _rgbd_folder(tmp_path / "d")
    assert "argument --depth-scale: must be" in run(src, "--depth-scale", "-1")
    assert "argument --resize: must be a positive integer, got '-5'" in run(src, "--resize", "-5")
    assert "--resize 100000 makes 100000x75000" in run(src, "--resize", "100000")
    assert "no such RGB-D folder" in run(tmp_path / "missing")


def test_command_defaults_match_the_importer() -> None:
    from app.commands import import_video as cmd
    from app.recording import calibration, import_sources

    assert (cmd.DEFAULT_FPS, cmd.NOMINAL_HFOV_DEG, cmd.MAX_FRAME_PIXELS) == (
        import_sources.DEFAULT_FPS,
        calibration.NOMINAL_HFOV_DEG,
        import_sources.MAX_FRAME_PIXELS,
    )
