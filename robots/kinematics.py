"""Forward and inverse kinematics of one arm of a robot profile, through ``pytorch_kinematics``.

Why pytorch-kinematics (over ikpy, the other candidate in the dependency set): it builds a serial chain
straight from the URDF between any two links, computes batched FK and Jacobians, and its damped
least-squares ``PseudoInverseIK`` solves many targets and many restarts in one batched call, with joint
limits (projected steps) and position-only solving (orientation weight 0). The scenario generator
calls IK for thousands of frames, which the batch API (:meth:`ArmKinematics.ik_batch`) turns into a
few tensor calls. ikpy solves one target at a time with scipy and needs the whole link list spelled
out for a chain that does not start at the URDF root. pinocchio is out (it needs numpy >= 2).

Frames: ``fk`` returns ``T_base_ee``, "base" being the URDF root link (``urdf.base_link``: ``base_link``
of TALOS, ``base`` of ANYmal). The chain itself starts at the arm's first joint's parent link; joints
between the root and that link (TALOS torso) stay at the profile's ``reference_q``.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

import numpy as np
import torch

from robots.profiles import get_profile
from robots.types import RobotProfile, RobotProfileError

_PARSE_LOCK = threading.Lock()


@contextlib.contextmanager
def _quiet_urdf_parser() -> Iterator[None]:
    """pytorch_kinematics' URDF parser prints every tag it does not know (transmissions, gazebo) to stderr."""
    from pytorch_kinematics.urdf_parser_py.xml_reflection import core

    with _PARSE_LOCK:
        old = core.on_error
        core.on_error = lambda message: None
        try:
            yield
        finally:
            core.on_error = old


_TORCH_LOCK = threading.Lock()


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """Run torch on one thread meanwhile: the IK's tensors are tiny, and intra-op threads on a loaded
    machine made a batched solve ~30x slower (measured 2.5 vs 85 ms a target on 2 busy cores)."""
    with _TORCH_LOCK:
        old = torch.get_num_threads()
        if old != 1:
            torch.set_num_threads(1)
        try:
            yield
        finally:
            if old != 1:
                torch.set_num_threads(old)


def _rotation_error(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``R_a^T R_b`` for stacks of rotations ``(..., 3, 3)``."""
    tr = np.einsum("...ij,...ij->...", R_a, R_b)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


class ArmKinematics:
    """FK/IK of arm ``arm`` of ``profile`` (``"left"``/``"right"`` of TALOS, ``"arm"`` of ANYmal-Kinova).

    ``joint_names``, ``lower`` and ``upper`` follow the profile's arm joint order. Continuous joints get
    ``[-2 pi, 2 pi]`` for sampling restarts. Results always lie within the limits.
    """

    def __init__(self, profile: RobotProfile | str, arm: str, *, seed: int = 0) -> None:
        import pytorch_kinematics as pk

        from robots.urdf import T_base_link, load_urdf

        self.profile = get_profile(profile)
        if arm not in self.profile.arms:
            raise RobotProfileError(
                f"{self.profile.name} has no arm {arm!r}; valid: {', '.join(self.profile.arms)}"
            )
        self.arm = arm
        self.joint_names: tuple[str, ...] = tuple(self.profile.arms[arm])
        self.ee_link = self.profile.end_effectors[arm]
        urdf = load_urdf(self.profile, load_meshes=False)
        self.base_link: str = urdf.base_link
        self.root_link: str = urdf.joint_map[self.joint_names[0]].parent
        self.T_base_root = T_base_link(self.profile, self.root_link)
        with _quiet_urdf_parser():
            chain = pk.build_serial_chain_from_urdf(
                self.profile.urdf_path.read_bytes(), self.ee_link, self.root_link
            )
        self.chain = chain.to(dtype=torch.float64)
        chain_joints = tuple(self.chain.get_joint_parameter_names())
        if chain_joints != self.joint_names:
            raise RobotProfileError(
                f"{self.profile.name}: the joints between {self.root_link} and {self.ee_link} are {list(chain_joints)}, "
                f"but arm {arm!r} lists {list(self.joint_names)} (the arm must be one serial chain, base to tip)"
            )
        low, high = self.chain.get_joint_limits()
        self.lower = np.asarray(low, dtype=np.float64)
        self.upper = np.asarray(high, dtype=np.float64)
        finite = np.isfinite(self.lower) & np.isfinite(self.upper)
        self._sample_lower = np.where(finite, self.lower, -2 * np.pi)
        self._sample_upper = np.where(finite, self.upper, 2 * np.pi)
        # pytorch_kinematics reads limits from its chain for clamping
        self.chain.low = torch.as_tensor(self.lower)
        self.chain.high = torch.as_tensor(self.upper)
        self.home = np.clip(
            np.array([self.profile.home_q.get(j, 0.0) for j in self.joint_names]), self.lower, self.upper
        )
        self.max_velocity = np.array(
            [_velocity_limit(urdf.joint_map[j].limit) for j in self.joint_names], dtype=np.float64
        )
        """Joint speed limits (rad/s) from the URDF's ``<limit velocity>``; inf where it gives none."""
        self._rng = np.random.default_rng(seed)
        self._T_base_root_t = torch.as_tensor(self.T_base_root)
        self._T_root_base = np.linalg.inv(self.T_base_root)

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    # ---- forward kinematics ----------------------------------------------------------------------

    def fk_batch(self, q: np.ndarray) -> np.ndarray:
        """``(N, 4, 4)`` poses ``T_base_ee`` for joint vectors ``(N, dof)`` (radians / metres)."""
        Q = np.asarray(q, dtype=np.float64).reshape(-1, self.dof)
        with torch.no_grad(), _one_torch_thread():
            T = self.chain.forward_kinematics(torch.as_tensor(Q)).get_matrix()
            return (self._T_base_root_t @ T).numpy()

    def fk(self, q: np.ndarray) -> np.ndarray:
        """4x4 pose ``T_base_ee`` of the end-effector link for one joint vector ``(dof,)``."""
        return self.fk_batch(np.asarray(q).reshape(1, -1))[0]

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        Q = np.asarray(q, dtype=np.float64)
        return np.all((self.lower - tol <= Q) & (self.upper + tol >= Q), axis=-1)

    def random_q(self, n: int, rng: np.random.Generator | None = None, *, margin: float = 0.0) -> np.ndarray:
        """``(n, dof)`` joint vectors drawn uniformly within the limits, ``margin`` (a fraction of each
        joint's range) away from them."""
        r = rng or self._rng
        span = self._sample_upper - self._sample_lower
        return r.uniform(
            self._sample_lower + margin * span, self._sample_upper - margin * span, (n, self.dof)
        )

    # ---- inverse kinematics ----------------------------------------------------------------------

    def ik(
        self,
        target_position: np.ndarray,
        q0: np.ndarray | None = None,
        *,
        target_rotation: np.ndarray | None = None,
        tol_m: float = 1e-3,
        tol_rad: float = 1e-2,
        restarts: int = 6,
        max_iterations: int = 40,
    ) -> tuple[np.ndarray, float]:
        """Joint vector placing the end effector at ``target_position`` (3,) m in the base frame.

        Position only unless ``target_rotation`` (3x3, ``R_base_ee``) is given. The solve starts from
        ``q0`` (default: the home pose) plus ``restarts - 1`` random configurations and keeps, among the
        starts that reach the tolerance, the one closest to ``q0``. Returns ``(q, error_m)`` where
        ``error_m`` is the FK position error of ``q``; check it against ``tol_m`` (unreachable targets
        return the best effort).
        """
        q0_arr = None if q0 is None else np.asarray(q0, dtype=np.float64).reshape(1, -1)
        R = (
            None
            if target_rotation is None
            else np.asarray(target_rotation, dtype=np.float64).reshape(1, 3, 3)
        )
        Q, err = self.ik_batch(
            np.asarray(target_position, dtype=np.float64).reshape(1, 3),
            q0_arr,
            target_rotations=R,
            tol_m=tol_m,
            tol_rad=tol_rad,
            restarts=restarts,
            max_iterations=max_iterations,
        )
        return Q[0], float(err[0])

    def ik_batch(
        self,
        target_positions: np.ndarray,
        q0: np.ndarray | None = None,
        *,
        target_rotations: np.ndarray | None = None,
        tol_m: float = 1e-3,
        tol_rad: float = 1e-2,
        restarts: int = 6,
        max_iterations: int = 40,
    ) -> tuple[np.ndarray, np.ndarray]:
        """IK for ``N`` targets at once: positions ``(N, 3)``, optional rotations ``(N, 3, 3)``.

        ``q0`` is ``(dof,)`` for all or ``(N, dof)`` per target (for example the previous frame's
        solution, which keeps a trajectory smooth). Returns ``(Q (N, dof), error_m (N,))``.
        """

        P = np.asarray(target_positions, dtype=np.float64).reshape(-1, 3)
        N = len(P)
        if q0 is None:
            Q0 = np.tile(self.home, (N, 1))
        else:
            Q0 = np.asarray(q0, dtype=np.float64)
            Q0 = np.tile(Q0.reshape(1, -1), (N, 1)) if Q0.size == self.dof else Q0.reshape(N, self.dof)
        if not np.all(np.isfinite(P)) or not np.all(np.isfinite(Q0)):
            raise RobotProfileError("IK targets and q0 must be finite")
        Q0 = np.clip(Q0, self.lower, self.upper)
        use_rot = target_rotations is not None
        T_base_target = np.tile(np.eye(4), (N, 1, 1))
        T_base_target[:, :3, 3] = P
        if use_rot:
            T_base_target[:, :3, :3] = np.asarray(target_rotations, dtype=np.float64).reshape(N, 3, 3)

        # Stages, each only for the targets the previous ones missed: from q0 alone (a warm start
        # converges in a few steps and stays on the same branch), then q0 plus random restarts, then
        # a more patient run with more restarts. Unreachable targets pay for all three (batched).
        stages = (
            (1, max_iterations, "any", True),
            (max(1, int(restarts)), max_iterations, "all", False),
            (max(8, 2 * int(restarts)), 2 * max_iterations, None, False),
        )
        best_q = Q0.copy()
        best_err = np.full(N, np.inf)
        best_ok = np.zeros(N, dtype=bool)
        # Without a caller's q0 the home pose is no warm start: go straight to the restarts.
        for M, iters, early, stop_converged in stages[1:] if q0 is None else stages:
            todo = np.nonzero(~best_ok)[0]
            if len(todo) == 0:
                break
            q, e, ok = self._solve_round(
                P[todo],
                Q0[todo],
                T_base_target[todo],
                use_rot,
                tol_m,
                tol_rad,
                M,
                iters,
                early,
                stop_converged,
            )
            better = ok | (e < best_err[todo])
            sel = todo[better]
            best_q[sel], best_err[sel], best_ok[sel] = q[better], e[better], ok[better]
        return best_q, best_err

    def follow(
        self,
        target_positions: np.ndarray,
        q0: np.ndarray,
        dt_s: float,
        *,
        target_rotations: np.ndarray | None = None,
        tol_m: float = 1e-3,
        tol_rad: float = 1e-2,
        max_iterations: int = 20,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The joint trajectory of an arm that follows ``N`` targets, one every ``dt_s`` seconds, from ``q0``.

        Each frame solves IK from the previous frame's joints only (no random restarts: the arm stays on
        its branch and, where a target is out of reach, goes to the nearest pose it can), then moves at
        most ``max_velocity * dt_s`` per joint towards that solution, as a velocity-limited joint
        controller would. A per-frame IK (:meth:`ik_batch`) instead can land on another branch from one
        frame to the next: a camera on the wrist then turns by tens of degrees in 1/30 s. Returns
        ``(Q (N, dof), error_m (N,))``, the FK position error of each frame's joints.
        """
        P = np.asarray(target_positions, dtype=np.float64).reshape(-1, 3)
        N = len(P)
        use_rot = target_rotations is not None
        T = np.tile(np.eye(4), (N, 1, 1))
        T[:, :3, 3] = P
        if use_rot:
            T[:, :3, :3] = np.asarray(target_rotations, dtype=np.float64).reshape(N, 3, 3)
        step = self.max_velocity * float(dt_s)
        q = np.clip(np.asarray(q0, dtype=np.float64).reshape(self.dof), self.lower, self.upper)
        Q = np.empty((N, self.dof))
        for k in range(N):
            sol, _, _ = self._solve_round(
                P[k : k + 1], q[None], T[k : k + 1], use_rot, tol_m, tol_rad, 1, max_iterations, None, True
            )
            q = np.clip(q + np.clip(sol[0] - q, -step, step), self.lower, self.upper)
            Q[k] = q
        err = np.linalg.norm(self.fk_batch(Q)[:, :3, 3] - P, axis=1)
        return Q, err

    def _solve_round(
        self,
        P: np.ndarray,
        Q0: np.ndarray,
        T_base_target: np.ndarray,
        use_rot: bool,
        tol_m: float,
        tol_rad: float,
        M: int,
        max_iterations: int,
        early_stopping: str | None,
        stop_converged: bool,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One batched solve with ``M`` starts per target (``Q0`` first): best q, its error, whether it met the tolerances."""
        import pytorch_kinematics as pk

        N = len(P)
        starts = np.empty((N, M, self.dof))
        starts[:, 0] = Q0
        if M > 1:
            starts[:, 1:] = self.random_q(N * (M - 1)).reshape(N, M - 1, self.dof)
        solver = pk.PseudoInverseIK(
            self.chain,
            retry_configs=torch.as_tensor(starts.reshape(N * M, self.dof)),
            joint_limits=torch.as_tensor(np.stack([self._sample_lower, self._sample_upper], axis=1)),
            max_iterations=max_iterations,
            pos_tolerance=tol_m * 0.1,  # converge well inside the caller's tolerance
            rot_tolerance=tol_rad * 0.1 if use_rot else 1e9,
            orientation_weight=1.0 if use_rot else 0.0,
            early_stopping_any_converged=stop_converged,
            early_stopping_no_improvement=early_stopping,
            clamp_to_limits=True,
            enforce_joint_limits=False,  # clamping each step already keeps q inside
        )
        # retry_configs of shape (N * M, dof) hold M starts per target
        solver.num_retries = M
        with torch.no_grad(), _one_torch_thread():
            sol = solver.solve(pk.Transform3d(matrix=torch.as_tensor(self._T_root_base @ T_base_target)))
        cand = np.clip(sol.solutions.numpy().reshape(N, M, self.dof), self.lower, self.upper)
        T = self.fk_batch(cand.reshape(-1, self.dof)).reshape(N, M, 4, 4)
        pos_err = np.linalg.norm(T[..., :3, 3] - P[:, None, :], axis=-1)
        if use_rot:
            rot_err = _rotation_error(T[..., :3, :3], T_base_target[:, None, :3, :3])
            ok = (pos_err <= tol_m) & (rot_err <= tol_rad)
            score_bad = pos_err + 0.1 * rot_err  # 1 cm ~ 0.1 rad, for ranking failures only
        else:
            ok = pos_err <= tol_m
            score_bad = pos_err
        dist = np.linalg.norm(cand - Q0[:, None, :], axis=-1)
        # starts that met the tolerances rank by closeness to q0, the rest after them by error
        rank = np.where(ok, dist, 1e6 + score_bad)
        best = np.argmin(rank, axis=1)
        idx = np.arange(N)
        return cand[idx, best], pos_err[idx, best], ok[idx, best]


def _velocity_limit(limit: object) -> float:
    v = getattr(limit, "velocity", None)
    return float(v) if v is not None and v > 0 else float("inf")
