"""The adaptive, delay-compensated box Kalman filter (pipelines/fast_tracking/kalman.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from pipelines.fast_tracking.kalman import (
    H_BOX,
    H_MOTION,
    H_VELOCITY,
    AdaptiveBoxKalman,
    FlowCheck,
    FlowMotionCheck,
    Measurement,
    box_R,
    centre_offset_sq,
    depth_noise_scale,
    flow_noise_scale,
    laplacian_variance,
    motion_measurement,
    plausible_size_margin,
    process_noise,
    siamese_noise_scale,
    size_measurement,
    transition,
    verification_noise_scale,
)

DT = 1 / 30


def _plain(box: np.ndarray, **kw: object) -> AdaptiveBoxKalman:
    return AdaptiveBoxKalman(
        box,
        dt_s=DT,
        adapt_measurement_noise=False,
        adapt_process_noise=False,
        **kw,  # type: ignore[arg-type]
    )


def test_matches_filterpy_reference() -> None:
    rng = np.random.default_rng(0)
    box = np.array([100.0, 80.0, 40.0, 30.0])
    ours = _plain(box)
    ref = KalmanFilter(dim_x=6, dim_z=4)
    ref.x = ours.x.copy()
    ref.P = ours.P.copy()
    ref.F = transition(DT)
    ref.Q = process_noise(DT, ours.accel_std_px_s2, ours.size_std_px_s)
    ref.H = H_BOX.copy()
    R = np.diag([4.0, 4.0, 9.0, 9.0])
    ref.R = R
    for k in range(40):
        z = np.array([120 + 3 * k, 95 - k, 40, 30]) + rng.normal(0, 2, 4)
        ours.step([Measurement("flow", z, R)])
        ref.predict()
        ref.update(z)
        np.testing.assert_allclose(ours.x, ref.x, atol=1e-9)
        np.testing.assert_allclose(ours.P, ref.P, atol=1e-9)


def test_box_and_motion_measurements_stack_as_in_filterpy() -> None:
    # a box and a motion measurement ([vx, vy, w, h]) in one augmented update, against filterpy's
    # filter with the stacked H and the block-diagonal R
    rng = np.random.default_rng(3)
    box = np.array([100.0, 80.0, 40.0, 30.0])
    ours = _plain(box)
    ref = KalmanFilter(dim_x=6, dim_z=8)
    ref.x, ref.P, ref.F = ours.x.copy(), ours.P.copy(), transition(DT)
    ref.Q = process_noise(DT, ours.accel_std_px_s2, ours.size_std_px_s)
    ref.H = np.vstack([H_BOX, H_MOTION])
    Rb, Rm = np.diag([4.0, 4.0, 9.0, 9.0]), np.diag([400.0, 400.0, 4.0, 4.0])
    ref.R = np.block([[Rb, np.zeros((4, 4))], [np.zeros((4, 4)), Rm]])
    for k in range(30):
        zb = np.array([120 + 3 * k, 95 - k, 40, 30]) + rng.normal(0, 2, 4)
        zm = np.array([90.0, -30.0, 40, 30]) + rng.normal(0, 5, 4)
        info = ours.step([Measurement("siamese", zb, Rb), Measurement("flow", zm, Rm, H=H_MOTION)])
        assert info.fused == ("siamese", "flow")
        ref.predict()
        ref.update(np.concatenate([zb, zm]))
        np.testing.assert_allclose(ours.x, ref.x, atol=1e-8)
        np.testing.assert_allclose(ours.P, ref.P, atol=1e-8)


def test_size_measurement_moves_the_size_alone_and_is_gated() -> None:
    # an approaching object: the box's size from its distance, 50 -> 80 px over 30 frames, while no
    # other source measures the size (a box every frame at the right place with the old size is given a
    # large size noise, as a segment merged with the hand would be)
    f = _plain(np.array([100.0, 100.0, 50.0, 50.0]))
    for k in range(30):
        side = 50.0 + k
        centre_box = Measurement(
            "siamese", np.array([125.0, 125.0, 50.0, 50.0]), np.diag([4.0, 4.0, 1e6, 1e6])
        )
        info = f.step([centre_box, size_measurement("depth_size", np.array([side, side]), 2.0)])
        assert info.fused == ("siamese", "depth_size")
    np.testing.assert_allclose(f.x[[4, 5]], [79.0, 79.0], atol=2.0)
    np.testing.assert_allclose(f.x[[0, 1]], [125.0, 125.0], atol=0.5)
    # a size ten times the box's is not the object's
    info = f.step([size_measurement("depth_size", np.array([800.0, 800.0]), 2.0)])
    assert info.rejected == ("depth_size",) and f.x[4] < 100


def test_motion_measurement_does_not_follow_a_drifting_box() -> None:
    # an object at rest; a tracker whose box creeps down 1 px a frame (as the flow's box on a
    # textureless object, its features on the table) and a noisy absolute box every third frame. As a
    # box the creeping tracker drags the estimate 60 px down with it; as a motion its error does not
    # add up: the absolute box holds the estimate within a few pixels.
    truth = np.array([200.0, 150.0, 40.0, 60.0])  # cx, cy, w, h
    rng = np.random.default_rng(0)
    errors = {}
    for as_motion in (False, True):
        f = AdaptiveBoxKalman(np.array([180.0, 120.0, 40.0, 60.0]), dt_s=DT)
        before = np.array([180.0, 120.0, 40.0, 60.0])
        for k in range(60):
            after = before + (0.0, 1.0, 0.0, 0.0)
            ms = []
            if as_motion:
                prior = f.predicted_box_xywh(DT)
                ms.append(
                    motion_measurement("flow", before, after, prior, DT, (0.5 / DT) ** 2, np.eye(2) * 4)
                )
            else:
                ms.append(
                    Measurement("flow", np.array([after[0] + 20, after[1] + 30, 40, 60]), np.eye(4) * 4)
                )
            if k % 3 == 0:
                ms.append(Measurement("siamese", truth + rng.normal(0, 2, 4), np.eye(4) * 16))
            f.step(ms, DT)
            before = after
        errors[as_motion] = float(np.hypot(*(f.x[:2] - truth[:2])))
    assert errors[True] < 6.0 and errors[False] > 50.0, errors
    m = motion_measurement("flow", np.array([0, 0, 10, 20.0]), np.array([3, -1, 11, 22.0]),
                           np.array([5, 5, 20, 40.0]), 0.5, 1.0, np.eye(2))  # fmt: skip
    np.testing.assert_allclose(m.z, [(3 + 5.5 - 5) / 0.5, (-1 + 11 - 10) / 0.5, 22.0, 44.0])
    assert m.gate and m.H is H_MOTION
    late = Measurement("flow", m.z, m.R, step=f.k - 2, H=H_MOTION)
    with pytest.raises(ValueError, match="a late measurement must be a box"):
        f.step([late], DT)


def test_augmented_observation_equals_sequential_updates() -> None:
    box = np.array([10.0, 10.0, 20.0, 20.0])
    aug, seq = _plain(box), KalmanFilter(dim_x=6, dim_z=4)
    seq.x, seq.P, seq.F, seq.H = aug.x.copy(), aug.P.copy(), transition(DT), H_BOX.copy()
    seq.Q = process_noise(DT, aug.accel_std_px_s2, aug.size_std_px_s)
    R1, R2 = np.diag([1.0, 2.0, 3.0, 4.0]), np.diag([5.0, 1.0, 2.0, 2.0])
    z1, z2 = np.array([22.0, 19.0, 21.0, 19.0]), np.array([19.0, 21.0, 20.0, 22.0])
    info = aug.step([Measurement("flow", z1, R1), Measurement("depth", z2, R2)])
    assert info.fused == ("flow", "depth")
    seq.predict()
    seq.update(z1, R=R1)
    seq.update(z2, R=R2)
    np.testing.assert_allclose(aug.x, seq.x, atol=1e-8)
    np.testing.assert_allclose(aug.P, seq.P, atol=1e-8)


def _truth(n: int) -> np.ndarray:
    """A curved approach path (px): constant speed in x, a slow sway in y."""
    t = np.arange(n) * DT
    cx = 300 + 300 * t
    cy = 200 + 40 * np.sin(2 * np.pi * 0.4 * t)
    return np.stack([cx, cy], axis=1)


def _run_delayed(compensate: bool, delay: int = 5, every: int = 5) -> float:
    n = 90
    truth = _truth(n)
    f = _plain(np.array([truth[0, 0] - 20, truth[0, 1] - 20, 40, 40]), compensate_delay=compensate)
    R = np.diag([1.0, 1.0, 1.0, 1.0])
    errs = []
    for k in range(1, n):
        ms = []
        s = k - delay
        # a perfect measurement of frame s arrives at frame k; like the async worker, the next one is
        # taken when the previous one arrives
        if s >= 0 and s % every == 0:
            ms.append(Measurement("siamese", np.array([*truth[s], 40, 40]), R, step=s))
        f.step(ms)
        errs.append(np.hypot(*(f.x[:2] - truth[k])))
    return float(np.sqrt(np.mean(np.square(errs[10:]))))


def test_delay_compensation_tracks_a_late_perfect_measurement_better() -> None:
    rmse_comp = _run_delayed(True)
    rmse_simple = _run_delayed(False)
    assert rmse_comp < 0.3 * rmse_simple, (rmse_comp, rmse_simple)
    assert rmse_comp < 10.0


def test_overlapping_late_measurement_is_rejected() -> None:
    f = _plain(np.array([0.0, 0.0, 20.0, 20.0]))
    R = np.eye(4)
    for _ in range(6):
        f.step([])
    assert f.step([Measurement("siamese", np.array([10.0, 10, 20, 20]), R, step=3)]).fused == ("siamese",)
    assert f.step([Measurement("siamese", np.array([10.0, 10, 20, 20]), R, step=5)]).rejected == ("siamese",)


def test_zero_delay_compensation_is_the_ordinary_update() -> None:
    box = np.array([50.0, 50.0, 20.0, 20.0])
    a, b = _plain(box), _plain(box)
    R = np.eye(4) * 3
    for k in range(5):
        z = np.array([60.0 + k, 60.0, 20.0, 20.0])
        a.step([Measurement("siamese", z, R, step=a.k + 1)])  # arrives on time
        b.step([Measurement("siamese", z, R)])
    np.testing.assert_allclose(a.x, b.x)


def test_measurement_noise_fades_towards_new_value() -> None:
    f = AdaptiveBoxKalman(np.array([0.0, 0.0, 10.0, 10.0]), alpha=0.5, adapt_process_noise=False)
    z = np.array([5.0, 5.0, 10.0, 10.0])
    f.step([Measurement("flow", z, np.eye(4))])
    f.step([Measurement("flow", z, 9 * np.eye(4))])
    np.testing.assert_allclose(f.R["flow"], 5 * np.eye(4))  # 0.5 * 1 + 0.5 * 9
    for _ in range(20):
        f.step([Measurement("flow", z, 9 * np.eye(4))])
    np.testing.assert_allclose(f.R["flow"], 9 * np.eye(4), rtol=1e-4)


def test_noise_models_react_to_blur_and_speed() -> None:
    rng = np.random.default_rng(1)
    sharp = (rng.random((120, 160)) * 255).astype(np.uint8)
    blurred = cv2.GaussianBlur(sharp, (0, 0), 3.0)
    v_sharp, v_blur = laplacian_variance(sharp), laplacian_variance(blurred)
    assert v_blur < 0.1 * v_sharp
    assert flow_noise_scale(v_blur) > 2 * flow_noise_scale(v_sharp)
    slow = siamese_noise_scale(speed_px_s=10.0, side_px=50.0, score=0.9)
    fast = siamese_noise_scale(speed_px_s=500.0, side_px=50.0, score=0.9)
    assert fast > 5 * slow
    assert siamese_noise_scale(10.0, 50.0, 0.3) > slow  # a weak match is trusted less
    R = box_R(np.array([0, 0, 100, 100]), 0.05, 0.1)
    np.testing.assert_allclose(np.diag(R), [25, 25, 100, 100])
    # depth: worse far away, and for a segment of another size than the predicted box, either way
    assert depth_noise_scale(2.0) > 10 * depth_noise_scale(0.5)
    assert depth_noise_scale(0.8, 1.5) == pytest.approx(depth_noise_scale(0.8, 1 / 1.5))
    assert depth_noise_scale(0.8, 1.5) == pytest.approx(1.5**4 * depth_noise_scale(0.8))
    assert depth_noise_scale(0.8, 2.0, area_power=0.0) == depth_noise_scale(0.8)


def test_process_noise_grows_after_a_sudden_manoeuvre() -> None:
    f = AdaptiveBoxKalman(np.array([0.0, 0.0, 20.0, 20.0]), dt_s=DT, beta=0.8)
    R = np.eye(4)
    x = 10.0
    for _ in range(30):  # steady 3 px / frame
        x += 3
        f.step([Measurement("flow", np.array([x, 10, 20, 20]), R)])
    q_steady = np.trace(f.Q_adapt)
    for _ in range(3):  # reversal at 15 px / frame
        x -= 15
        f.step([Measurement("flow", np.array([x, 10, 20, 20]), R)])
    assert np.trace(f.Q_adapt) > 5 * q_steady


def test_gate_rejects_an_outlier() -> None:
    f = _plain(np.array([0.0, 0.0, 20.0, 20.0]))
    for _ in range(10):
        f.step([Measurement("siamese", np.array([10.0, 10.0, 20.0, 20.0]), np.eye(4))])
    info = f.step([Measurement("flow", np.array([300.0, 10.0, 20.0, 20.0]), np.eye(4), gate=True)])
    assert info.rejected == ("flow",) and abs(f.x[0] - 10) < 1


def test_solve_spd_matches_numpy_and_falls_back_when_not_positive_definite() -> None:
    from pipelines.fast_tracking.kalman import solve_spd

    rng = np.random.default_rng(3)
    A = rng.normal(size=(8, 8))
    S = A @ A.T + 8 * np.eye(8)
    B = rng.normal(size=(8, 6))
    np.testing.assert_allclose(solve_spd(S, B), np.linalg.solve(S, B), rtol=1e-10, atol=1e-12)
    y = rng.normal(size=8)
    assert solve_spd(S, y).shape == (8,)
    np.testing.assert_allclose(solve_spd(S, y), np.linalg.solve(S, y), rtol=1e-10, atol=1e-12)
    indefinite = np.diag([2.0, -1.0, 3.0, 0.5])  # Cholesky fails: LU takes over
    np.testing.assert_allclose(solve_spd(indefinite, np.ones(4)), [0.5, -1.0, 1 / 3, 2.0], rtol=1e-12)


def test_centre_offset_is_in_sides_of_the_second_box() -> None:
    # centres (25, 20) and (20, 20); the second box's side sqrt(10 * 40) = 20: offsets (0.25, 0)
    assert centre_offset_sq(np.array([20.0, 15, 10, 10]), np.array([15.0, 0, 10, 40])) == pytest.approx(
        (0.25**2 + 0) / 2
    )


def test_flow_check_blames_the_flow_only_when_depth_sides_with_the_siamese_box() -> None:
    siamese = np.array([100.0, 100, 40, 40])
    drifted = siamese + [12.0, 8, 0, 0]  # 0.3 and 0.2 of the side: e2 = 0.065
    segment = siamese + [1.0, -1, 2, 0]

    alone = FlowCheck(0.3)
    for step in range(0, 30, 3):
        alone.add_flow(step, drifted)
        alone.add_siamese(step, siamese, score=0.97)
    assert alone.e2 == 0.0 and alone.scale(0.05, 0.04) == 1.0  # the Siamese box alone does not count

    check = FlowCheck(0.3)
    for step in range(0, 30, 3):
        check.add_flow(step, drifted)
        check.add_segment(step + 1, segment)  # fused a frame after the Siamese frame
        check.add_siamese(step, siamese, score=0.97)
    assert check.e2 == pytest.approx(0.065 * (1 - 0.7**10))
    assert check.scale(0.05, 0.04) == pytest.approx((check.e2 - 0.05**2) / 0.04**2)
    assert check.scale(0.05, 0.04) > 30

    before = check.e2
    check.add_flow(40, siamese + [12.0, 8, 0, 0])
    check.add_siamese(40, siamese, score=0.5)  # not confident: ignored
    check.add_siamese(41, siamese, score=0.99)  # no flow box of that step: ignored
    assert check.e2 == before
    check.add_flow(42, siamese)
    check.add_siamese(42, siamese, score=0.99)  # agreement lowers it without a segment
    assert check.e2 == pytest.approx(0.7 * before)

    lenient = FlowCheck(0.3, depth_iou=0.0)
    lenient.add_flow(0, drifted)
    lenient.add_siamese(0, siamese, score=0.97)
    assert lenient.e2 == pytest.approx(0.3 * 0.065)


def test_flow_motion_check_measures_the_flow_against_the_siamese_displacement() -> None:
    # a Siamese box every third frame moving 3 px a frame to the right; a flow that says the object
    # stands still (its features on the background) is given the variance of its shortfall, a flow
    # that moves with it none, and a result below the score counts for nothing
    box = np.array([100.0, 100.0, 40.0, 40.0])
    for flow_px, expected_var in ((0.0, 9.0 * 3), (3.0, 0.0)):
        check = FlowMotionCheck(1.0, min_score=0.9)
        for k in range(1, 13):
            before = box + (3.0 * (k - 1) + 0.0, 0, 0, 0)
            check.add_shift(k, before, before + (flow_px, 0, 0, 0))
            if k % 3 == 0:
                check.add_siamese(k, box + (3.0 * k, 0, 0, 0), 0.95, 0.0)
        # (9 px in x, 0 in y over three frames: mean of squares 81 / 2, over 3 frames: 13.5 px^2)
        assert check.var_px2 == pytest.approx(expected_var / 2), (flow_px, check.var_px2)
    low = FlowMotionCheck(1.0, min_score=0.9)
    for k in range(1, 7):
        low.add_shift(k, box, box)
        if k % 3 == 0:
            low.add_siamese(k, box + (3.0 * k, 0, 0, 0), 0.5, 0.0)
    assert low.var_px2 == 0.0


def test_restart_forgets_the_motion_and_its_certainty() -> None:
    # after a steady motion the filter is sure of its velocity; restarted on a box it is at rest there
    # with its initial covariance, and the next step's history starts from it
    f = AdaptiveBoxKalman(np.array([100.0, 100.0, 40.0, 40.0]), dt_s=DT)
    P0 = f.P.copy()
    for k in range(30):
        f.step([Measurement("siamese", np.array([120.0 + 5 * k, 120.0, 40.0, 40.0]), np.eye(4) * 4)], DT)
    assert f.P[2, 2] < 0.1 * P0[2, 2] and abs(f.x[2]) > 100
    f.restart(np.array([300.0, 50.0, 30.0, 20.0]))
    np.testing.assert_allclose(f.x, [315.0, 60.0, 0.0, 0.0, 30.0, 20.0])
    np.testing.assert_allclose(f.P, P0)
    # a measurement of this step, arriving late, is fused against the restarted state
    late = Measurement("siamese", np.array([317.0, 60.0, 30.0, 20.0]), np.eye(4) * 4, step=f.k)
    f.step([], DT)
    info = f.step([late], DT)
    assert info.fused == ("siamese",) and abs(f.x[0] - 316.0) < 1.5


def test_verification_scales_the_siamese_noise_within_bounds() -> None:
    assert verification_noise_scale(0.0, 0.05) == pytest.approx(1.0)
    assert verification_noise_scale(0.05, 0.05) == pytest.approx(np.exp(-1.0))
    assert verification_noise_scale(-0.05, 0.05) == pytest.approx(np.exp(1.0))
    assert verification_noise_scale(1.0, 0.05) == pytest.approx(0.25)  # the Siamese's at most halves its std
    assert verification_noise_scale(-1.0, 0.05) == pytest.approx(4.0)
    assert verification_noise_scale(-1.0, 0.05, high=1.0) == pytest.approx(1.0)
    assert verification_noise_scale(-1.0, 0.0) == 1.0  # off


def test_a_measurements_factor_applies_after_the_fading_and_is_not_kept() -> None:
    f = AdaptiveBoxKalman(np.array([0.0, 0.0, 10.0, 10.0]), alpha=0.5, adapt_process_noise=False)
    z = np.array([5.0, 5.0, 10.0, 10.0])
    f.step([Measurement("siamese", z, np.eye(4))])
    R_used = f._faded_R(Measurement("siamese", z, 9 * np.eye(4), factor=np.array([0.25, 0.25, 4.0, 4.0])))
    np.testing.assert_allclose(np.diag(R_used), [1.25, 1.25, 20.0, 20.0])  # (0.5 * 1 + 0.5 * 9) x factor
    np.testing.assert_allclose(f.R["siamese"], 5 * np.eye(4))  # the source's faded level, unscaled


def test_motion_without_size_measures_the_velocity_alone() -> None:
    before, after = np.array([10.0, 10, 20, 20]), np.array([13.0, 14, 22, 22])
    m = motion_measurement("flow", before, after, before, 0.1, 4.0, np.eye(2), with_size=False)
    np.testing.assert_allclose(m.z, [40.0, 50.0])  # the centre moved (4, 5) px in 0.1 s
    np.testing.assert_allclose(m.observation(), H_VELOCITY)
    np.testing.assert_allclose(m.R, 4.0 * np.eye(2))
    # a source that measures fewer rows at times fades each kind apart
    f = AdaptiveBoxKalman(before, adapt_process_noise=False)
    f.step([motion_measurement("flow", before, after, before, DT, 4.0, np.eye(2))])
    f.step([m])
    assert f.R["flow"].shape == (4, 4) and f.R["flow/2"].shape == (2, 2)


def test_a_size_that_turns_from_tall_to_flat_gets_no_trust() -> None:
    hint = np.array([0.0, 0.0, 46.0, 69.0])  # a cup, tall
    flat = np.array([0.0, 0.0, 72.0, 47.0])  # the hand under it, flat
    grown = np.array([0.0, 0.0, 52.0, 75.0])  # the cup, closer
    assert plausible_size_margin(0.066, flat, hint, 1.3) == 0.0
    assert plausible_size_margin(-0.02, flat, hint, 1.3) == -0.02  # a distrust stays
    assert plausible_size_margin(0.066, grown, hint, 1.3) == 0.066
    assert plausible_size_margin(0.066, flat, hint, float("inf")) == 0.066  # no bound
