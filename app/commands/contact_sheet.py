"""``handover-studio contact-sheet --out sheet.png``: frames of every generated scenario in one PNG."""

from __future__ import annotations

import argparse
from typing import Any

from app.commands._args import int_in, nonnegative_int


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "contact-sheet",
        help="render frames of every generated scenario (approaches and grid) into one PNG",
        description="Render frames from the four approach scenarios (walking, stopping, reaching) and eight "
        "grid variations (every pose and object) into one PNG, with the ground-truth boxes drawn.",
    )
    p.add_argument("--out", required=True, help="output .png")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--columns", type=int_in(1, 64), default=5)
    p.add_argument("--no-boxes", action="store_true", help="leave the ground-truth boxes out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cv2

    from app.generate.contact_sheet import contact_sheet
    from pipelines.common.errors import HandoverStudioError

    sheet = contact_sheet(seed=args.seed, columns=args.columns, boxes=not args.no_boxes)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise HandoverStudioError(f"contact-sheet: cannot write {out}")
    print(f"wrote {out} ({sheet.shape[1]}x{sheet.shape[0]})")
    return 0
