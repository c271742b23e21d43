"""Camera models: agreement with OpenCV, round trips, the de-fisheye remap, depth to points, CameraInfo."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from app.recording.camera_msgs import camera_from_ros, camera_to_foxglove_fields, camera_to_ros_fields
from pipelines.common.camera import (
    CameraError,
    depth_to_points,
    fisheye_camera,
    horizontal_fov_deg,
    make_camera,
    pinhole_camera,
    pixel_rays,
    project,
    unproject,
)
from pipelines.common.types import CameraModel
from pipelines.common.undistort import Undistorter, cached_undistorter

K = np.array([[520.0, 0.0, 318.0], [0.0, 515.0, 243.0], [0.0, 0.0, 1.0]])
D5 = (-0.28, 0.09, 0.001, -0.0015, -0.012)  # a typical wide-ish webcam lens
D8 = (0.455, -2.56, 0.0007, -0.0002, 1.62, 0.34, -2.39, 1.55)  # rational, like an Azure Kinect calibration


def cameras() -> dict[str, CameraModel]:
    return {
        "plumb_bob": make_camera(640, 480, K, D5, "plumb_bob", "cam"),
        "rational_polynomial": make_camera(640, 480, K, D8, "rational_polynomial", "cam"),
        "equidistant": fisheye_camera(640, 480, 125.0, (0.03, -0.01, 0.002, -0.0003), frame_id="cam"),
        "none": pinhole_camera(640, 480, 70.0),
    }


def pixel_grid(cam: CameraModel, n: int = 41) -> np.ndarray:
    """A grid over the whole image, its outermost rows and columns on the border pixels."""
    u = np.linspace(0.0, cam.width - 1.0, n)
    v = np.linspace(0.0, cam.height - 1.0, n)
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def random_points(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.6, -0.45, 0.5], [0.6, 0.45, 4.0], (n, 3))


@pytest.mark.parametrize("model,D", [("plumb_bob", D5), ("rational_polynomial", D8)])
def test_radtan_projection_matches_opencv(model: str, D: tuple[float, ...]) -> None:
    cam = make_camera(640, 480, K, D, model)
    P = random_points(500)
    ours = project(cam, P)
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, np.array(D))
    assert np.abs(ours - ref[:, 0]).max() < 1e-6


def test_fisheye_projection_matches_opencv() -> None:
    cam = cameras()["equidistant"]
    P = random_points(500)
    ours = project(cam, P)
    ref, _ = cv2.fisheye.projectPoints(P[:, None], np.zeros(3), np.zeros(3), cam.K, cam.D)
    assert np.abs(ours - ref[:, 0]).max() < 1e-6


@pytest.mark.parametrize("name", ["plumb_bob", "rational_polynomial", "equidistant", "none"])
def test_unproject_project_round_trip_on_grid_incl_border(name: str) -> None:
    cam = cameras()[name]
    uv = pixel_grid(cam)
    depth = np.linspace(0.3, 5.0, len(uv))
    pts = unproject(cam, uv, depth)
    assert np.all(np.isfinite(pts)), "every pixel of these lenses is within 90 degrees of the axis"
    np.testing.assert_allclose(pts[:, 2], depth, rtol=1e-12)
    back = project(cam, pts)
    assert np.abs(back - uv).max() < 0.01
    # and the other way: 3D -> pixel -> 3D along the same ray
    rays = pixel_rays(cam, uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    assert np.abs(project(cam, rays * 2.5) - uv).max() < 0.01


@pytest.mark.parametrize("name", ["plumb_bob", "rational_polynomial"])
def test_unproject_agrees_with_opencv_undistort(name: str) -> None:
    cam = cameras()[name]
    uv = pixel_grid(cam, 15)
    ref = cv2.undistortPointsIter(  # type: ignore[call-overload]
        uv[:, None], cam.K, cam.D, None, None, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    )[:, 0]
    ours = unproject(cam, uv, 1.0)[:, :2]
    assert np.abs(ours - ref).max() < 1e-5


def test_fisheye_unproject_agrees_with_opencv() -> None:
    cam = cameras()["equidistant"]
    uv = pixel_grid(cam, 15)
    ref = cv2.fisheye.undistortPoints(
        uv[:, None], cam.K, cam.D, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    )[:, 0]
    ours = unproject(cam, uv, 1.0)[:, :2]
    assert np.abs(ours - ref).max() < 1e-5


def test_fisheye_beyond_180_degrees() -> None:
    cam = fisheye_camera(800, 800, 200.0, (0.0, 0.0, 0.0, 0.0))
    assert horizontal_fov_deg(cam) == pytest.approx(200.0, abs=1e-6)
    edge = np.array([[0.0, cam.cy], [cam.width - 1.0, cam.cy]])
    rays = pixel_rays(cam, edge)
    assert np.all(rays[:, 2] < 0), "the edge pixels of a 200 degree lens look backwards"
    assert np.abs(project(cam, rays) - edge).max() < 0.01
    assert np.all(np.isnan(unproject(cam, edge, 1.0))), "no z-depth for backward rays"
    # behind-the-camera points project to NaN for a pinhole camera
    assert np.all(np.isnan(project(pinhole_camera(640, 480, 60), np.array([[0.1, 0.0, -1.0]]))))


def test_fisheye_camera_fov_and_validation() -> None:
    cam = fisheye_camera(1280, 720, 150.0)
    assert horizontal_fov_deg(cam) == pytest.approx(150.0, abs=1e-6)
    assert horizontal_fov_deg(pinhole_camera(640, 480, 90.0)) == pytest.approx(90.0, abs=1e-6)
    with pytest.raises(CameraError, match="not monotonic"):
        fisheye_camera(640, 480, 180.0, (-0.3, 0.0, 0.0, 0.0))
    with pytest.raises(CameraError, match="4 coefficients"):
        fisheye_camera(640, 480, 180.0, (0.1, 0.0))


def _fit_line_residual(pts: np.ndarray) -> float:
    """Largest distance (px) of points from their total-least-squares line."""
    c = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    normal = vt[1]
    return float(np.abs(c @ normal).max())


def test_defisheye_straightens_a_3d_line() -> None:
    cam = fisheye_camera(640, 480, 170.0, (0.02, -0.004, 0.0005, 0.0))
    # A straight 3D line well off the optical axis: strongly curved in the fisheye image.
    s = np.linspace(-1.0, 1.0, 400)
    line = np.stack([s * 1.6, np.full_like(s, 0.55), 1.0 + 0.2 * s], axis=1)
    uv = project(cam, line)
    assert _fit_line_residual(uv) > 10.0, "the line must be visibly curved in the fisheye image"
    und = Undistorter(cam, balance=0.0, fov_scale=1.0)
    uv_out = und.undistort_points(uv)
    inside = (uv_out[:, 0] >= 0) & (uv_out[:, 0] < 640) & (uv_out[:, 1] >= 0) & (uv_out[:, 1] < 480)
    assert inside.sum() > 100
    assert _fit_line_residual(uv_out[inside]) < 1e-6
    # The same through the image remap: draw the curved line, rectify, the bright pixels lie on a line.
    img: np.ndarray = np.zeros((480, 640), np.uint8)
    dense = project(
        cam, np.stack([np.linspace(-1.6, 1.6, 20000), np.full(20000, 0.55), np.linspace(0.8, 1.2, 20000)], 1)
    )
    ij = np.round(dense).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < 640) & (ij[:, 1] >= 0) & (ij[:, 1] < 480)
    img[ij[ok, 1], ij[ok, 0]] = 255
    img = cv2.dilate(img, np.ones((3, 3), np.uint8))
    out = und(img)
    ys, xs = np.nonzero(out > 128)
    assert len(xs) > 200
    # column-wise centroid of the rectified stroke vs. the line through the ideal points
    ideal = und.undistort_points(project(cam, line))
    ideal = ideal[inside]
    slope, intercept = np.polyfit(ideal[:, 0], ideal[:, 1], 1)
    cols = np.unique(xs)[5:-5]  # the stroke's rounded ends are not on the line
    centroid = np.array([ys[xs == c].mean() for c in cols])
    assert np.abs(centroid - (slope * cols + intercept)).max() < 1.0


def test_undistorter_maps_match_opencv() -> None:
    fish = cameras()["equidistant"]
    und = Undistorter(fish, balance=0.3, fov_scale=1.2)
    P_ref = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
        fish.K, fish.D, (640, 480), np.eye(3), balance=0.3, fov_scale=1.2
    )
    np.testing.assert_allclose(und.camera_out.K, P_ref, rtol=1e-9)
    mx, my = cv2.fisheye.initUndistortRectifyMap(fish.K, fish.D, np.eye(3), P_ref, (640, 480), cv2.CV_32FC1)
    inside = (mx >= 0) & (mx < 639) & (my >= 0) & (my < 479)
    assert inside.mean() > 0.9
    assert np.abs(und.map_x - mx)[inside].max() < 0.01 and np.abs(und.map_y - my)[inside].max() < 0.01

    rad = cameras()["plumb_bob"]
    und_r = Undistorter(rad, balance=0.0)
    mx, my = cv2.initUndistortRectifyMap(  # type: ignore[call-overload]
        rad.K, rad.D, None, und_r.camera_out.K, (640, 480), cv2.CV_32FC1
    )
    assert np.abs(und_r.map_x - mx).max() < 0.01 and np.abs(und_r.map_y - my).max() < 0.01


def test_undistorter_settings_and_cache() -> None:
    cam = cameras()["equidistant"]
    narrow = Undistorter(cam, balance=0.0, fov_scale=1.0)
    wide = Undistorter(cam, balance=0.0, fov_scale=2.0)
    assert wide.camera_out.fx == pytest.approx(narrow.camera_out.fx / 2.0, rel=1e-9)
    assert horizontal_fov_deg(wide.camera_out) > horizontal_fov_deg(narrow.camera_out) + 20
    full = Undistorter(cam, balance=1.0)
    assert full.camera_out.fx < narrow.camera_out.fx
    assert cached_undistorter(cam, balance=0.5) is cached_undistorter(cam, balance=0.5)
    img = np.full((480, 640, 3), 200, np.uint8)
    out = narrow(img)
    assert out.shape == (480, 640, 3) and out.dtype == np.uint8
    assert (out[240, 320] == 200).all()
    mask = narrow(np.ones((480, 640), bool))
    assert mask.dtype == bool and mask[240, 320] and mask.mean() > 0.9
    with pytest.raises(CameraError, match="640x480"):
        narrow(np.zeros((100, 100, 3), np.uint8))
    # points map back and forth between the source and the rectified image
    uv = pixel_grid(cam, 9)
    assert np.abs(narrow.distort_points(narrow.undistort_points(uv)) - uv).max() < 0.01
    # a pinhole camera is left as it is
    pin = pinhole_camera(64, 48, 60.0)
    same = np.arange(64 * 48, dtype=np.uint8).reshape(48, 64)
    assert np.array_equal(Undistorter(pin)(same), same)


@pytest.mark.parametrize("name", ["none", "plumb_bob", "equidistant"])
def test_depth_to_points_of_a_known_plane(name: str) -> None:
    cam = cameras()[name]
    n = np.array([0.1, -0.1, 1.0])  # faces the camera across the whole (125 degree) field of view
    n /= np.linalg.norm(n)
    d0 = 1.8  # plane n . X = d0
    jj, ii = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    rays = unproject(cam, np.stack([jj.ravel(), ii.ravel()], 1), 1.0)  # z = 1
    depth = (d0 / (rays @ n)).reshape(cam.height, cam.width).astype(np.float32)
    depth[:10, :] = 0.0  # invalid rows are dropped
    depth[20, 30] = np.nan
    colors = np.zeros((cam.height, cam.width, 3), np.uint8)
    colors[..., 0] = (jj % 256).astype(np.uint8)
    colors[..., 1] = (ii % 256).astype(np.uint8)
    pts, cols = depth_to_points(depth, cam, colors=colors)
    assert pts.dtype == np.float32 and pts.shape == (cam.width * (cam.height - 10) - 1, 3)
    assert np.abs(pts @ n - d0).max() < 1e-4
    assert cols is not None and cols.shape == pts.shape
    # colours belong to the pixels their points project to
    uv = np.round(project(cam, pts.astype(np.float64))).astype(int)
    assert np.array_equal(uv[:, 0] % 256, cols[:, 0]) and np.array_equal(uv[:, 1] % 256, cols[:, 1])
    pts2, cols2 = depth_to_points(depth, cam, stride=4)
    assert cols2 is None
    assert len(pts2) == np.count_nonzero(np.isfinite(depth[::4, ::4]) & (depth[::4, ::4] > 0))
    assert np.abs(pts2 @ n - d0).max() < 1e-4


def test_depth_to_points_rejects_bad_input() -> None:
    cam = pinhole_camera(64, 48, 60.0)
    with pytest.raises(CameraError, match="64x48"):
        depth_to_points(np.ones((10, 10), np.float32), cam)
    with pytest.raises(CameraError, match="HxW"):
        depth_to_points(np.ones((48, 64, 3), np.float32), cam)
    with pytest.raises(CameraError, match="colors"):
        depth_to_points(np.ones((48, 64), np.float32), cam, colors=np.zeros((10, 10, 3), np.uint8))


def test_camera_from_ros_field_spellings() -> None:
    k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    ros2 = SimpleNamespace(
        header=SimpleNamespace(frame_id="head_cam"),
        width=640,
        height=480,
        distortion_model="equidistant",
        d=np.array([0.01, 0.002, 0.0, 0.0]),
        k=np.array(k),
    )
    cam = camera_from_ros(ros2)
    assert cam.distortion_model == "equidistant" and cam.frame_id == "head_cam" and cam.fx == 500.0
    ros1 = SimpleNamespace(
        header=SimpleNamespace(frame_id="c"), width=640, height=480, distortion_model="plumb_bob", D=D5, K=k
    )
    cam1 = camera_from_ros(ros1)
    assert cam1.distortion_model == "plumb_bob" and np.allclose(cam1.D, D5)
    foxglove = {
        "frame_id": "f",
        "width": 320,
        "height": 240,
        "distortion_model": "rational_polynomial",
        "D": D8,
        "K": k,
    }
    assert camera_from_ros(foxglove).D.size == 8
    # round trip through the writer-side fields
    for c in cameras().values():
        fields = camera_to_ros_fields(c)
        assert len(fields["k"]) == 9 and len(fields["p"]) == 12 and len(fields["r"]) == 9
        back = camera_from_ros(fields)
        assert back.width == c.width and back.height == c.height and back.frame_id == c.frame_id
        np.testing.assert_allclose(back.K, c.K)
        uv = pixel_grid(c, 7)
        assert np.abs(project(back, unproject(c, uv, 1.0)) - uv).max() < 1e-6
        assert back.distortion_model == c.distortion_model  # "none" stays "none" ("" on the wire)
        fox = camera_to_foxglove_fields(c)
        assert fox["K"] == fields["k"] and fox["D"] == fields["d"] and fox["frame_id"] == c.frame_id
        assert camera_from_ros(fox).distortion_model == c.distortion_model


def test_camera_from_ros_bad_input() -> None:
    base = {"width": 640, "height": 480, "distortion_model": "plumb_bob", "d": [0.0] * 5, "k": [0.0] * 9}
    with pytest.raises(CameraError, match="uncalibrated"):
        camera_from_ros(base)
    with pytest.raises(CameraError, match="unsupported distortion_model"):
        camera_from_ros({**base, "k": [1, 0, 1, 0, 1, 1, 0, 0, 1], "distortion_model": "division"})
    with pytest.raises(CameraError, match="9 values"):
        camera_from_ros({**base, "k": [1.0, 2.0]})
    with pytest.raises(CameraError, match="coefficients"):
        camera_from_ros({**base, "k": [1, 0, 1, 0, 1, 1, 0, 0, 1], "d": [0.1] * 15})
    with pytest.raises(CameraError, match="4 coefficients"):
        camera_from_ros(
            {**base, "k": [1, 0, 1, 0, 1, 1, 0, 0, 1], "distortion_model": "equidistant", "d": [0.1] * 5}
        )
    # plumb_bob with fewer coefficients than 5 (D = [] is common): the missing ones are zeros
    short = camera_from_ros({**base, "k": [500, 0, 320, 0, 500, 240, 0, 0, 1], "d": [0.1, -0.05]})
    assert short.D.tolist() == [0.1, -0.05, 0.0, 0.0, 0.0]
    assert (
        camera_from_ros({**base, "k": [500, 0, 320, 0, 500, 240, 0, 0, 1], "d": []}).D.tolist() == [0.0] * 5
    )


@pytest.mark.parametrize("fov_deg", [180.0, 200.0])
def test_undistorter_for_fisheyes_seeing_past_90_degrees(fov_deg: float) -> None:
    cam = fisheye_camera(640, 480, fov_deg)
    und = Undistorter(cam)
    K = und.camera_out.K
    assert 0 < K[0, 2] < 640 and 0 < K[1, 2] < 480 and K[0, 0] > 10
    out = und(np.full((480, 640), 255, np.uint8))
    assert (out > 0).mean() > 0.99  # balance 0: no black border
    # A 3D point maps to the same place through the fisheye and then the remap as through camera_out.
    p = np.array([[0.4, -0.2, 1.0]])
    uv_fish = project(cam, p)
    uv_pin = project(und.camera_out, p)
    np.testing.assert_allclose(und.undistort_points(uv_fish), uv_pin, atol=0.05)
