"""``make run``'s sample: one generated participant handing objects to the dual-arm humanoid, with depth.

``python -m app.generate.sample --out recordings/sample_handover.mcap``. The occlusion grid's camera (the
TALOS head fisheye) and ground truth, cut to a few variations held for ``--frames`` frames each, so that
both pipelines have something to show with their default backends: the pose pipeline finds the person
(mediapipe), corrects the arms, picks the object mask and predicts the robot's 14 joints (the translucent
robot beside the recorded one, whose joints are the ground truth); the tracker starts from the recorded
box and fuses its sources into the Kalman box, with depth for its depth segmentation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.generate.scenes.grid import GridConfig, generate_participant, variations

SAMPLE_SEED = 0
SAMPLE_PARTICIPANT = 4  # seed 0's participant 4: 1.92 m, near the head camera, so the face is large
# one variation per pose, each with an object the person holds by its sides (hands in view), at the
# near depth: the robot's hands reach the object
SAMPLE_VARIATIONS: tuple[tuple[str, str, str, str], ...] = (
    ("sides", "box1", "high", "near"),
    ("one_side", "cushion", "high", "near"),
    ("down", "basket", "low", "near"),
    ("one_side_mirrored", "box1", "high", "near"),
)


def sample_config(frames_per_variation: int = 20) -> GridConfig:
    index = {(v.pose, v.object, v.height, v.depth): v.index for v in variations()}
    return GridConfig(
        frames_per_variation=frames_per_variation,
        depth=True,
        only_variations=tuple(index[k] for k in SAMPLE_VARIATIONS),
    )


def generate_sample(out: str | Path, *, frames_per_variation: int = 20) -> Path:
    """Write the sample recording to ``out`` (``NAME.mcap`` and ``NAME.gt/``); returns the path."""
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    return generate_participant(path, SAMPLE_PARTICIPANT, SAMPLE_SEED, sample_config(frames_per_variation))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.generate.sample", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("recordings/sample_handover.mcap"))
    p.add_argument("--frames", type=int, default=20, help="frames per variation (default 20, 2 s at 10 Hz)")
    args = p.parse_args(argv)
    if args.frames <= 0:
        print(f"sample: --frames must be positive, got {args.frames}", file=sys.stderr)
        return 2
    print(generate_sample(args.out, frames_per_variation=args.frames))
    return 0


if __name__ == "__main__":
    sys.exit(main())
