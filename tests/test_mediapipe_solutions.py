"""mediapipe's C++ start-up lines are held back on a graph's first call; every other line written then
reaches standard error unchanged."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from pipelines.common.mediapipe_solutions import drop_startup_lines, held_startup_lines

FEEDBACK = (
    b"W0000 00:00:1798133422.261011     948 inference_feedback_manager.cc:114] Feedback manager requires "
    b"a model with a single signature inference. Disabling support for feedback tensors.\n"
)


def test_drop_startup_lines_keeps_the_rest() -> None:
    data = b"INFO: Created TensorFlow Lite XNNPACK delegate for CPU.\n" + FEEDBACK + b"a real error\nlast"
    assert drop_startup_lines(data) == b"a real error\nlast"
    assert drop_startup_lines(b"") == b""


def test_held_lines_come_back_without_the_start_up_ones(capfd: pytest.CaptureFixture[str]) -> None:
    with held_startup_lines():
        os.write(2, FEEDBACK)
        os.write(2, b"written meanwhile by another part\n")
    os.write(2, b"after\n")
    err = capfd.readouterr().err
    assert "inference_feedback_manager" not in err
    assert err == "written meanwhile by another part\nafter\n"


def test_standard_error_is_restored_when_the_block_raises(capfd: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(RuntimeError, match="graph failed"), held_startup_lines():
        os.write(2, b"before the failure\n" + FEEDBACK)
        raise RuntimeError("graph failed")
    os.write(2, b"restored\n")
    assert capfd.readouterr().err == "before the failure\nrestored\n"


def test_a_real_hands_graph_opens_quietly(capfd: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("mediapipe", reason="mediapipe==0.10.21 is not installed")
    from pipelines.common.keypoints.mediapipe_hands import MediaPipeHands

    capfd.readouterr()
    hands = MediaPipeHands()  # built and called with its start-up lines held (one set per graph)
    try:
        time.sleep(0.5)  # its calculators open on the graph's threads after it is built
        assert "inference_feedback_manager" not in capfd.readouterr().err
        assert hands(np.zeros((240, 320, 3), np.uint8)) == []
        assert hands(np.zeros((240, 320, 3), np.uint8)) == []
    finally:
        hands.close()
    err = capfd.readouterr().err
    assert "inference_feedback_manager" not in err and "XNNPACK" not in err, err
