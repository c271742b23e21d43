"""Writes one generated sequence: the MCAP (through the recordings layer's writer) and ``NAME.gt/``.

``NAME.gt/groundtruth.txt`` holds ``x,y,w,h`` per colour frame (GOT-10k; ``0,0,0,0`` where the object is
absent), ``absence.label`` 0/1, ``cover.label`` 0..8 visible eighths and, when robot-joint ground truth is
given, ``joints.csv`` (frame, then the joint names, degrees). Boxes are integer pixel extents of the
visible object mask: ``x`` = first column, ``w`` = number of columns.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

import numpy as np

from app.constants import (
    SCHEMA_GT_BOX,
    SCHEMA_GT_OBJECT,
    SCHEMA_KEYPOINTS,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    TOPIC_GT_BOX,
    TOPIC_GT_JOINTS,
    TOPIC_GT_OBJECT,
    TOPIC_JOINTS,
    TOPIC_KEYPOINTS,
    TOPIC_TF,
)
from app.generate.noise import depth_to_mm
from pipelines.common.rotations import quat_xyzw
from pipelines.common.types import CameraModel, JointState, Transform

T0_NS = 1_700_000_000_000_000_000  # a fixed epoch: recordings never carry the wall clock


def gt_box_from_mask(visible: np.ndarray, silhouette: np.ndarray) -> dict[str, Any]:
    """The ``SCHEMA_GT_BOX`` payload from the visible and the unoccluded (in-image) object masks."""
    n_vis = int(visible.sum())
    n_all = int(silhouette.sum())
    if n_vis == 0:
        return {"box_xywh": [0, 0, 0, 0], "absent": True, "cover": 0, "visible_fraction": 0.0}
    ys = np.flatnonzero(visible.any(axis=1))
    xs = np.flatnonzero(visible.any(axis=0))
    frac = n_vis / max(n_all, n_vis)
    cover = max(1, min(8, int(math.floor(frac * 8 + 1e-9))))
    return {
        "box_xywh": [int(xs[0]), int(ys[0]), int(xs[-1] - xs[0] + 1), int(ys[-1] - ys[0] + 1)],
        "absent": False,
        "cover": cover,
        "visible_fraction": round(frac, 4),
    }


def transform(parent: str, child: str, T: np.ndarray) -> Transform:
    return Transform(parent, child, np.asarray(T[:3, 3], float), quat_xyzw(T[:3, :3]))


class SequenceOutput:
    """Context manager: ``frame(...)`` once per colour frame, GOT-10k files written on close.

    The recording is written to ``NAME.mcap.part`` and renamed to ``NAME.mcap`` only once it and its
    ground truth are complete, so a generation that is interrupted (Ctrl-C, a killed bench) leaves no
    recording behind that a cache would take for a whole one; on an exception the part file is removed.
    """

    def __init__(
        self, path: str | Path, camera: CameraModel, *, gt_joint_names: tuple[str, ...] | None = None
    ) -> None:
        from app.recording.writer import RecordingWriter

        self.path = Path(path)
        self.camera = camera
        self.gt_dir = self.path.with_suffix(".gt")
        self.gt_dir.mkdir(parents=True, exist_ok=True)
        self.part_path = self.path.with_name(self.path.name + ".part")
        self.writer = RecordingWriter(self.part_path)
        self.gt_joint_names = gt_joint_names
        self._boxes: list[str] = []
        self._absence: list[str] = []
        self._cover: list[str] = []
        self._joints: list[str] = []
        self.frames = 0

    def __enter__(self) -> SequenceOutput:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def abort(self) -> None:
        """Drop what was written: the part file goes, no recording is left at ``path``."""
        if self.writer is None:
            return
        with contextlib.suppress(Exception):
            self.writer.close()
        self.writer = None  # type: ignore[assignment]
        self.part_path.unlink(missing_ok=True)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self.writer.add_metadata(name, data)

    def frame(
        self,
        t_ns: int,
        *,
        jpeg: bytes,
        depth_m: np.ndarray | None,
        gt_box: dict[str, Any],
        gt_object: dict[str, Any],
        transforms: list[Transform],
        joints: JointState | None = None,
        keypoints: dict[str, Any] | None = None,
        gt_joints: JointState | None = None,
    ) -> None:
        w = self.writer
        fid = self.camera.frame_id
        w.write_compressed_image(TOPIC_COLOR, t_ns, jpeg, frame_id=fid, format="jpeg")
        w.write_camera_info(TOPIC_COLOR_INFO, t_ns, self.camera)
        if depth_m is not None:
            # millimetres converted here in one compiled pass (the writer's generic path goes through float64)
            w.write_image(TOPIC_DEPTH, t_ns, depth_to_mm(depth_m), encoding="16UC1", frame_id=fid)
            w.write_camera_info(TOPIC_DEPTH_INFO, t_ns, self.camera)
        w.write_tf(TOPIC_TF, t_ns, transforms)
        if joints is not None:
            w.write_joint_state(TOPIC_JOINTS, t_ns, joints)
        if keypoints is not None:
            w.write_json(TOPIC_KEYPOINTS, t_ns, SCHEMA_KEYPOINTS, keypoints)
        w.write_json(TOPIC_GT_BOX, t_ns, SCHEMA_GT_BOX, gt_box)
        w.write_json(TOPIC_GT_OBJECT, t_ns, SCHEMA_GT_OBJECT, gt_object)
        x, y, bw, bh = gt_box["box_xywh"]
        self._boxes.append(f"{x:.4f},{y:.4f},{bw:.4f},{bh:.4f}")
        self._absence.append("1" if gt_box["absent"] else "0")
        self._cover.append(str(int(gt_box["cover"])))
        if gt_joints is not None:
            w.write_joint_state(TOPIC_GT_JOINTS, t_ns, gt_joints)
            deg = np.degrees(gt_joints.position)
            self._joints.append(",".join([str(self.frames)] + [f"{v:.4f}" for v in deg]))
        self.frames += 1

    def close(self) -> None:
        if self.writer is None:
            return
        self.writer.close()
        self.writer = None  # type: ignore[assignment]
        (self.gt_dir / "groundtruth.txt").write_text("".join(b + "\n" for b in self._boxes))
        (self.gt_dir / "absence.label").write_text("".join(a + "\n" for a in self._absence))
        (self.gt_dir / "cover.label").write_text("".join(c + "\n" for c in self._cover))
        if self.gt_joint_names is not None:
            header = ",".join(["frame", *self.gt_joint_names])
            (self.gt_dir / "joints.csv").write_text(header + "\n" + "".join(j + "\n" for j in self._joints))
        self.part_path.replace(self.path)  # last: a recording at ``path`` is a whole one
