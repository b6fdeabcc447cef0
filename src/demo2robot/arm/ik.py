"""Inverse kinematics over whole TCP trajectories (mink), and retiming to velocity limits.

:func:`solve_trajectory` follows a TCP trajectory continuously: each pose is solved by
differential IK (mink's quadratic programs on the MuJoCo model) starting from the previous
pose's joints. The tasks are a frame task on the TCP site and a low-weight posture task towards
the arm's rest posture (:attr:`~demo2robot.arm.model.Robot.rest`), which resolves the
redundancy of a 7-DoF arm; the constraints are the joint position limits (mink's
``ConfigurationLimit``) and the joint velocity limits over the step between two stamps
(``VelocityLimit`` with the trajectory's own time step), so that one IK iteration never moves a
joint farther than the limit allows between the two stamps.

A step that needs a joint faster than its limit is not clipped (clipping would leave the TCP
behind its path): the IK reaches the pose in further iterations and the result reports, per
step, the time scaling the step needs (:func:`time_scaling`); :func:`retime` stretches the
stamps so that no step exceeds the limits.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import mink
import numpy as np
from numpy.typing import ArrayLike, NDArray

from demo2robot.arm.model import Robot
from demo2robot.errors import InputError
from demo2robot.se3 import SE3

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


class Unreachable(InputError):
    """A TCP pose the arm cannot reach within tolerance.

    Attributes
    ----------
    stamp : float
        The pose's timestamp, s.
    index : int
        The pose's row in the trajectory.
    distance : float
        Position error left at the best joints found, m.
    angle_deg : float
        Orientation error left, degrees.
    """

    def __init__(
        self,
        stamp: float,
        index: int,
        distance: float,
        angle_deg: float,
        source: str | None = None,
        angle_tolerance_deg: float = 1.0,
    ):
        self.stamp = float(stamp)
        self.index = int(index)
        self.distance = float(distance)
        self.angle_deg = float(angle_deg)
        left = f"{100 * self.distance:.1f} cm"
        if self.angle_deg > angle_tolerance_deg:
            left += f" and {self.angle_deg:.1f} degrees"
        super().__init__(f"pose at t = {self.stamp!r} s is out of reach: {left} left", source)


@dataclass(frozen=True)
class IKOptions:
    """Options of :func:`solve_trajectory`.

    Attributes
    ----------
    position_tolerance : float
        A pose is reached when the TCP is this close to it, m (default 2 mm).
    orientation_tolerance_deg : float
        ... and its orientation within this angle, degrees (default 1).
    refine : float
        Iterations go on until the errors are below this fraction of the tolerances (or the
        iteration cap), so that small errors do not accumulate along a trajectory.
    max_iterations : int
        Iteration cap per pose with the velocity limits of the trajectory's own step.
    extra_iterations : int
        Further iterations for a pose not reached within ``max_iterations`` (a step faster
        than the velocity limits allow, or a long way), and the cap for the first pose, each
        moving a joint at most ``velocity_limit * free_dt``.
    free_dt : float
        The time step (s) the velocity limits are applied with for the first pose and for the
        extra iterations: a trust region that keeps each step small.
    restarts : int
        If the first pose is not reached from the rest posture, it is tried again from this
        many random joint vectors inside the limits (drawn with ``seed``).
    seed : int
        Seed of those random starts.
    position_cost : float
        Weight of the TCP's position error (per metre).
    orientation_cost : float
        Weight of its orientation error (per radian).
    posture_cost : float
        Weight of the posture task towards the rest posture (per radian); small, so that it
        only resolves the redundancy.
    posture_gain : float
        Fraction of the way to the rest posture the posture task asks for per iteration
        (in the frame task's null space its weight does not matter, its gain does: a gain of
        1 swings the arm's redundancy in one step and makes the iterations cycle).
    lm_damping : float
        Levenberg-Marquardt damping of the frame task (robustness near singularities and
        out of reach).
    limit_gain : float
        Gain of mink's ``ConfigurationLimit`` (how fast a joint may approach its limit, 0..1].
    solver : str
        The ``qpsolvers`` QP solver (``daqp`` comes with mink).
    raise_unreachable : bool
        Raise :class:`Unreachable` for the first pose not reached; if False, return the best
        joints found and mark the pose in :attr:`IKResult.converged`.
    """

    position_tolerance: float = 0.002
    orientation_tolerance_deg: float = 1.0
    refine: float = 0.1
    max_iterations: int = 20
    extra_iterations: int = 300
    free_dt: float = 0.05
    restarts: int = 8
    seed: int = 0
    position_cost: float = 1.0
    orientation_cost: float = 1.0
    posture_cost: float = 1e-3
    posture_gain: float = 0.1
    lm_damping: float = 1e-3
    limit_gain: float = 0.95
    solver: str = "daqp"
    raise_unreachable: bool = True

    def __post_init__(self) -> None:
        for key in ("position_tolerance", "orientation_tolerance_deg", "free_dt", "refine"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be positive, got {value}")
        if self.max_iterations < 1 or self.extra_iterations < 0 or self.restarts < 0:
            raise ValueError("max_iterations must be >= 1, extra_iterations and restarts >= 0")


@dataclass(frozen=True)
class IKResult:
    """What :func:`solve_trajectory` found, as plain arrays.

    Attributes
    ----------
    joints : ndarray, shape (m, n)
        Joint vectors, columns in :attr:`Robot.joint_names` order, rad (m).
    position_error : ndarray, shape (m,)
        Distance from each pose's TCP (FK of ``joints``) to its target, m.
    orientation_error_deg : ndarray, shape (m,)
        Angle between them, degrees.
    converged : ndarray of bool, shape (m,)
        Whether each pose is within tolerance.
    iterations : ndarray of int, shape (m,)
        IK iterations spent on each pose.
    seconds : ndarray, shape (m,)
        Wall-clock time spent on each pose, s.
    time_scaling : ndarray, shape (m - 1,)
        Per step, the factor by which it must be slowed for no joint to exceed its velocity
        limit (:func:`time_scaling`); values above 1 need :func:`retime`.
    """

    joints: FloatArray
    position_error: FloatArray
    orientation_error_deg: FloatArray
    converged: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    seconds: FloatArray
    time_scaling: FloatArray


def _check_stamps(timestamps: ArrayLike, m: int | None = None) -> FloatArray:
    t = np.asarray(timestamps, dtype=np.float64)
    if t.ndim != 1 or (m is not None and len(t) != m):
        want = "(m,)" if m is None else f"({m},)"
        raise ValueError(f"timestamps must have shape {want}, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("timestamps must be finite")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(f"timestamps must increase strictly (row {k + 1}: {t[k + 1]!r})")
    return t


def _check_joints(joints: ArrayLike, m: int, velocity_limits: ArrayLike) -> tuple[FloatArray, ...]:
    q = np.asarray(joints, dtype=np.float64)
    v = np.asarray(velocity_limits, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] != m:
        raise ValueError(f"joints must have shape ({m}, n), got {q.shape}")
    if v.shape != (q.shape[1],) or not np.all(v > 0):
        raise ValueError(f"velocity_limits must be ({q.shape[1]},) positive values, got {v}")
    return q, v


def time_scaling(
    timestamps: ArrayLike, joints: ArrayLike, velocity_limits: ArrayLike
) -> FloatArray:
    """How much each step of a joint trajectory must be slowed to respect velocity limits.

    Parameters
    ----------
    timestamps : array-like, shape (m,)
        Strictly increasing, s.
    joints : array-like, shape (m, n)
    velocity_limits : array-like, shape (n,)
        Positive, rad/s (m/s).

    Returns
    -------
    ndarray, shape (m - 1,)
        ``max_j |q[k+1, j] - q[k, j]| / (v_max[j] (t[k+1] - t[k]))``: at most 1 where the
        step keeps every joint within its limit.
    """
    t = _check_stamps(timestamps)
    q, v = _check_joints(joints, len(t), velocity_limits)
    if len(t) < 2:
        return np.zeros(0)
    speed = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    return np.max(speed / v, axis=1)


def retime(
    timestamps: ArrayLike, joints: ArrayLike, velocity_limits: ArrayLike
) -> tuple[FloatArray, float]:
    """Stretch a joint trajectory's stamps where a step would exceed the velocity limits.

    Each step ``k`` lasts ``max(dt_k, max_j |dq_kj| / v_max_j)``: steps within the limits keep
    their duration, faster ones are slowed just enough. The first stamp stays.

    Parameters
    ----------
    timestamps : array-like, shape (m,)
    joints : array-like, shape (m, n)
    velocity_limits : array-like, shape (n,)

    Returns
    -------
    stamps : ndarray, shape (m,)
        The new stamps.
    factor : float
        The overall slow-down, new duration over old (1.0 if nothing changed or m < 2).
    """
    t = _check_stamps(timestamps)
    q, v = _check_joints(joints, len(t), velocity_limits)
    if len(t) < 2:
        return t.copy(), 1.0
    dt = np.diff(t)
    needed = np.max(np.abs(np.diff(q, axis=0)) / v, axis=1)
    new_dt = np.maximum(dt, needed)
    stamps = np.concatenate([t[:1], t[0] + np.cumsum(new_dt)])
    factor = float(np.sum(new_dt) / np.sum(dt))
    if factor > 1.0:
        slowed = int(np.count_nonzero(needed > dt))
        log.info("retime: %d of %d steps slowed, %.3gx overall", slowed, len(dt), factor)
    return stamps, factor


class _Solver:
    """mink's tasks and limits on one model, reused for every pose."""

    def __init__(self, robot: Robot, options: IKOptions) -> None:
        self.robot = robot
        self.options = options
        model = robot.model
        self.configuration = mink.Configuration(model)
        self.frame = mink.FrameTask(
            robot.tcp_site,
            "site",
            position_cost=options.position_cost,
            orientation_cost=options.orientation_cost,
            lm_damping=options.lm_damping,
        )
        cost = np.zeros(model.nv)
        cost[robot.dof_indices] = options.posture_cost
        self.posture = mink.PostureTask(model, cost=cost, gain=options.posture_gain)
        self.posture.set_target(robot.qpos(robot.rest))
        self.tasks = [self.frame, self.posture]
        self.config_limit = mink.ConfigurationLimit(model, gain=options.limit_gain)
        velocities = dict(zip(robot.joint_names, robot.velocity_limits.tolist(), strict=True))
        self.velocity_limit = mink.VelocityLimit(model, velocities)
        self.limits = [self.config_limit, self.velocity_limit]
        self.pos_goal = options.position_tolerance * options.refine
        self.ang_goal = math.radians(options.orientation_tolerance_deg) * options.refine

    def errors(self, T_base_tcp: SE3) -> tuple[float, float]:
        """Position (m) and angle (rad) between the current TCP and the target."""
        data = self.configuration.data
        i = self.robot.model.site(self.robot.tcp_site).id
        p = np.asarray(data.site_xpos[i])
        R = np.asarray(data.site_xmat[i]).reshape(3, 3)
        dp = float(np.linalg.norm(p - T_base_tcp.translation[0]))
        cos = (np.trace(R.T @ T_base_tcp.rotation[0]) - 1.0) / 2.0
        return dp, float(math.acos(min(1.0, max(-1.0, cos))))

    def iterate(self, T_base_tcp: SE3, dt: float, cap: int) -> tuple[int, float, float]:
        """Up to ``cap`` IK iterations towards the target (set beforehand); returns the count
        and the errors left."""
        dp, da = self.errors(T_base_tcp)
        k = 0
        while k < cap and (dp > self.pos_goal or da > self.ang_goal):
            velocity = mink.solve_ik(
                self.configuration,
                self.tasks,
                dt,
                self.options.solver,
                limits=self.limits,
            )
            self.configuration.integrate_inplace(velocity, dt)
            dp, da = self.errors(T_base_tcp)
            k += 1
        return k, dp, da

    def set_target(self, T_base_tcp: SE3) -> None:
        self.frame.set_target(
            mink.SE3.from_rotation_and_translation(
                mink.SO3.from_matrix(T_base_tcp.rotation[0]), T_base_tcp.translation[0]
            )
        )

    def start(self, q: FloatArray) -> None:
        self.configuration.update(self.robot.qpos(q))

    @property
    def q(self) -> FloatArray:
        return np.array(self.configuration.q[self.robot.qpos_indices], dtype=np.float64)


def solve_trajectory(
    robot: Robot,
    timestamps: ArrayLike,
    T_world_tcp: SE3,
    options: IKOptions | None = None,
    *,
    start: ArrayLike | None = None,
    source: str | None = None,
) -> IKResult:
    """Joint trajectory that moves the TCP along a trajectory, continuously.

    Parameters
    ----------
    robot : Robot
    timestamps : array-like, shape (m,)
        Strictly increasing, s.
    T_world_tcp : SE3, length m
        TCP targets in the world frame.
    options : IKOptions, optional
    start : array-like, shape (n,), optional
        Joints to start the first pose from (default: the robot's rest posture, then the
        random restarts of ``options``).
    source : str, optional
        Named in an :class:`Unreachable` error (e.g. the trajectory's file).

    Returns
    -------
    IKResult

    Raises
    ------
    Unreachable
        For the first pose not within tolerance (unless ``options.raise_unreachable`` is
        False).
    """
    opts = options if options is not None else IKOptions()
    t = _check_stamps(timestamps)
    m = len(t)
    if len(T_world_tcp) != m:
        raise ValueError(f"{m} stamps but {len(T_world_tcp)} poses")
    targets = robot.base_pose.inv() @ T_world_tcp  # T_base_tcp
    solver = _Solver(robot, opts)
    n = robot.n_joints
    joints = np.empty((m, n))
    pos_err = np.empty(m)
    ang_err = np.empty(m)
    iterations = np.zeros(m, dtype=np.int64)
    seconds = np.empty(m)
    pos_tol = opts.position_tolerance
    ang_tol = math.radians(opts.orientation_tolerance_deg)
    rng = np.random.default_rng(opts.seed)
    lo, hi = robot.position_limits.T
    for k in range(m):
        tick = time.perf_counter()
        target = targets[k]
        solver.set_target(target)
        if k == 0:
            starts = [robot.rest if start is None else np.asarray(start, dtype=np.float64)]
            best: tuple[float, float, FloatArray] | None = None
            used = 0
            for attempt in range(opts.restarts + 1):
                if attempt > 0:
                    starts.append(rng.uniform(lo, hi))
                solver.start(np.clip(starts[attempt], lo, hi))
                its, dp, da = solver.iterate(target, opts.free_dt, opts.extra_iterations)
                used += its
                score = dp / pos_tol + da / ang_tol
                if best is None or score < best[0] / pos_tol + best[1] / ang_tol:
                    best = (dp, da, solver.q)
                if dp <= pos_tol and da <= ang_tol:
                    break
                log.debug("first pose not reached from start %d (%.4f m left)", attempt, dp)
            assert best is not None
            if not (best[0] <= pos_tol and best[1] <= ang_tol):
                solver.start(best[2])
            dp, da = best[0], best[1]
            its = used
        else:
            dt = float(t[k] - t[k - 1])
            its, dp, da = solver.iterate(target, dt, opts.max_iterations)
            if dp > pos_tol or da > ang_tol:
                more, dp, da = solver.iterate(target, opts.free_dt, opts.extra_iterations)
                its += more
        joints[k] = solver.q
        pos_err[k], ang_err[k] = dp, math.degrees(da)
        iterations[k] = its
        seconds[k] = time.perf_counter() - tick
        log.debug(
            "IK pose %d (t = %r s): %d iterations, %.2f ms, %.2f mm, %.3f deg",
            k,
            float(t[k]),
            its,
            1e3 * seconds[k],
            1e3 * dp,
            math.degrees(da),
        )
        if opts.raise_unreachable and (dp > pos_tol or da > ang_tol):
            raise Unreachable(
                float(t[k]), k, dp, math.degrees(da), source, opts.orientation_tolerance_deg
            )
    converged = (pos_err <= pos_tol) & (ang_err <= opts.orientation_tolerance_deg)
    scaling = time_scaling(t, joints, robot.velocity_limits)
    log.info(
        "IK of %d poses: %.2f ms per pose (max %.2f ms), %.1f iterations per pose, "
        "largest error %.2f mm / %.3f deg",
        m,
        1e3 * float(np.mean(seconds)),
        1e3 * float(np.max(seconds)),
        float(np.mean(iterations)),
        1e3 * float(np.max(pos_err)),
        float(np.max(ang_err)),
    )
    if len(scaling) and float(np.max(scaling)) > 1.0:
        k = int(np.argmax(scaling))
        log.warning(
            "%d of %d steps exceed the joint velocity limits, at most %.3gx (t = %r s): "
            "retime the trajectory",
            int(np.count_nonzero(scaling > 1.0)),
            len(scaling),
            float(scaling[k]),
            float(t[k + 1]),
        )
    return IKResult(
        joints=joints,
        position_error=pos_err,
        orientation_error_deg=ang_err,
        converged=converged,
        iterations=iterations,
        seconds=seconds,
        time_scaling=scaling,
    )


@dataclass(frozen=True)
class JointTrajectory:
    """A TCP trajectory as the arm's joints, slowed where a joint would be too fast.

    Attributes
    ----------
    timestamps : ndarray, shape (m,)
        The stamps after :func:`retime`, s.
    joints : ndarray, shape (m, n)
        Columns in :attr:`Robot.joint_names` order, rad (m).
    slowdown : float
        New duration over the old one (1.0 where nothing was slowed).
    ik : IKResult
        The IK's own figures: errors, iterations and times per pose.
    """

    timestamps: FloatArray
    joints: FloatArray
    slowdown: float
    ik: IKResult


def joint_trajectory(
    robot: Robot,
    timestamps: ArrayLike,
    T_world_tcp: SE3,
    options: IKOptions | None = None,
    *,
    source: str | None = None,
) -> JointTrajectory:
    """:func:`solve_trajectory`, then :func:`retime` to the robot's velocity limits.

    Raises
    ------
    Unreachable
        For the first pose not within tolerance.
    """
    ik = solve_trajectory(robot, timestamps, T_world_tcp, options, source=source)
    stamps, factor = retime(timestamps, ik.joints, robot.velocity_limits)
    log.info(
        "IK: %d poses, %.2f ms per pose, largest TCP error %.2f mm and %.2f deg",
        len(stamps),
        1e3 * float(np.mean(ik.seconds)),
        1e3 * float(ik.position_error.max()),
        float(ik.orientation_error_deg.max()),
    )
    return JointTrajectory(stamps, ik.joints, factor, ik)
