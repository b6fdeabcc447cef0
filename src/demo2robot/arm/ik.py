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

Continuous tracking depends on where it starts: from one configuration a joint may run into
its limit halfway (the wrist turned the wrong way round at the start), from another the same
path is followed to its end. A trajectory not followed from the rest posture is tracked again
from random starts; a pose is out of reach only when no start reaches it.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import mink
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from demo2robot.arm.model import Robot
from demo2robot.errors import InputError
from demo2robot.se3 import SE3

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: a joint this close to a position limit (rad or m) is named as at it in :class:`Unreachable`
LIMIT_MARGIN = 1e-3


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
    at_limits : tuple of str
        The joints at a position limit there.
    alone : bool
        Whether the pose by itself is in reach (from some start): then it is the path to it
        that no start of the arm follows within the joint limits, and another placement of
        the base may.
    """

    def __init__(
        self,
        stamp: float,
        index: int,
        distance: float,
        angle_deg: float,
        source: str | None = None,
        angle_tolerance_deg: float = 1.0,
        *,
        at_limits: tuple[str, ...] = (),
        alone: bool = False,
    ):
        self.stamp = float(stamp)
        self.index = int(index)
        self.distance = float(distance)
        self.angle_deg = float(angle_deg)
        self.at_limits = tuple(at_limits)
        self.alone = bool(alone)
        left = f"{100 * self.distance:.1f} cm"
        if self.angle_deg > angle_tolerance_deg:
            left += f" and {self.angle_deg:.1f} degrees"
        where = "out of reach"
        if self.alone:
            where = "out of reach along the motion (in reach by itself; move the robot's base)"
        limits = ""
        if len(self.at_limits) == 1:
            limits = f", {self.at_limits[0]} at its limit"
        elif self.at_limits:
            limits = f", {' and '.join(self.at_limits)} at their limits"
        super().__init__(f"pose at t = {self.stamp!r} s is {where}: {left} left{limits}", source)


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
        moving a joint at most ``max_step``.
    max_step : float
        The trust region of those iterations: no joint moves farther in one, rad (m); the
        same for every arm, whatever its velocity limits.
    first_pose_starts : int
        Starts tried for the first pose (the rest posture, then random joint vectors inside
        the limits) before it is out of reach; each costs one pose's iterations.
    restarts : int
        If a pose after the first is not reached, the whole trajectory is tracked again up
        to this many times, each from a start found from a random joint vector (see
        :func:`solve_trajectory`).
    seed : int
        Seed of the random starts.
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
    explain : bool
        Before raising, solve the pose by itself (up to ``first_pose_starts`` starts) to say
        whether it is in reach alone (:attr:`Unreachable.alone`); a batch that only counts
        unreachable motions can skip that cost.
    self_clearance : float or None
        Keep the arm's own collision geoms (its links and the gripper, :func:`self_pairs`)
        at least this far apart, m (mink's ``CollisionAvoidanceLimit``), so that a path is
        not followed by folding a link onto the base; None leaves self-collision unchecked.
    """

    position_tolerance: float = 0.002
    orientation_tolerance_deg: float = 1.0
    refine: float = 0.1
    max_iterations: int = 20
    extra_iterations: int = 300
    max_step: float = 0.05
    first_pose_starts: int = 32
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
    explain: bool = True
    self_clearance: float | None = 0.01

    def __post_init__(self) -> None:
        for key in ("position_tolerance", "orientation_tolerance_deg", "max_step", "refine"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be positive, got {value}")
        if self.max_iterations < 1 or self.first_pose_starts < 1:
            raise ValueError("max_iterations and first_pose_starts must be >= 1")
        if self.extra_iterations < 0 or self.restarts < 0:
            raise ValueError("extra_iterations and restarts must be >= 0")
        if self.self_clearance is not None and not (
            math.isfinite(self.self_clearance) and self.self_clearance >= 0
        ):
            raise ValueError(f"self_clearance must be >= 0 or None, got {self.self_clearance}")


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
    starts : int
        How many starts the trajectory was tracked from (1 unless the rest posture's run
        failed).
    total_seconds : float
        Wall-clock time of the whole solve, every start included, s.
    """

    joints: FloatArray
    position_error: FloatArray
    orientation_error_deg: FloatArray
    converged: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    seconds: FloatArray
    time_scaling: FloatArray
    starts: int
    total_seconds: float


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


def self_pairs(robot: Robot, clearance: float = 0.0) -> list[tuple[int, int]]:
    """The pairs of a robot's geoms that may collide with each other: on bodies that are not
    welded together, not parent and child, not excluded by the model's ``<contact>`` (the
    panda excludes links one and two apart), whose contype and conaffinity meet, and that are
    farther apart than ``clearance`` at the rest posture (closer ones touch by the model's
    design, as a URDF's overlapping link capsules do). Sorted geom ids."""
    model = robot.model
    excluded = {(sig >> 16, sig & 0xFFFF) for sig in model.exclude_signature.tolist()}
    weld = model.body_weldid
    collides = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
    pairs = []
    for i, a in enumerate(collides):
        for b in collides[i + 1 :]:
            ba, bb = int(model.geom_bodyid[a]), int(model.geom_bodyid[b])
            if (
                weld[ba] == weld[bb]
                or model.body_parentid[ba] == bb
                or model.body_parentid[bb] == ba
            ):
                continue
            if (ba, bb) in excluded or (bb, ba) in excluded:
                continue
            meet = (model.geom_contype[a] & model.geom_conaffinity[b]) or (
                model.geom_contype[b] & model.geom_conaffinity[a]
            )
            if meet:
                pairs.append((a, b))
    data = mujoco.MjData(model)
    data.qpos[:] = robot.qpos(robot.rest)
    mujoco.mj_kinematics(model, data)
    unused = np.zeros(6)
    reach = clearance + 0.01
    return [
        (a, b)
        for a, b in pairs
        if mujoco.mj_geomDistance(model, data, a, b, reach, unused) > clearance
    ]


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
        # tracking: a step between two stamps keeps the velocity limits (applied with the
        # step's own dt); free: iterations of unit dt, each joint moving at most max_step
        self.tracking: list[mink.Limit] = [
            self.config_limit,
            mink.VelocityLimit(model, velocities),
        ]
        steps = dict.fromkeys(robot.joint_names, options.max_step)
        self.free: list[mink.Limit] = [self.config_limit, mink.VelocityLimit(model, steps)]
        clearance = options.self_clearance
        pairs = self_pairs(robot, clearance) if clearance is not None else []
        if clearance is not None and pairs:
            avoid = mink.CollisionAvoidanceLimit(
                model,
                [([a], [b]) for a, b in pairs],
                minimum_distance_from_collisions=clearance,
                collision_detection_distance=clearance + 0.05,
            )
            self.tracking.append(avoid)
            self.free.append(avoid)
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

    def iterate(self, T_base_tcp: SE3, dt: float | None, cap: int) -> tuple[int, float, float]:
        """Up to ``cap`` IK iterations towards the target (set beforehand), each within the
        velocity limits over ``dt`` or, for ``dt`` None, within ``max_step``; returns the
        count and the errors left."""
        limits = self.free if dt is None else self.tracking
        dt = 1.0 if dt is None else dt
        dp, da = self.errors(T_base_tcp)
        k = 0
        while k < cap and (dp > self.pos_goal or da > self.ang_goal):
            velocity = mink.solve_ik(
                self.configuration,
                self.tasks,
                dt,
                self.options.solver,
                limits=limits,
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


@dataclass
class _Run:
    """One tracking of a trajectory from one start; poses from ``failed`` on are unsolved."""

    start: FloatArray
    joints: FloatArray
    position_error: FloatArray
    angle_error: FloatArray
    iterations: NDArray[np.int64]
    seconds: FloatArray
    failed: int | None  # the first pose not reached, None when all were

    def worse_than(self, other: _Run, pos_tol: float, ang_tol: float) -> bool:
        """Did this run stop earlier than ``other``, or at the same pose farther from it?"""
        m = len(self.joints)
        a = m if self.failed is None else self.failed
        b = m if other.failed is None else other.failed
        if a != b:
            return a < b
        if a == m:
            return False
        score = self.position_error[a] / pos_tol + self.angle_error[a] / ang_tol
        return bool(score > other.position_error[a] / pos_tol + other.angle_error[a] / ang_tol)


def _track(
    solver: _Solver,
    t: FloatArray,
    targets: SE3,
    start: FloatArray,
    stop_at_failure: bool,
) -> _Run:
    """Follow the targets continuously from the joints ``start``: the first pose with the
    trust-region steps, each next one from the previous pose's joints."""
    opts = solver.options
    m, n = len(t), solver.robot.n_joints
    run = _Run(
        start=start,
        joints=np.full((m, n), np.nan),
        position_error=np.full(m, np.inf),
        angle_error=np.full(m, np.inf),
        iterations=np.zeros(m, dtype=np.int64),
        seconds=np.zeros(m),
        failed=None,
    )
    pos_tol = opts.position_tolerance
    ang_tol = math.radians(opts.orientation_tolerance_deg)
    solver.start(start)
    for k in range(m):
        tick = time.perf_counter()
        target = targets[k]
        solver.set_target(target)
        if k == 0:
            its, dp, da = solver.iterate(target, None, opts.extra_iterations)
        else:
            its, dp, da = solver.iterate(target, float(t[k] - t[k - 1]), opts.max_iterations)
            if dp > pos_tol or da > ang_tol:
                more, dp, da = solver.iterate(target, None, opts.extra_iterations)
                its += more
        run.joints[k] = solver.q
        run.position_error[k], run.angle_error[k] = dp, da
        run.iterations[k] = its
        run.seconds[k] = time.perf_counter() - tick
        if (dp > pos_tol or da > ang_tol) and run.failed is None:
            run.failed = k
            if stop_at_failure:
                break
    return run


def _start_for(
    solver: _Solver, t: FloatArray, targets: SE3, failed: int, q_random: FloatArray
) -> FloatArray:
    """A start for the next tracking after one that stopped at pose ``failed``: the pose is
    solved from ``q_random`` and the trajectory tracked backwards from there to its first
    pose, whose joints are returned, so that the next run is in a configuration that reaches
    the pose it had failed. ``q_random`` itself if that backward run fails too."""
    if failed == 0:
        return q_random
    back = _track(solver, -t[failed::-1], targets[failed::-1], q_random, stop_at_failure=True)
    if back.failed is not None:
        return q_random
    return back.joints[-1]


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

    The trajectory is tracked from the rest posture (or ``start``). Continuous tracking can
    run a joint into its limit where the path needed the arm's other configuration (a wrist
    turned the other way at the start): if a pose is not reached, that pose is solved from a
    random joint vector and the trajectory tracked backwards from it to its first pose, which
    gives the start of the next run (the random joints themselves if the backward run fails).
    Up to ``options.restarts`` runs more; the first that reaches every pose is kept. A pose
    that no run reaches is out of reach; the run that went farthest names it.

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
    pos_tol = opts.position_tolerance
    ang_tol = math.radians(opts.orientation_tolerance_deg)
    rng = np.random.default_rng(opts.seed)
    lo, hi = robot.position_limits.T
    tick = time.perf_counter()
    first = robot.rest if start is None else np.asarray(start, dtype=np.float64)
    best: _Run | None = None
    attempts = 0
    q0 = np.clip(first, lo, hi)
    first_tries = retracks = 0
    while True:
        run = _track(solver, t, targets, q0, stop_at_failure=True)
        attempts += 1
        if best is None or best.worse_than(run, pos_tol, ang_tol):
            best = run
        if run.failed is None:
            break
        log.debug(
            "IK from start %d stopped at pose %d (%.4f m left)",
            attempts,
            run.failed,
            run.position_error[run.failed],
        )
        if run.failed == 0:
            first_tries += 1
            if first_tries >= opts.first_pose_starts:
                break
            q0 = rng.uniform(lo, hi)
        else:
            retracks += 1
            if retracks > opts.restarts:
                break
            q0 = _start_for(solver, t, targets, run.failed, rng.uniform(lo, hi))
    assert best is not None
    if best.failed is not None:
        k = best.failed
        if opts.raise_unreachable:
            q = best.joints[k]
            near = np.minimum(q - lo, hi - q) < LIMIT_MARGIN
            alone = (
                opts.explain
                and k > 0
                and any(
                    _track(solver, t[k : k + 1], targets[k], q, stop_at_failure=True).failed is None
                    for q in (rng.uniform(lo, hi) for _ in range(opts.first_pose_starts))
                )
            )
            raise Unreachable(
                float(t[k]),
                k,
                float(best.position_error[k]),
                math.degrees(best.angle_error[k]),
                source,
                opts.orientation_tolerance_deg,
                at_limits=tuple(n for n, hit in zip(robot.joint_names, near, strict=True) if hit),
                alone=alone,
            )
        best = _track(solver, t, targets, best.start, stop_at_failure=False)
    total = time.perf_counter() - tick
    ang_err = np.degrees(best.angle_error)
    converged = (best.position_error <= pos_tol) & (best.angle_error <= ang_tol)
    scaling = time_scaling(t, best.joints, robot.velocity_limits)
    log.info(
        "IK of %d poses: %.2f ms per pose over %d start(s), %.1f iterations per pose, "
        "largest error %.2f mm / %.3f deg",
        m,
        1e3 * total / m,
        attempts,
        float(np.mean(best.iterations)),
        1e3 * float(np.max(best.position_error)),
        float(np.max(ang_err)),
    )
    return IKResult(
        joints=best.joints,
        position_error=best.position_error,
        orientation_error_deg=ang_err,
        converged=converged,
        iterations=best.iterations,
        seconds=best.seconds,
        time_scaling=scaling,
        starts=attempts,
        total_seconds=total,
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
        1e3 * ik.total_seconds / len(stamps),
        1e3 * float(ik.position_error.max()),
        float(ik.orientation_error_deg.max()),
    )
    return JointTrajectory(stamps, ik.joints, factor, ik)
