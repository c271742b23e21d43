"""Does the default keypoint backend find the generated people? ``python -m app.generate.detectability``.

For each scenario and seed it renders frames (JPEG-coded at the recordings' quality, as the pipelines
read them), runs them through what the pose pipeline runs before its keypoints (its de-fisheye) and its
keypoint backend as ``PosePipeline(PoseConfig())`` builds them, in frame order, and counts the frames whose upper
body is in the detector's view (nose, eyes, both shoulders and both hips project inside the image it
sees, hidden or not) and among them those where the backend finds a person; frames whose torso is in
view but whose head is cut off are counted apart (BlazePose's detector keys on the face: there only
its tracking from earlier frames can find the person). ``correct`` counts the found ones whose shoulders
and hips lie within half a shoulder width of the truth (a detection on the person, not elsewhere).
``seen`` narrows the upper body in view to the frames whose upper body is not hidden either: both
shoulders and the upper chest (a fifth of the way from the shoulders' midpoint to the hips') visible in
the rendered image, by the renderer's entity and depth buffers, as the recordings' keypoint topic decides
visibility. A participant holding the large box (``box2``) or the suitcase high in front of the chest
shows the head and the tops of the shoulders above it and nothing of the torso and arms.
``--png DIR`` writes every frame looked at (the detector's input, with the truth and the found
skeleton drawn) for looking at.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.common.types import BLAZEPOSE_33

TORSO = ("left_shoulder", "right_shoulder", "left_hip", "right_hip")
HEAD = ("nose", "left_eye", "right_eye")
_IDX = [BLAZEPOSE_33.index(n) for n in TORSO]
_HEAD = [BLAZEPOSE_33.index(n) for n in HEAD]


@dataclass
class Tally:
    """Per scenario and seed: frames looked at; with the upper body (head and torso) in view, those found
    and found on the person, and the same among those whose shoulders and upper chest are not hidden (``seen``);
    with the torso in view but the head cut off, those found."""

    name: str
    frames: int = 0
    in_view: int = 0
    found: int = 0
    correct: int = 0
    seen: int = 0
    found_seen: int = 0
    correct_seen: int = 0
    headless: int = 0
    found_headless: int = 0
    found_out_of_view: int = 0
    seconds: float = 0.0

    @property
    def rate(self) -> float:
        return self.found / self.in_view if self.in_view else float("nan")

    @property
    def rate_seen(self) -> float:
        return self.found_seen / self.seen if self.seen else float("nan")

    def as_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "rate": self.rate, "rate_seen": self.rate_seen}


def _frames(family: str, scenario: str, seed: int, args: argparse.Namespace) -> Any:
    """Yield ``(rendered frame, camera, true landmark pixels (33, 2), upper body seen)`` for the frames to
    look at (:func:`upper_body_seen`)."""
    from app.generate.people import blazepose_points
    from app.generate.renderer import inv_rigid

    if family == "approach":
        from app.generate.scenes.approach import ApproachConfig, ApproachScene

        scene = ApproachScene(scenario, seed, ApproachConfig(seconds=args.seconds))
        for k in range(0, scene.n, args.every):
            pts = blazepose_points(scene.participant, scene._pose(k))
            fr, Tcw = scene.render(k), inv_rigid(scene.T_world_cam[k])
            yield (
                fr,
                scene.camera,
                _project(scene.camera, pts, Tcw),
                upper_body_seen(scene.camera, fr, pts, Tcw),
            )
    else:
        from app.generate.scenes.grid import GridConfig, GridScene

        gs = GridScene(seed, args.grid_seed, GridConfig(frames_per_variation=max(1, args.grid_frames)))
        for v in gs.variations[:: args.every_variation]:
            for f in range(args.grid_frames):
                pts = blazepose_points(gs.person, gs.pose(v, f))
                fr = gs.render(v, f)
                yield (
                    fr,
                    gs.camera,
                    _project(gs.camera, pts, gs.Tcw),
                    upper_body_seen(gs.camera, fr, pts, gs.Tcw),
                )


def measure(
    family: str, scenario: str, seed: int, args: argparse.Namespace, png_dir: Path | None = None
) -> Tally:
    import cv2

    from pipelines.occlusion_pose.runner import PoseConfig, PosePipeline

    # the pipeline's own keypoint backend and de-fisheye, built from its defaults (no model: not needed)
    pipe = PosePipeline(PoseConfig(), load_model=False)
    backend, rect = pipe.keypoints, pipe.defisheye
    name = f"{family} {scenario} seed {seed}" if family == "approach" else f"grid participant {seed}"
    t = Tally(name)
    t0 = time.perf_counter()
    for i, (fr, cam, truth, seen) in enumerate(_frames(family, scenario, seed, args)):
        ok, jpg = cv2.imencode(
            ".jpg", cv2.cvtColor(fr.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 88]
        )
        rgb = cv2.cvtColor(cv2.imdecode(jpg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        r = rect.rectify(rgb, None, cam)
        kp = backend(r.rgb, None)
        h, w = r.rgb.shape[:2]
        pts = truth[_IDX + _HEAD]
        if np.all(np.isfinite(pts)):
            pts = rect.to_rectified(cam, pts)
        inside = np.all(np.isfinite(pts), axis=1) & np.all((pts >= 0) & (pts < [w, h]), axis=1)
        upper = pts[: len(_IDX)]
        torso_in = bool(inside[: len(_IDX)].all())
        in_view = torso_in and bool(inside[len(_IDX) :].all())
        t.frames += 1
        found = kp is not None
        if torso_in and not in_view:
            t.headless += 1
            t.found_headless += int(found)
        elif in_view:
            t.in_view += 1
            t.found += int(found)
            on_person = False
            if kp is not None:
                sw = float(np.linalg.norm(upper[0] - upper[1]))
                err = np.linalg.norm(np.asarray(kp.xy)[_IDX] - upper, axis=1)
                on_person = bool(np.all(err < 0.5 * max(sw, 1.0)))
            t.correct += int(on_person)
            if seen:
                t.seen += 1
                t.found_seen += int(found)
                t.correct_seen += int(on_person)
        elif found and not torso_in:
            t.found_out_of_view += 1
        if png_dir is not None:
            _write_png(png_dir / f"{name.replace(' ', '_')}_{i:04d}.png", r.rgb, upper, kp, in_view)
    t.seconds = time.perf_counter() - t0
    close = getattr(backend, "close", None)
    if close is not None:
        close()
    return t


def upper_body_seen(camera: Any, frame: Any, points_world: np.ndarray, T_cam_world: np.ndarray) -> bool:
    """Both shoulders and the upper chest (a fifth of the way from the shoulders' midpoint to the hips')
    are on the person in the rendered image (``frame.layer``), not hidden by the object."""
    from app.generate.keypoints import true_keypoints

    sh = points_world[_IDX[:2]].mean(axis=0)
    hips = points_world[_IDX[2:]].mean(axis=0)
    pts = np.vstack([points_world[_IDX[:2]], sh + 0.2 * (hips - sh)])
    return bool(np.all(true_keypoints(camera, frame.layer, pts, T_cam_world).visible))


def _project(camera: Any, points_world: np.ndarray, T_cam_world: np.ndarray) -> np.ndarray:
    """Noise-free landmark pixels (NaN behind the camera), occluded or not."""
    from app.generate.camera_rays import project_points

    pc = points_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    return np.asarray(project_points(camera, pc), float)


def _write_png(path: Path, rgb: np.ndarray, upper: np.ndarray | None, kp: Any, in_view: bool) -> None:
    import cv2

    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if upper is not None:
        for x, y in upper:
            if np.isfinite(x) and np.isfinite(y):
                cv2.circle(img, (int(x), int(y)), 5, (0, 255, 255), 1)
    if kp is not None:
        for x, y in np.asarray(kp.xy):
            if np.isfinite(x) and np.isfinite(y):
                cv2.circle(img, (int(x), int(y)), 2, (0, 255, 0), -1)
    label = ("in view" if in_view else "out of view") + (", found" if kp is not None else ", not found")
    cv2.putText(img, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.generate.detectability", description=__doc__)
    p.add_argument("--scenarios", default="simple,fast,occlusion,adversarial", help="approach scenarios")
    p.add_argument("--seeds", default="0,1", help="approach seeds")
    p.add_argument("--seconds", type=float, default=6.0, help="approach length (default 6, the sample's)")
    p.add_argument("--every", type=int, default=3, help="approach: every Nth frame (default 3)")
    p.add_argument("--participants", default="0,10", help="grid participants")
    p.add_argument("--grid-seed", type=int, default=0)
    p.add_argument("--grid-frames", type=int, default=2, help="frames per grid variation (default 2)")
    p.add_argument("--every-variation", type=int, default=4, help="grid: every Nth of the 80 variations")
    p.add_argument("--png", type=Path, default=None, help="write the frames looked at as PNGs here")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    args = p.parse_args(argv)
    jobs: list[tuple[str, str, int]] = []
    for sc in filter(None, args.scenarios.split(",")):
        for s in filter(None, args.seeds.split(",")):
            jobs.append(("approach", sc, int(s)))
    for s in filter(None, args.participants.split(",")):
        jobs.append(("grid", "grid", int(s)))
    total = Tally("all")
    for family, sc, s in jobs:
        t = measure(family, sc, s, args, args.png)
        for k in (
            "frames", "in_view", "found", "correct", "seen", "found_seen", "correct_seen", "headless",
            "found_headless", "found_out_of_view",
        ):  # fmt: skip
            setattr(total, k, getattr(total, k) + getattr(t, k))
        if args.json:
            print(json.dumps(t.as_dict()))
        else:
            print(
                f"{t.name:<28} found {t.found:4d}/{t.in_view:<4d} with the upper body in view "
                f"({100 * t.rate:5.1f} %), on the person {t.correct:4d}; upper body seen {t.found_seen:4d}/{t.seen:<4d} "
                f"({100 * t.rate_seen:5.1f} %); head cut off: {t.found_headless:3d}/"
                f"{t.headless:<3d}; {t.frames} frames, {t.found_out_of_view} found otherwise; {t.seconds:.0f} s",
                flush=True,
            )
    print(
        f"{'all':<28} found {total.found}/{total.in_view} ({100 * total.rate:.1f} %), on the person "
        f"{total.correct}; upper body seen {total.found_seen}/{total.seen} ({100 * total.rate_seen:.1f} %), on the "
        f"person {total.correct_seen}; head cut off: {total.found_headless}/{total.headless}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
