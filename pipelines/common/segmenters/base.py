"""What every segmenter returns: candidate region masks for the object-mask stage of the occlusion paper."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class SegmentSet:
    """Candidate segments of one image.

    ``masks`` is ``(K, h, w)`` bool at a working resolution ``shape = (h, w)`` that may be smaller than
    the image; a pixel ``(x, y)`` of the image lies at ``(x * scale, y * scale)`` in the masks.
    """

    masks: np.ndarray
    scale: float
    image_shape: tuple[int, int]

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.masks.shape[1]), int(self.masks.shape[2]))

    def __len__(self) -> int:
        return int(self.masks.shape[0])


class Segmenter(Protocol):
    """``__call__`` proposes segments; ``refine`` (optional work, may return its input) cleans the chosen one.

    ``rgb`` may be a crop of the frame; ``image_borders`` says which of its sides (top, bottom, left,
    right) are borders of the whole image, for rules that treat border-touching regions as background.
    """

    def __call__(
        self,
        rgb: np.ndarray,
        *,
        depth_m: np.ndarray | None = None,
        person_mask: np.ndarray | None = None,
        image_borders: tuple[bool, bool, bool, bool] = (True, True, True, True),
    ) -> SegmentSet: ...

    def refine(self, rgb: np.ndarray, mask: np.ndarray) -> np.ndarray: ...


def empty_set(image_shape: tuple[int, int]) -> SegmentSet:
    return SegmentSet(np.zeros((0, image_shape[0], image_shape[1]), bool), 1.0, image_shape)
