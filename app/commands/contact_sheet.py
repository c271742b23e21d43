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

    from app import atomic
    from app.generate.contact_sheet import contact_sheet
    from pipelines.common.errors import HandoverStudioError

    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise HandoverStudioError(f"--out {out}: the sheet is a .png (or .jpg) file")
    sheet = contact_sheet(seed=args.seed, columns=args.columns, boxes=not args.no_boxes)
    ok, data = cv2.imencode(out.suffix.lower(), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise HandoverStudioError(f"contact-sheet: cannot encode {out}")
    try:
        atomic.write_bytes(out, data.tobytes())
    except OSError as e:
        raise HandoverStudioError(f"{e.filename or out}: cannot write: {e.strerror or e}") from None
    print(f"wrote {out} ({sheet.shape[1]}x{sheet.shape[0]})")
    return 0
