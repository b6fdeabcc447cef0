"""The search for the robot grasp ``x_g*`` (paper eq. 8): a grid, then local refinement.

1. Positions on a ``grid_step`` lattice within ``grid_margin`` of the demonstrated grasp
   positions, each with a few demonstrated orientations, all evaluated at once
   (:func:`demo2robot.grasp.quality.evaluate`).
2. The ``starts`` best grid poses that keep the sampled clearance and are collision free
   exactly are refined by SLSQP within ``±position_bound`` and ``±quaternion_bound`` per
   quaternion component, subject to a unit quaternion and the clearance. Gradients are
   central differences, all of one gradient evaluated as one batch.
3. The best refined pose that is collision free (exactly, against the mesh) wins; a start that
   refinement could not improve stays a candidate, so the result is never worse than the grid.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from demo2robot.errors import InputError
from demo2robot.grasp.gripper import GripperSpec
from demo2robot.grasp.objects import ObjectModel
from demo2robot.grasp.quality import Evaluation, GraspOptions, collides, evaluate
from demo2robot.io.outputs import grasp_record
from demo2robot.se3 import SE3

log = logging.getLogger(__name__)

#: scipy-stubs' overloads of ``minimize`` reject callables returning plain floats and arrays
_minimize: Any = minimize

FloatArray = NDArray[np.float64]

#: orientations closer than this (1 - <q, q'>^2, about 5 degrees) count as the same
_SAME_ORIENTATION = 1.0 - np.cos(np.deg2rad(2.5)) ** 2
#: central-difference steps: metres for the position, units for the quaternion
_FD_STEP = np.array([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4])


class InfeasibleGrasp(InputError):
    """No collision-free grasp holding the object exists near the demonstrations."""


@dataclass(frozen=True, eq=False)
class GraspResult:
    """The adapted grasp and how it was found.

    Attributes
    ----------
    grasp : SE3
        ``x_g* = T_object_tcp``, length 1.
    psi, d_g, d_d : float
        The objective and its parts at ``grasp``.
    object_in_gripper, collision_free : bool
    seconds : float
        Wall time of the whole search.
    timings : dict of str to float
        Seconds per stage: ``grid``, ``refine``.
    grid_poses : int
        Poses evaluated on the grid.
    starts : SE3
        The grid poses refinement started from.
    """

    grasp: SE3
    psi: float
    d_g: float
    d_d: float
    object_in_gripper: bool
    collision_free: bool
    seconds: float
    timings: dict[str, float] = field(default_factory=dict)
    grid_poses: int = 0
    starts: SE3 | None = None

    def record(self) -> dict[str, object]:
        """The GRASP.json content of ``DESIGN.md``."""
        return {
            **grasp_record(self.grasp),
            "psi": self.psi,
            "d_g": self.d_g,
            "d_d": self.d_d,
            "object_in_gripper": self.object_in_gripper,
            "collision_free": self.collision_free,
            "seconds": self.seconds,
            "timings": dict(self.timings),
            "grid_poses": self.grid_poses,
        }


def grid_orientations(demonstrated: SE3, count: int) -> FloatArray:
    """Up to ``count`` demonstrated orientations, unit quaternions (k, 4): their chordal mean
    first, then repeatedly the demonstrated one farthest from those chosen."""
    q = demonstrated.quat_xyzw
    mean = Rotation.from_quat(q).mean().as_quat(canonical=True)
    chosen = [mean]
    gap = 1.0 - (q @ mean) ** 2
    while len(chosen) < count:
        i = int(np.argmax(gap))
        if gap[i] < _SAME_ORIENTATION:
            break
        chosen.append(q[i])
        gap = np.minimum(gap, 1.0 - (q @ q[i]) ** 2)
    return np.array(chosen)


def grid_positions(demonstrated: SE3, step: float, margin: float) -> FloatArray:
    """Lattice points (p, 3) within ``margin`` (per axis) of a demonstrated position."""
    p = demonstrated.translation
    lo = np.floor((p.min(axis=0) - margin) / step) * step
    hi = p.max(axis=0) + margin + 1e-9
    axes = [np.arange(a, b, step) for a, b in zip(lo, hi, strict=True)]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    dist, _ = cKDTree(p).query(lattice, p=np.inf)
    return np.asarray(lattice[dist <= margin + 1e-9], dtype=np.float64)


def _pose(x: FloatArray) -> SE3:
    q = x[3:] / np.linalg.norm(x[3:])
    return SE3.from_pos_quat(x[:3], q)


class _OutOfEvaluations(Exception):
    """The refinement used up ``GraspOptions.max_evaluations``."""


class _Refinement:
    """One SLSQP refinement; caches the batch of each gradient so that the objective and the
    clearance share it, and remembers the best feasible point it evaluated, which it returns
    when SLSQP runs out of evaluations (its line search can thrash on this non-smooth
    objective)."""

    def __init__(
        self,
        model: ObjectModel,
        gripper: GripperSpec,
        demonstrated: SE3,
        options: GraspOptions,
        candidates: SE3 | None,
        margin: float,
    ):
        self.args = (model, gripper, demonstrated, options, candidates)
        self.margin = margin
        self._x: FloatArray | None = None
        self._jac: tuple[FloatArray, FloatArray] | None = None
        self._at: FloatArray | None = None
        self._value: Evaluation | None = None
        self.points = model.points
        self.evaluations = 0
        self.best: tuple[float, FloatArray] | None = None

    def near(self, x0: FloatArray) -> None:
        """Keep only the samples the gripper can reach from within the bounds around ``x0``."""
        model, gripper, _, opt, _ = self.args
        radius = gripper.reach + np.sqrt(3) * opt.position_bound + self.margin + model.spacing
        self.points = model.points[np.linalg.norm(model.points - x0[:3], axis=1) <= radius]
        self._x = self._at = None

    def _eval(self, X: FloatArray, soft: bool = True) -> Evaluation:
        model = self.args[0]
        if soft:
            self.evaluations += 1
            if self.evaluations > self.args[3].max_evaluations:
                raise _OutOfEvaluations
        return evaluate(
            X[:, :3], X[:, 3:], *self.args, points=self.points, soft=model.spacing if soft else 0.0
        )

    def exact(self, x: FloatArray) -> Evaluation:
        """The objective with the paper's hard in-gripper test."""
        return self._eval(x[None], soft=False)

    def value(self, x: FloatArray) -> Evaluation:
        if self._at is None or not np.array_equal(x, self._at):
            self._at, self._value = x.copy(), self._eval(x[None])
            psi, feasible = float(self._value.psi[0]), self._value.clearance[0] >= self.margin
            if feasible and (self.best is None or psi < self.best[0]):
                self.best = (psi, x.copy())
        assert self._value is not None
        return self._value

    def gradients(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._x is None or not np.array_equal(x, self._x):
            steps = np.diag(_FD_STEP)
            batch = self._eval(np.concatenate([x + steps, x - steps]))
            g_psi = (batch.psi[:7] - batch.psi[7:]) / (2 * _FD_STEP)
            g_cl = (batch.clearance[:7] - batch.clearance[7:]) / (2 * _FD_STEP)
            self._x, self._jac = x.copy(), (g_psi, g_cl)
        assert self._jac is not None
        return self._jac

    def run(self, x0: FloatArray) -> FloatArray:
        self.near(x0)
        self.evaluations, self.best = 0, None
        opt = self.args[3]
        bounds = [(v - opt.position_bound, v + opt.position_bound) for v in x0[:3]]
        qb = opt.quaternion_bound
        bounds += [(max(v - qb, -1.0), min(v + qb, 1.0)) for v in x0[3:]]
        constraints: Any = [
            {
                "type": "eq",
                "fun": lambda x: float(x[3:] @ x[3:] - 1.0),
                "jac": lambda x: np.concatenate([np.zeros(3), 2 * x[3:]]),
            },
            {
                "type": "ineq",
                "fun": lambda x: float(self.value(x).clearance[0] - self.margin),
                "jac": lambda x: self.gradients(x)[1],
            },
        ]
        slsqp_options: Any = {"maxiter": opt.max_iterations, "ftol": opt.tolerance}
        try:
            res = _minimize(
                lambda x: float(self.value(x).psi[0]),
                x0,
                jac=lambda x: self.gradients(x)[0],
                method="SLSQP",
                bounds=bounds,
                constraints=constraints,
                options=slsqp_options,
            )
        except _OutOfEvaluations:
            log.debug("SLSQP: out of evaluations, the best feasible point seen")
            return x0 if self.best is None else self.best[1]
        log.debug("SLSQP: %s, %d iterations, %d evaluations", res.message, res.nit, res.nfev)
        return np.asarray(res.x, dtype=np.float64)


def adapt_grasp(
    demonstrated: SE3,
    model: ObjectModel,
    gripper: GripperSpec,
    options: GraspOptions | None = None,
    candidates: SE3 | None = None,
) -> GraspResult:
    """Find the robot grasp ``x_g* = T_object_tcp`` (paper eq. 8).

    Parameters
    ----------
    demonstrated : SE3
        The demonstrated grasps ``X_G`` (``T_object_hand`` of every manipulation frame of
        every demonstration, eq. 4).
    model : ObjectModel
    gripper : GripperSpec
    options : GraspOptions, optional
    candidates : SE3, optional
        Grasps from a planner (``T_object_tcp``); then the quality term is the distance to the
        closest one instead of the gripper geometry.

    Raises
    ------
    InfeasibleGrasp
        If no grid pose is collision free, or none holds the object in the gripper.
    """
    opt = options or GraspOptions()
    if len(demonstrated) == 0:
        raise ValueError("no demonstrated grasps")
    t0 = time.perf_counter()
    margin = model.spacing if opt.clearance_margin is None else opt.clearance_margin
    positions = grid_positions(demonstrated, opt.grid_step, opt.grid_margin)
    quats = grid_orientations(demonstrated, opt.max_orientations)
    P = np.repeat(positions, len(quats), axis=0)
    Q = np.tile(quats, (len(positions), 1))
    grid = evaluate(P, Q, model, gripper, demonstrated, opt, candidates)
    clear = grid.clearance >= margin
    if not clear.any():
        raise InfeasibleGrasp(
            f"no collision-free gripper pose on the {opt.grid_step * 100:.0f} cm grid within "
            f"{opt.grid_margin * 100:.0f} cm of the demonstrated grasps"
        )
    if not (clear & grid.in_gripper).any():
        raise InfeasibleGrasp(
            f"the object does not fit in the gripper (max opening {gripper.max_opening * 100:.1f}"
            f" cm) at any collision-free pose within {opt.grid_margin * 100:.0f} cm of the "
            "demonstrated grasps"
        )
    order = np.flatnonzero(clear)[np.argsort(grid.psi[clear], kind="stable")]
    starts: list[FloatArray] = []
    for i in order:
        x = np.concatenate([P[i], Q[i]])
        if not collides(model, gripper, _pose(x)):
            starts.append(x)
            if len(starts) == opt.starts:
                break
    if not starts:
        raise InfeasibleGrasp("every grid pose that keeps its clearance collides with the mesh")
    t_grid = time.perf_counter()

    refine = _Refinement(model, gripper, demonstrated, opt, candidates, margin)
    best_x, best_psi = starts[0], float("inf")
    for x0 in starts:
        refined = refine.run(x0)
        for x in (refined, x0):
            x = np.concatenate([x[:3], x[3:] / np.linalg.norm(x[3:])])
            psi = float(refine.exact(x).psi[0])
            if psi < best_psi and not collides(model, gripper, _pose(x)):
                best_x, best_psi = x, psi
    t_end = time.perf_counter()
    refine.points = model.points
    result = _result(
        _pose(best_x),
        refine.exact(best_x),
        model,
        gripper,
        t_end - t0,
        timings={"grid": t_grid - t0, "refine": t_end - t_grid},
        grid_poses=len(P),
        starts=SE3.from_pos_quat(np.array(starts)[:, :3], np.array(starts)[:, 3:]),
    )
    log.info(
        "grasp adaption: %d grid poses, %d starts, psi %.4g (d_g %.4g, d_d %.4g), %.3f s",
        len(P),
        len(starts),
        result.psi,
        result.d_g,
        result.d_d,
        result.seconds,
    )
    return result


def score_grasp(
    grasp: SE3,
    demonstrated: SE3,
    model: ObjectModel,
    gripper: GripperSpec,
    options: GraspOptions | None = None,
) -> GraspResult:
    """A given grasp (``T_object_tcp``, length 1) scored like :func:`adapt_grasp`'s result,
    without any search: the baseline of a fixed or demonstrated grasp."""
    opt = options or GraspOptions()
    t0 = time.perf_counter()
    ev = evaluate(grasp.translation, grasp.quat_xyzw, model, gripper, demonstrated, opt)
    return _result(grasp, ev, model, gripper, time.perf_counter() - t0)


def _result(
    pose: SE3,
    ev: Evaluation,
    model: ObjectModel,
    gripper: GripperSpec,
    seconds: float,
    **extra: Any,
) -> GraspResult:
    """A :class:`GraspResult` of a pose and its (one-pose) evaluation, checked exactly."""
    return GraspResult(
        grasp=pose,
        psi=float(ev.psi[0]),
        d_g=float(ev.d_g[0]),
        d_d=float(ev.d_d[0]),
        object_in_gripper=bool(ev.in_gripper[0]),
        collision_free=not collides(model, gripper, pose),
        seconds=seconds,
        **extra,
    )
