"""Interpolation semantics of keyframed boxes and the import-side key recovery."""

from __future__ import annotations

import random

import pytest

from app.labels.boxes import BoxKey, LabelError, interpolate_box, keys_from_labels, resolve, resolve_frame


def test_linear_interpolation_between_keys() -> None:
    keys = [BoxKey(0, (0, 0, 10, 20)), BoxKey(10, (100, 50, 30, 40))]
    labels = resolve(keys, 12)
    assert labels[5] is not None and labels[5].box_xywh == (50.0, 25.0, 20.0, 30.0)
    assert labels[0] is not None and labels[10] is not None
    assert labels[5].keyframe is False and labels[0].keyframe and labels[10].keyframe
    assert labels[3] is not None and labels[3].box_xywh == (30.0, 15.0, 16.0, 26.0)
    # after the last key the box is held (CVAT), before the first nothing is labelled
    assert labels[11] is not None and labels[11].box_xywh == (100.0, 50.0, 30.0, 40.0)
    assert resolve(keys, 12)[5] == resolve_frame(keys, 5)


def test_absent_and_cover_semantics() -> None:
    keys = [
        BoxKey(2, (10, 10, 10, 10), cover=5),
        BoxKey(6, None, absent=True, cover=0),
        BoxKey(9, (40, 10, 10, 10)),
    ]
    labels = resolve(keys, 12)
    assert labels[0] is None and labels[1] is None
    # up to an absent key the box is held, with the cover of the key before
    assert labels[4] is not None and labels[4].box_xywh == (10.0, 10.0, 10.0, 10.0) and labels[4].cover == 5
    assert labels[4].occluded
    assert all(lab is not None and lab.absent and lab.box_xywh is None for lab in labels[6:9])
    assert (
        labels[10] is not None and labels[10].box_xywh == (40.0, 10.0, 10.0, 10.0) and not labels[10].occluded
    )


def test_machine_flag_spreads_to_interpolated_frames() -> None:
    keys = [BoxKey(0, (0, 0, 10, 10)), BoxKey(4, (4, 0, 10, 10), machine=True), BoxKey(8, (8, 0, 10, 10))]
    labels = resolve(keys, 9)
    assert [lab.machine for lab in labels if lab] == [False, True, True, True, True, True, True, True, False]


def test_bad_keys_are_refused() -> None:
    with pytest.raises(LabelError, match="zero or negative"):
        BoxKey(0, (0, 0, 0, 5))
    with pytest.raises(LabelError, match="cover"):
        BoxKey(0, (0, 0, 5, 5), cover=9)
    with pytest.raises(LabelError, match="needs a box"):
        BoxKey(0, None)


def test_interpolate_box_is_quantized() -> None:
    assert interpolate_box((0, 0, 1, 1), (1, 1, 2, 2), 1 / 3) == (0.3333, 0.3333, 1.3333, 1.3333)


def _content(labels: list) -> list:
    return [None if lab is None else (lab.box_xywh, lab.absent, lab.cover, lab.machine) for lab in labels]


def test_keys_from_labels_recovers_few_keys_and_reproduces_exactly() -> None:
    keys = [
        BoxKey(3, (0, 0, 10, 10)),
        BoxKey(20, (170, 34, 12, 8), cover=6),
        BoxKey(31, None, absent=True, cover=0),
        BoxKey(40, (5.5, 7.25, 10, 10), machine=True),
        BoxKey(47, (12.5, 9.25, 11, 10), machine=True),
    ]
    labels = resolve(keys, 60)
    got = keys_from_labels(labels)
    assert _content(resolve(got, 60)) == _content(labels)
    assert len(got) <= len(keys) + 2  # 3..20 linear, 20..30 held, absent, 40..47 linear, held tail
    with_flags = keys_from_labels(labels, keyframes={k.frame for k in keys})
    assert with_flags == keys


def test_keys_from_labels_random_tracks() -> None:
    rng = random.Random(3)
    for _ in range(30):
        n = 80
        frames = sorted(rng.sample(range(n), 8))
        keys = []
        for f in frames:
            if rng.random() < 0.2:
                keys.append(BoxKey(f, None, absent=True, cover=0))
            else:
                box = (rng.uniform(0, 600), rng.uniform(0, 400), rng.uniform(5, 90), rng.uniform(5, 90))
                keys.append(BoxKey(f, box, cover=rng.randint(0, 8), machine=rng.random() < 0.3))
        labels = resolve(keys, n)
        assert _content(resolve(keys_from_labels(labels), n)) == _content(labels)
