"""Adaptive Kalman filter over a 2D box with delay compensation (fast-perception paper, section 3.2.4).

State ``x = [cx, cy, vx, vy, w, h]`` (pixels, pixels per second), constant-velocity model (eq. 1). The
paper's measurements are boxes ``y = [cx, cy, w, h]`` with the same ``H`` (``H1 = H2 = H3``); ours add
the motion measurement ``[vx, vy, w, h]`` (``H_MOTION``, :func:`motion_measurement`) for a tracker whose
box drifts: the optical flow on a textureless object.

- eq. 2, augmented observation: the measurements that arrived at step k are stacked into one
  update, ``H' = [H; H; ...]``, ``R' = diag(R_1, R_2, ...)``. The prediction is
  ``filterpy.kalman.predict``; the update is filterpy's Joseph-form update written with
  a Cholesky solve, ``solve_spd`` (filterpy's ``update`` inverts S with ``inv`` and computes a
  log-likelihood with scipy, ten times the cost here); the tests hold both to filterpy's ``KalmanFilter``.
- eqs. 3-6, delay compensation (Larsen et al. 1998): a measurement of step ``s = k - n`` is fused at
  k with the gain ``K = M P_s H^T (H P_s H^T + R)^-1`` where
  ``M = prod_{i=0}^{n-1} (I - K_{k-i} H'_{k-i}) A_{k-i-1}`` and the innovation ``y_s - H x_s`` (the
  extrapolated measurement of eq. 4 minus ``H x_k``); ``P_k+ = P_k - K H P_s M^T``. The paper prints
  eq. 6 without ``P_s``; with it the gain has the right units and reduces to the ordinary gain at n = 0.
  ``x_s, P_s`` are the estimate and covariance kept for step s after its own update. The method
  assumes late measurements do not overlap (the next one is taken at or after the step the previous
  one was fused), which is how the asynchronous Siamese worker runs; an overlapping one would be
  counted twice (``P_s`` does not know the later-arriving information) and is rejected.
- eq. 7, measurement-noise adaptation per source with fading factor ``alpha``:
  ``R_k = alpha R_{k-1} + (1 - alpha) R*_k``; the ``R*`` models are the functions at the bottom.
- eqs. 8-10, process-noise adaptation with forgetting factor ``beta``: ``Q* = K E{eps eps^T} K^T`` of
  the step's updates, ``Q_{k+1} = beta Q_k + (1 - beta) Q*`` (plus the constant model ``Q`` as a floor,
  so the filter never freezes). ``E{eps eps^T}`` is taken as the sample ``eps eps^T`` of the actual
  innovation, as in the paper's reference [2] (Akhlaghi et al. 2017); with its expectation ``S`` the
  estimate would not depend on the data at all.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import predict as kf_predict

from pipelines.common.boxes import centre, cxcywh_to_xywh, iou_pair, xywh_to_cxcywh

H_BOX = np.eye(6)[[0, 1, 4, 5]]
"""A box: ``[cx, cy, w, h]`` of the state ``[cx, cy, vx, vy, w, h]``."""
H_MOTION = np.eye(6)[[2, 3, 4, 5]]
"""A box's motion: ``[vx, vy, w, h]`` (see :func:`motion_measurement`)."""
H_VELOCITY = np.eye(6)[[2, 3]]
"""A box's velocity alone: ``[vx, vy]`` (:func:`motion_measurement` without its size)."""
H_SIZE = np.eye(6)[[4, 5]]
"""A box's size alone: ``[w, h]`` (see :func:`size_measurement`)."""
CHI2_4DOF_999 = 18.47  # 99.9 % gate on a 4-dof innovation
CHI2_GATE_999 = {1: 10.83, 2: 13.82, 3: 16.27, 4: CHI2_4DOF_999}  # 99.9 % gates by dimension


def scale_variances(R: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """``R`` with row i's variance multiplied by ``factor[i]`` (``D R D``, ``D = diag(sqrt(factor))``)."""
    d = np.sqrt(np.asarray(factor, dtype=np.float64))
    return np.asarray(R, dtype=np.float64) * np.outer(d, d)


def solve_spd(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``S^-1 B`` for a small symmetric positive-definite ``S`` (Cholesky, LU if that fails).

    OpenCV's solver, not numpy's LAPACK: on a loaded machine OpenBLAS costs up to ~1.7 ms a call for
    these 4x4 / 8x8 systems (its threads contend with OpenCV's), against ~20 us here.
    """
    S = np.ascontiguousarray(S, dtype=np.float64)
    Bm = np.ascontiguousarray(B, dtype=np.float64)
    vec = Bm.ndim == 1
    if vec:
        Bm = Bm.reshape(-1, 1)
    ok, X = cv2.solve(S, Bm, flags=cv2.DECOMP_CHOLESKY)
    if not ok:
        ok, X = cv2.solve(S, Bm, flags=cv2.DECOMP_LU)
        if not ok:
            X = np.linalg.lstsq(S, Bm, rcond=None)[0]
    return X.reshape(-1) if vec else X


def kf_update(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, H: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Kalman update (as ``filterpy.kalman.update``): returns ``x, P, innovation, K, S``.

    ``K = P H^T S^-1``, ``S = H P H^T + R``, Joseph form ``P = (I - KH) P (I - KH)^T + K R K^T``.
    """
    y = z - H @ x
    PHT = P @ H.T
    S = H @ PHT + R
    K = solve_spd(S, PHT.T).T  # S is symmetric: (S^-1 (P H^T)^T)^T = P H^T S^-1
    x = x + K @ y
    I_KH = np.eye(len(x)) - K @ H
    P = I_KH @ P @ I_KH.T + K @ R @ K.T
    return x, P, y, K, S


def transition(dt_s: float) -> np.ndarray:
    """``A`` (6x6): constant velocity for the centre, constant size."""
    A = np.eye(6)
    A[0, 2] = A[1, 3] = dt_s
    return A


def process_noise(dt_s: float, accel_std_px_s2: float, size_std_px_s: float) -> np.ndarray:
    """Model ``Q`` (6x6): white-noise acceleration on the centre (filterpy), random walk on the size."""
    return _process_noise(float(dt_s), float(accel_std_px_s2), float(size_std_px_s)).copy()


@functools.lru_cache(maxsize=64)
def _process_noise(dt_s: float, accel_std_px_s2: float, size_std_px_s: float) -> np.ndarray:
    # cached: the frame interval is nearly always the same, and filterpy's construction is slow
    Q = np.zeros((6, 6))
    q = Q_discrete_white_noise(dim=2, dt=dt_s, var=accel_std_px_s2**2)
    for pos, vel in ((0, 2), (1, 3)):
        Q[np.ix_([pos, vel], [pos, vel])] = q
    Q[4, 4] = Q[5, 5] = (size_std_px_s**2) * dt_s
    return Q


@dataclass(frozen=True)
class Measurement:
    """One box measurement ``z = [cx, cy, w, h]`` with its noise ``R`` (4x4, px^2).

    ``step`` is the filter step the measurement was taken at (None = now); ``R`` is the source's
    *new* covariance ``R*`` before fading. ``gate``: reject it when the innovation fails a chi2 test.
    """

    source: str
    z: np.ndarray
    R: np.ndarray
    step: int | None = None
    gate: bool = False
    H: np.ndarray | None = None
    """Observation matrix (rows x 6); None = ``H_BOX`` (a box). Late measurements must be boxes."""
    factor: np.ndarray | None = None
    """Per-row factors on the variances of ``R`` after eq. 7's fading (this measurement's own evidence,
    the Siamese box's verification, not the source's noise level that the fading tracks); None = 1."""

    def observation(self) -> np.ndarray:
        return H_BOX if self.H is None else self.H


@dataclass
class _History:
    step: int
    x: np.ndarray  # posterior after the step's updates
    P: np.ndarray
    T: np.ndarray  # (I - K' H') A_{k-1}: how the error at k-1 maps to the error at k


@dataclass(frozen=True)
class KalmanStepInfo:
    """What the filter did at one step: which sources it fused, which it rejected, and the delay used."""

    fused: tuple[str, ...] = ()
    rejected: tuple[str, ...] = ()
    delay_steps: dict[str, int] = field(default_factory=dict)


@dataclass
class _StepLog:
    """What one step fused and rejected so far, and the delays used (built into ``KalmanStepInfo``)."""

    fused: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    delays: dict[str, int] = field(default_factory=dict)


class AdaptiveBoxKalman:
    """The box filter. ``step(dt_s, measurements)`` = predict, fuse the current ones (eq. 2), fuse the
    late ones (eqs. 3-6 when ``compensate_delay``, else as if they were current), adapt Q (eqs. 8-10).
    """

    def __init__(
        self,
        box_xywh: np.ndarray,
        *,
        dt_s: float = 1 / 30,
        accel_std_px_s2: float = 800.0,
        size_std_px_s: float = 40.0,
        init_pos_std_px: float = 4.0,
        init_vel_std_px_s: float = 200.0,
        alpha: float = 0.7,
        beta: float = 0.8,
        compensate_delay: bool = True,
        adapt_measurement_noise: bool = True,
        adapt_process_noise: bool = True,
        history: int = 120,
        step0: int = 0,
    ) -> None:
        z = xywh_to_cxcywh(box_xywh)
        self.x = np.array([z[0], z[1], 0.0, 0.0, z[2], z[3]])
        self.P0 = np.diag(
            [init_pos_std_px**2] * 2 + [init_vel_std_px_s**2] * 2 + [init_pos_std_px**2] * 2
        ).astype(np.float64)
        self.P = self.P0.copy()
        self.dt_s = dt_s
        self.accel_std_px_s2 = accel_std_px_s2
        self.size_std_px_s = size_std_px_s
        self.alpha = alpha
        self.beta = beta
        self.compensate_delay = compensate_delay
        self.adapt_measurement_noise = adapt_measurement_noise
        self.adapt_process_noise = adapt_process_noise
        self.Q_adapt = np.zeros((6, 6))
        self.R: dict[str, np.ndarray] = {}
        self.k = step0  # the step of the initial box; late measurements name steps on this count
        self.k0 = step0
        self._last_late_fused_step = -1
        self._hist: deque[_History] = deque(maxlen=history)
        self._hist.append(_History(step0, self.x.copy(), self.P.copy(), np.eye(6)))

    def restart(self, box_xywh: np.ndarray) -> None:
        """Start again from ``box_xywh`` at rest with the initial covariance (the motion unknown), as
        the current step's estimate."""
        z = xywh_to_cxcywh(box_xywh)
        self.x = np.array([z[0], z[1], 0.0, 0.0, z[2], z[3]])
        self.P = self.P0.copy()
        self._hist[-1].x = self.x.copy()
        self._hist[-1].P = self.P.copy()

    # --- pieces --------------------------------------------------------------------------------
    def box_xywh(self) -> np.ndarray:
        return cxcywh_to_xywh(self.x[[0, 1, 4, 5]])

    def predicted_box_xywh(self, dt_s: float | None = None) -> np.ndarray:
        """The box the motion model expects at the next step (the state is not changed)."""
        x = transition(self.dt_s if dt_s is None else float(dt_s)) @ self.x
        return cxcywh_to_xywh(x[[0, 1, 4, 5]])

    def speed_px_s(self) -> float:
        return float(np.hypot(self.x[2], self.x[3]))

    def box_cov(self) -> np.ndarray:
        """4x4 covariance of ``[cx, cy, w, h]``."""
        return H_BOX @ self.P @ H_BOX.T

    def _faded_R(self, m: Measurement) -> np.ndarray:
        """eq. 7 for one source (a source that measures fewer rows at times, the flow's velocity without
        its size, fades those apart); without adaptation, the source's R* as given."""
        R_star = np.asarray(m.R, dtype=np.float64)
        if not self.adapt_measurement_noise:
            return R_star if m.factor is None else scale_variances(R_star, m.factor)
        key = m.source
        if key in self.R and self.R[key].shape != R_star.shape:  # the source measured fewer rows
            key = f"{m.source}/{len(R_star)}"
        prev = self.R.get(key)
        R = R_star if prev is None else self.alpha * prev + (1 - self.alpha) * R_star
        self.R[key] = R
        return R if m.factor is None else scale_variances(R, m.factor)

    def _gated(self, m: Measurement, R: np.ndarray, x: np.ndarray, P: np.ndarray) -> bool:
        H = m.observation()
        y = np.asarray(m.z, dtype=np.float64) - H @ x
        S = H @ P @ H.T + R
        return float(y @ solve_spd(S, y)) > CHI2_GATE_999[len(y)]

    def _state_at(self, step: int) -> tuple[_History, list[_History]] | None:
        """The kept entry of ``step`` and the later ones (oldest first), or None if it fell out."""
        hist = list(self._hist)
        for i, h in enumerate(hist):
            if h.step == step:
                return h, hist[i + 1 :]
        return None

    # --- one step ------------------------------------------------------------------------------
    def step(self, measurements: list[Measurement], dt_s: float | None = None) -> KalmanStepInfo:
        """Predict (eq. 1), fuse the current measurements (eq. 2), the late ones (eqs. 3-6), adapt Q
        (eqs. 8-10)."""
        dt = self.dt_s if dt_s is None else float(dt_s)
        A = transition(dt)
        Q_model = process_noise(dt, self.accel_std_px_s2, self.size_std_px_s)
        Q = Q_model + (self.Q_adapt if self.adapt_process_noise else 0.0)
        x_prior, P_prior = kf_predict(self.x, self.P, F=A, Q=Q)
        self.k += 1
        info = _StepLog()

        current = [m for m in measurements if m.step is None or m.step >= self.k]
        late = [m for m in measurements if m.step is not None and m.step < self.k]
        if any(m.H is not None for m in late):
            raise ValueError("a late measurement must be a box (delay compensation extrapolates boxes)")
        if not self.compensate_delay:  # "simple" filter: a late measurement is taken as current
            for m in late:
                info.delays[m.source] = self.k - int(m.step or 0)
            current, late = current + late, []

        Q_star = self._fuse_current(current, x_prior, P_prior, A, info)
        Q_star += self._fuse_late(late, info)
        if self.adapt_process_noise:
            self._adapt_Q(Q_star)
        # sizes stay positive whatever the measurements did
        self.x[4] = max(self.x[4], 2.0)
        self.x[5] = max(self.x[5], 2.0)
        return KalmanStepInfo(tuple(info.fused), tuple(info.rejected), info.delays)

    def _fuse_current(
        self,
        current: list[Measurement],
        x_prior: np.ndarray,
        P_prior: np.ndarray,
        A: np.ndarray,
        info: _StepLog,
    ) -> np.ndarray:
        """Eq. 2: the augmented observation of every measurement of this step (gated ones that fail
        their test left out), ``H' = [H_1; H_2; ...]``, ``R' = diag(R_1, R_2, ...)``, one update from the
        prediction. Keeps the step's posterior and ``T = (I - K' H') A`` (eq. 5's factor) for the
        late measurements to come; returns the step's ``K eps eps^T K^T`` (eq. 9)."""
        zs, Rs, Hs, names = [], [], [], []
        for m in current:
            R = self._faded_R(m)
            if m.gate and self._gated(m, R, x_prior, P_prior):
                info.rejected.append(m.source)
                continue
            zs.append(np.asarray(m.z, dtype=np.float64))
            Rs.append(R)
            Hs.append(m.observation())
            names.append(m.source)
        Q_star = np.zeros((6, 6))
        if zs:
            Hp = np.vstack(Hs)
            Rp = np.zeros((len(Hp), len(Hp)))
            i = 0
            for R in Rs:
                Rp[i : i + len(R), i : i + len(R)] = R
                i += len(R)
            x_post, P_post, eps, K, _S = kf_update(x_prior, P_prior, np.concatenate(zs), Rp, Hp)
            T = (np.eye(6) - K @ Hp) @ A
            dq = K @ eps  # eq. 8: q_k = K eps
            Q_star += np.outer(dq, dq)  # eqs. 9-10
            info.fused += names
        else:
            x_post, P_post, T = x_prior, P_prior, A
        self.x, self.P = np.asarray(x_post, dtype=np.float64), np.asarray(P_post, dtype=np.float64)
        self._hist.append(_History(self.k, self.x.copy(), self.P.copy(), T))
        return Q_star

    def _fuse_late(self, late: list[Measurement], info: _StepLog) -> np.ndarray:
        """Eqs. 3-6 (Larsen et al. 1998): each measurement of an earlier step ``s`` fused now with the
        gain ``K = M P_s H^T (H P_s H^T + R)^-1``, ``M = T_k T_{k-1} ... T_{s+1}`` (eq. 5), and the
        innovation ``y_s - H x_s`` (the extrapolated measurement of eq. 4 minus ``H x_k``);
        ``P_k+ = P_k - K H P_s M^T`` (eq. 6). One whose step fell out of the history, that fails its
        gate, or that overlaps the previous late one is rejected. Returns their ``K eps eps^T K^T``."""
        Q_star = np.zeros((6, 6))
        for m in late:
            s = int(m.step or 0)
            found = self._state_at(s)
            if found is None:
                info.rejected.append(m.source)
                continue
            hs, later = found
            M = np.eye(6)
            for h in later:  # M = T_k T_{k-1} ... T_{s+1}
                M = h.T @ M
            R = self._faded_R(m)
            S = H_BOX @ hs.P @ H_BOX.T + R
            innovation = np.asarray(m.z, dtype=np.float64) - H_BOX @ hs.x  # = y_exp - H x_k (eq. 4)
            if m.gate and float(innovation @ solve_spd(S, innovation)) > CHI2_4DOF_999:
                info.rejected.append(m.source)
                continue
            if s < self._last_late_fused_step:  # overlaps the previous late measurement
                info.rejected.append(m.source)
                continue
            K = solve_spd(S, (M @ hs.P @ H_BOX.T).T).T  # eq. 6: M P_s H^T S^-1
            dq = K @ innovation
            self.x = self.x + dq
            self.P = self.P - K @ H_BOX @ hs.P @ M.T
            self.P = 0.5 * (self.P + self.P.T)
            self._last_late_fused_step = self.k
            Q_star += np.outer(dq, dq)
            info.fused.append(m.source)
            info.delays[m.source] = self.k - s
            self._hist[-1].x = self.x.copy()
            self._hist[-1].P = self.P.copy()
        return Q_star

    def _adapt_Q(self, Q_star: np.ndarray) -> None:
        """Eqs. 8-10: ``Q* = K eps eps^T K^T`` of the step's updates (eqs. 8-9, summed by the fusions)
        into ``Q_{k+1} = beta Q_k + (1 - beta) Q*`` (eq. 10; the model Q stays below it as a floor)."""
        self.Q_adapt = self.beta * self.Q_adapt + (1 - self.beta) * Q_star


def motion_measurement(
    source: str,
    before_xywh: np.ndarray,
    after_xywh: np.ndarray,
    prior_xywh: np.ndarray,
    dt_s: float,
    shift_var_px2_s2: float,
    size_R: np.ndarray,
    *,
    with_size: bool = True,
) -> Measurement:
    """A box's motion over one frame as a measurement of ``[vx, vy, w, h]`` (``H_MOTION``), gated.

    The velocity is the displacement of the box's centre over ``dt_s`` (variance ``shift_var``); the
    size is the predicted box's scaled by the box's own size change (``size_R``, 2x2). A tracker whose
    box drifts (its error a random walk, not white noise) is fused without pulling the filter onto
    its drift: the position comes from the absolute sources. ``with_size`` False: the velocity alone
    (``H_VELOCITY``), leaving the size to the other sources.
    """
    z0, z1, zp = xywh_to_cxcywh(before_xywh), xywh_to_cxcywh(after_xywh), xywh_to_cxcywh(prior_xywh)
    v = (z1[:2] - z0[:2]) / dt_s
    if not with_size:
        return Measurement(source, v, np.eye(2) * shift_var_px2_s2, gate=True, H=H_VELOCITY)
    z = np.concatenate([v, zp[2:] * z1[2:] / np.maximum(z0[2:], 1e-6)])
    R = np.zeros((4, 4))
    R[0, 0] = R[1, 1] = shift_var_px2_s2
    R[2:, 2:] = size_R
    return Measurement(source, z, R, gate=True, H=H_MOTION)


def size_measurement(source: str, wh_px: np.ndarray, std_px: float) -> Measurement:
    """A box's size alone as a measurement of ``[w, h]`` (``H_SIZE``), gated: what the object's distance
    tells (``depth_segmentation.image_size``) when its segment is not its outline."""
    return Measurement(
        source, np.asarray(wh_px, dtype=np.float64), np.eye(2) * std_px**2, gate=True, H=H_SIZE
    )


# --- measurement-noise models R* (eq. 7's "determined experimentally") -------------------------------
def box_R(box_xywh: np.ndarray, center_frac: float, size_frac: float, scale: float = 1.0) -> np.ndarray:
    """Diagonal R (4x4, px^2): standard deviations as fractions of the box's geometric-mean side."""
    b = np.asarray(box_xywh, dtype=np.float64)
    side = max(float(np.sqrt(max(b[2], 1.0) * max(b[3], 1.0))), 4.0)
    sc, ss = center_frac * side, size_frac * side
    return np.diag([sc**2, sc**2, ss**2, ss**2]) * scale


def siamese_noise_scale(
    speed_px_s: float, side_px: float, score: float, *, ref_speed_sides_s: float = 2.0
) -> float:
    """The Siamese tracker's confidence falls with the estimated image speed (in box sides a second)
    and with a low matching score."""
    v = speed_px_s / max(side_px, 1.0) / ref_speed_sides_s
    return (1.0 + v * v) / max(score, 0.05)


def verification_noise_scale(margin: float, scale: float, *, low: float = 0.25, high: float = 4.0) -> float:
    """The factor on the Siamese's R (its centre's or its size's) from its verification margin
    (``thor.verification_margins``: how much more the Siamese's centre, or size, looks like the object's
    templates than the filter's): ``exp(-margin / scale)``, within ``[low, high]``. A box that looks
    more like the object than the filter's own pulls harder, one that looks less pulls less."""
    if scale <= 0:
        return 1.0
    return float(np.clip(np.exp(-margin / scale), low, high))


def plausible_size_margin(
    d_size: float, box_xywh: np.ndarray, hint_xywh: np.ndarray, max_aspect_change: float
) -> float:
    """The Siamese's size margin, or at most 0 when its box's aspect (w/h) differs from the hint's by
    more than ``max_aspect_change`` either way: a held object does not turn from tall to flat between two
    Siamese frames, and a box that did has the hand in it, however much it looks like the templates."""
    a = float(box_xywh[2]) / max(float(box_xywh[3]), 1e-6)
    b = float(hint_xywh[2]) / max(float(hint_xywh[3]), 1e-6)
    change = max(a / max(b, 1e-6), b / max(a, 1e-6))
    return d_size if change <= max_aspect_change else min(d_size, 0.0)


def depth_noise_scale(
    distance_m: float, area_ratio: float = 1.0, *, ref_distance_m: float = 0.8, area_power: float = 4.0
) -> float:
    """Depth segmentation is good close up and degrades fast with distance: depth noise grows ~ z^2
    and the object covers ~ 1/z^2 pixels, so far away its segment is often the hand or the body. A
    segment whose area is ``area_ratio`` times the predicted box's (either way) is less likely the
    object alone: held in a hand, the object's segment takes in the fingers."""
    d = max(distance_m, 0.05) / ref_distance_m
    r = max(area_ratio, 1e-6)
    return (0.5 + d**3) * max(r, 1 / r) ** area_power


def flow_noise_scale(blur_var: float, *, sharp_var: float = 100.0) -> float:
    """Optical flow degrades with blur: a low variance of the Laplacian raises R."""
    return 1.0 + sharp_var / max(blur_var, 1.0)


def laplacian_variance(gray: np.ndarray) -> float:
    """The blur measure: variance of the Laplacian of a grey image (higher = sharper)."""
    return float(cv2.Laplacian(gray, cv2.CV_64F).var())


def centre_offset_sq(a_xywh: np.ndarray, b_xywh: np.ndarray) -> float:
    """Mean over x and y of the squared offset between the boxes' centres, in units of ``b``'s
    geometric-mean side."""
    b = np.asarray(b_xywh, np.float64)
    side = float(np.sqrt(max(b[2] * b[3], 1.0)))
    d = (centre(a_xywh) - centre(b)) / side
    return float(np.mean(d**2))


class FlowCheck:
    """The flow's R from its disagreement with the Siamese box of the same frame (``TrackerConfig.
    flow_check_rate``).

    The flow's box on a plain object drifts slowly (its features slide onto what is behind or beside
    the object), and as a measurement at every frame with a small R it outvotes the late Siamese box,
    so the filter follows it and eq. 7's and eqs. 8-10's adaptations, which judge each source by its
    innovation against the filter, see nothing wrong. Here the flow is judged against another source:
    each flow box is kept by its step, and when a confident Siamese box of step ``s`` arrives, the
    squared offset of their centres (fractions of the side) enters a running mean at ``rate``. What
    the Siamese's own noise does not explain is put on the flow: its R grows by
    ``max(1, (e2 - siamese_std^2) / flow_std^2)``.

    A Siamese box on the wrong thing (the hand in front, a look-alike) must not discount a flow that is
    right, so a disagreement counts only when a fused depth segment of steps ``s - 3`` to ``s + 3``
    overlaps the Siamese box by ``depth_iou``: two sources against the flow. An agreement that lowers
    the mean always counts. (With ``depth_iou`` 0 every disagreement counts.)
    """

    def __init__(
        self, rate: float, *, min_score: float = 0.9, depth_iou: float = 0.6, keep: int = 40
    ) -> None:
        self.rate = rate
        self.min_score = min_score
        self.depth_iou = depth_iou
        self.keep = keep
        self.e2 = 0.0
        self._flow: dict[int, np.ndarray] = {}
        self._segments: dict[int, np.ndarray] = {}

    def add_flow(self, step: int, box_xywh: np.ndarray) -> None:
        self._flow[step] = np.asarray(box_xywh, np.float64).copy()
        self._flow.pop(step - self.keep, None)

    def add_segment(self, step: int, box_xywh: np.ndarray) -> None:
        self._segments[step] = np.asarray(box_xywh, np.float64).copy()
        self._segments.pop(step - self.keep, None)

    def add_siamese(self, step: int, box_xywh: np.ndarray, score: float) -> None:
        """A Siamese result of ``step``: updates the running disagreement when it can."""
        if score < self.min_score or step not in self._flow:
            return
        e2 = centre_offset_sq(self._flow[step], box_xywh)
        confirmed = self.depth_iou <= 0 or any(
            iou_pair(self._segments[j], box_xywh) >= self.depth_iou
            for j in range(step - 3, step + 4)
            if j in self._segments
        )
        if confirmed or e2 < self.e2:
            self.e2 = (1 - self.rate) * self.e2 + self.rate * e2

    def scale(self, siamese_std: float, flow_std: float) -> float:
        """The factor on the flow's R now."""
        return max(1.0, (self.e2 - siamese_std**2) / flow_std**2)


class FlowMotionCheck:
    """The flow's motion noise from its disagreement with the Siamese's own displacement
    (``TrackerConfig.flow_check_rate``, with ``flow_measure`` ``motion``).

    Measuring only the motion, the flow's box is moved onto the filter's every frame, so
    :class:`FlowCheck` (the flow's box against the Siamese box) sees the filter's offset, not the flow's
    error. Its error is in the motion: on a real lift the features sit on the fingers and the cup's
    outline, and on a fast swing the lagging box leaves them on the background, which stands still.
    Each frame's flow displacement is kept by its step; when a confident Siamese box (score
    ``>= min_score``) of step ``s`` arrives after another of step ``s0``, the flow's summed displacement
    over ``s0 + 1 .. s`` is compared with the Siamese centre's displacement. The squared difference (the
    mean of x and y), less what two Siamese boxes' noise explains (``2 sigma_s^2``), over the ``n = s -
    s0`` frames, is the flow's displacement variance a frame, and enters a running mean at ``rate``;
    the flow's motion variance is at least that. A colour-only clip has no depth to side with the
    Siamese, so unlike :class:`FlowCheck` every confident result counts.
    """

    def __init__(self, rate: float, *, min_score: float = 0.9, keep: int = 40) -> None:
        self.rate = rate
        self.min_score = min_score
        self.keep = keep
        self.var_px2 = 0.0  # the flow's displacement variance a frame (px^2), running mean
        self._shift: dict[int, np.ndarray] = {}
        self._last: tuple[int, np.ndarray] | None = None

    def add_shift(self, step: int, before_xywh: np.ndarray, after_xywh: np.ndarray) -> None:
        self._shift[step] = centre(after_xywh) - centre(before_xywh)
        self._shift.pop(step - self.keep, None)

    def add_siamese(self, step: int, box_xywh: np.ndarray, score: float, siamese_std_px: float) -> None:
        """A Siamese result of ``step``: updates the variance when the flow measured every frame since
        the previous confident one."""
        if score < self.min_score:
            return
        c = centre(box_xywh)
        if self._last is not None and step > self._last[0]:
            s0, c0 = self._last
            steps = range(s0 + 1, step + 1)
            if all(j in self._shift for j in steps):
                d_flow = np.sum([self._shift[j] for j in steps], axis=0)
                e2 = float(np.mean((d_flow - (c - c0)) ** 2))
                var = max(0.0, e2 - 2 * siamese_std_px**2) / len(steps)
                self.var_px2 = (1 - self.rate) * self.var_px2 + self.rate * var
        self._last = (step, c)
