"""A contact sheet: frames from every scenario (both families, several objects and poses) in one image."""

from __future__ import annotations

import cv2
import numpy as np

from app.generate.scenes.approach import SCENARIOS, ApproachConfig, ApproachScene, RenderedFrame
from app.generate.scenes.grid import GridConfig, GridScene

# grid variations shown: every pose and every object at least once, both heights and depths
GRID_PICKS: tuple[tuple[str, str, str, str], ...] = (
    ("one_side", "suitcase", "high", "near"),
    ("one_side_mirrored", "basket", "low", "far"),
    ("sides", "box1", "high", "far"),
    ("down", "box2", "low", "near"),
    ("sides", "cushion", "low", "near"),
    ("down", "suitcase", "high", "far"),
    ("one_side", "box2", "high", "far"),
    ("one_side_mirrored", "cushion", "high", "near"),
)
APPROACH_TIMES = (0.15, 0.55, 0.97)  # fractions of the sequence: walking, stopping, reaching


def _tile(fr: RenderedFrame, label: str, size: tuple[int, int], boxes: bool) -> np.ndarray:
    img = fr.rgb.copy()
    if boxes and not fr.gt_box["absent"]:
        x, y, w, h = fr.gt_box["box_xywh"]
        cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), (0, 255, 0), 2)
    img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    cv2.rectangle(img, (0, 0), (size[0], 18), (0, 0, 0), -1)
    cv2.putText(img, label, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def contact_sheet(
    *, seed: int = 0, tile: tuple[int, int] = (320, 240), columns: int = 5, boxes: bool = True
) -> np.ndarray:
    """``(H, W, 3) uint8`` RGB sheet: 4 approach scenarios x 3 moments, then 8 grid variations."""
    tiles = []
    for i, scenario in enumerate(SCENARIOS):
        scene = ApproachScene(scenario, seed + i, ApproachConfig(seconds=6.0))
        for frac in APPROACH_TIMES:
            k = min(scene.n - 1, int(frac * scene.n))
            tiles.append(
                _tile(
                    scene.render(k),
                    f"approach {scenario} {scene.object_name} t={k / scene.cfg.fps:.1f}s",
                    tile,
                    boxes,
                )
            )
    grid = GridScene(0, seed, GridConfig())
    by_attr = {(v.pose, v.object, v.height, v.depth): v for v in grid.variations}
    for pick in GRID_PICKS:
        v = by_attr[pick]
        tiles.append(_tile(grid.render(v, 3), "grid " + " ".join(pick), tile, boxes))
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[r : r + columns]) for r in range(0, len(tiles), columns)]
    return np.vstack(rows)
