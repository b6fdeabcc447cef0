"""The search for the robot grasp ``x_g*`` (paper eq. 8): a grid, then local refinement.

1. Orientations: the demonstrated ones (their chordal mean, then the farthest), each as the
   gripper's own frame (the flange of the spec) with the TCP at ``T_flange_tcp`` from it.
   Positions: TCP positions on a ``grid_step`` lattice within ``grid_margin`` of where the
   demonstrations put the hand *and* of where they put the TCP for that orientation (the hand's
   tracked marker sits behind the palm, as the flange does, centimetres from the TCP), wherever
   the object can be between the fingers. All poses are evaluated at once
   (:func:`demo2robot.grasp.quality.evaluate`), and every pose that has the object between its
   fingers is also evaluated centred on the part it closes on, as a parallel gripper centres it
   when it closes (a 2 cm grid alone seldom fits a part that leaves millimetres of room).
2. Where no pose holds the object and keeps its margins, the grid's orientations grow by turns
   of the demonstrated mean frame about its own axes, 30 degrees more at a time up to a half
   turn, until one does: a hand marker sits on the back of the hand at any angle against the
   gripper's axes, and the closest turn that holds the object costs the least in d_d (eq. 7).
   Where still none does, the inner margin shrinks to half the room the part leaves between
   the fingers, and last the outer margin to a sample spacing: a collision-free pose is taken
   where no pose keeps the margins. "Holds the object" means the paper's in-gripper test, the
   part reaching ``min_depth`` between the fingers, and the surface facing each closing finger
   within the pads' friction cone (:func:`holds`).
3. The ``starts`` best of those poses that are collision free exactly are refined by SLSQP
   within ``±position_bound`` and ``±quaternion_bound`` per quaternion component, subject to a
   unit quaternion and the clearances. Gradients are central differences, all of one gradient
   evaluated as one batch.
4. The best refined pose that is collision free (exactly, against the whole mesh), keeps the
   margins and holds the object wins; a start that refinement could not improve stays a
   candidate, so the result is never worse than the grid.
"""

from __future__ import annotations

import dataclasses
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
from demo2robot.grasp.quality import (
    Evaluation,
    GraspOptions,
    SampleCells,
    collides,
    evaluate,
    margins,
    sample_cap,
    surface_distance,
)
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
#: how far a refined pose may miss its clearances, metres (SLSQP meets constraints to
#: about its tolerance); it is checked exactly against the mesh as well
_SLACK_TOLERANCE = 1e-4
#: centring moves shorter than this are not evaluated again, metres
_CENTRING_MIN = 1e-3
#: demonstrated positions closer than this count as one for the grid's region, metres
_ANCHOR_RESOLUTION = 0.005
#: the grid looks at every this many surface samples
_GRID_SUBSAMPLE = 4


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
    clearance_m : float
        The smallest distance of the open gripper to the mesh at ``grasp``, metres (exact; 0
        where it collides).
    seconds : float
        Wall time of the whole search.
    timings : dict of str to float
        Seconds per stage: ``grid``, ``refine``.
    grid_poses : int
        Poses evaluated on the grid (centred ones included).
    starts : SE3
        The grid poses refinement started from.
    margins : tuple of float
        The outer and inner clearance margins the search kept, metres: the options' own, or
        less where the object left no room for them.
    """

    grasp: SE3
    psi: float
    d_g: float
    d_d: float
    object_in_gripper: bool
    collision_free: bool
    clearance_m: float
    seconds: float
    timings: dict[str, float] = field(default_factory=dict)
    grid_poses: int = 0
    starts: SE3 | None = None
    margins: tuple[float, float] | None = None

    def record(self) -> dict[str, object]:
        """The GRASP.json content of ``DESIGN.md``."""
        out: dict[str, object] = {
            **grasp_record(self.grasp),
            "psi": self.psi,
            "d_g": self.d_g,
            "d_d": self.d_d,
            "object_in_gripper": self.object_in_gripper,
            "collision_free": self.collision_free,
            "clearance_m": self.clearance_m,
            "seconds": self.seconds,
            "timings": dict(self.timings),
            "grid_poses": self.grid_poses,
        }
        if self.margins is not None:
            out["margins_m"] = {"outer": self.margins[0], "inner": self.margins[1]}
        return out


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


#: the angles by which the demonstrated frame is turned about its own axes, in this order,
#: where no demonstrated orientation holds the object, degrees
TURNS_DEG = (30, 60, 90, 120, 150, 180)


def turned(quat_xyzw: FloatArray, degrees: float) -> FloatArray:
    """The frame ``quat_xyzw`` (4,) turned by ``±degrees`` about each of its own x, y and z
    axes: unit quaternions (6, 4), or (3, 4) for a half turn."""
    signs = (1.0,) if abs(abs(degrees) - 180.0) < 1e-9 else (1.0, -1.0)
    base = Rotation.from_quat(quat_xyzw)
    rotvecs = [sign * np.deg2rad(degrees) * np.eye(3)[axis] for axis in range(3) for sign in signs]
    return np.asarray((base * Rotation.from_rotvec(rotvecs)).as_quat(canonical=True))


def grid_positions(anchors: FloatArray, step: float, margin: float) -> FloatArray:
    """Lattice points (p, 3) within ``margin`` (per axis) of an anchor point (a, 3)."""
    p = np.asarray(anchors, dtype=np.float64).reshape(-1, 3)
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


@dataclass(frozen=True)
class _Candidates:
    """Evaluated grid poses: positions (m, 3), TCP quaternions (m, 4), their evaluation."""

    P: FloatArray
    Q: FloatArray
    ev: Evaluation

    @staticmethod
    def join(parts: list[_Candidates]) -> _Candidates:
        ev = [p.ev for p in parts]
        fields = {f.name: np.concatenate([getattr(e, f.name) for e in ev]) for f in _EV_FIELDS}
        return _Candidates(
            np.concatenate([p.P for p in parts]),
            np.concatenate([p.Q for p in parts]),
            Evaluation(**fields),
        )


_EV_FIELDS = dataclasses.fields(Evaluation)


class _Search:
    """The grid stage of :func:`adapt_grasp`: which poses, evaluated on which samples.

    ``model`` is the part of the object within the search's reach (:meth:`ObjectModel.region`
    of a box around the demonstrations, grown by how far the grid, the centring, the
    refinement and the gripper reach): samples at the model's spacing there, however large
    the object. ``whole`` is the object, which the exact collision checks take.
    """

    def __init__(
        self,
        demonstrated: SE3,
        model: ObjectModel,
        gripper: GripperSpec,
        options: GraspOptions,
        candidates: SE3 | None,
    ):
        self.demonstrated, self.whole, self.gripper = demonstrated, model, gripper
        self.options, self.candidates = options, candidates
        self.flange_tcp = gripper.tcp_in_flange
        anchors = np.unique(np.round(demonstrated.translation / _ANCHOR_RESOLUTION), axis=0)
        self.hands = anchors * _ANCHOR_RESOLUTION
        flange = (
            0.0 if self.flange_tcp is None else float(np.linalg.norm(self.flange_tcp.translation))
        )
        span = flange + options.grid_margin + options.position_bound
        span += gripper.max_opening / 2 + gripper.finger_thickness  # the centring
        span += gripper.reach + sample_cap(gripper, options, model) * np.sqrt(3) + model.spacing
        self.model = model.region(self.hands.min(axis=0) - span, self.hands.max(axis=0) + span)
        self.cells = SampleCells.build(self.model.points, self.model.normals)
        # the grid screens thousands of poses on every fourth sample (the samples are random,
        # so these are too, twice as far apart) and decides on all of them (:meth:`evaluate`)
        coarse = slice(None, None, _GRID_SUBSAMPLE)
        self.grid_cells = SampleCells.build(self.model.points[coarse], self.model.normals[coarse])
        # farther than this from the surface, nothing can be between the fingers
        self.holding_reach = float(
            np.linalg.norm(
                [gripper.max_opening / 2, gripper.finger_length / 2, gripper.finger_thickness]
            )
        )

    def tcp_quaternions(self, flange_xyzw: FloatArray) -> FloatArray:
        """TCP orientations (k, 4) for gripper-frame orientations (k, 4)."""
        if self.flange_tcp is None:
            return flange_xyzw
        r = Rotation.from_quat(flange_xyzw) * Rotation.from_matrix(self.flange_tcp.rotation[0])
        return np.asarray(r.as_quat(), dtype=np.float64)

    def positions(self, flange_xyzw: FloatArray) -> FloatArray:
        """Grid TCP positions for one gripper-frame orientation (4,): near the demonstrated
        hand positions, the TCP positions they imply, and the way between, where the object
        can be between the fingers."""
        opt = self.options
        anchors = self.hands
        if self.flange_tcp is not None:
            offset = Rotation.from_quat(flange_xyzw).apply(self.flange_tcp.translation[0])
            steps = int(np.ceil(np.linalg.norm(offset) / (opt.grid_step / 2)))
            s = np.linspace(0.0, 1.0, steps + 1)
            anchors = (self.hands[:, None, :] + s[None, :, None] * offset).reshape(-1, 3)
        lattice = grid_positions(anchors, opt.grid_step, opt.grid_margin)
        dist, _ = self.model.sample_tree.query(lattice, distance_upper_bound=self.holding_reach)
        return lattice[np.isfinite(dist)]

    def evaluate(self, P: FloatArray, Q: FloatArray, options: GraspOptions) -> Evaluation:
        """The grid's evaluation of poses (m, 3), (m, 4): on every fourth sample first, then
        on all of them for the poses that may hold the object. A subset's slacks and room
        are never below all samples' (a minimum over fewer), so a pose the subset finds
        blocked is blocked; a part that reaches ``min_depth`` between the fingers leaves
        samples of the subset there, at most two of their spacings short of that depth."""
        coarse = self._evaluate(P, Q, options, self.grid_cells)
        spacing = self.model.spacing * np.sqrt(_GRID_SUBSAMPLE)
        maybe = coarse.in_gripper & (coarse.outer >= 0) & (coarse.room >= 0)
        maybe &= coarse.depth >= options.min_depth - 2 * spacing
        idx = np.flatnonzero(maybe)
        if len(idx) == 0:
            return coarse
        fine = self._evaluate(P[idx], Q[idx], options, self.cells)
        merged = {f.name: getattr(coarse, f.name).copy() for f in _EV_FIELDS}
        for name, values in merged.items():
            values[idx] = getattr(fine, name)
        return Evaluation(**merged)

    def _evaluate(
        self,
        P: FloatArray,
        Q: FloatArray,
        options: GraspOptions,
        cells: SampleCells,
        soft: float = 0.0,
    ) -> Evaluation:
        """The objective at poses (m, 3), (m, 4) on ``cells``, for this search's object,
        gripper, demonstrations and planner grasps."""
        return evaluate(
            P,
            Q,
            self.model,
            self.gripper,
            self.demonstrated,
            options,
            self.candidates,
            cells,
            soft=soft,
        )

    def grid(self, flange_xyzw: FloatArray, options: GraspOptions) -> _Candidates:
        """The grid poses of gripper-frame orientations (k, 4), and those of them that hold
        the object centred on the part between their fingers."""
        tcp_q = self.tcp_quaternions(flange_xyzw)
        per = [self.positions(f) for f in flange_xyzw]
        P = np.concatenate(per)
        Q = np.repeat(tcp_q, [len(p) for p in per], axis=0)
        plain = _Candidates(P, Q, self.evaluate(P, Q, options))
        return _Candidates.join([plain, self.centred(plain, options)])

    def centred(self, grid: _Candidates, options: GraspOptions) -> _Candidates:
        """The poses of ``grid`` that hold the object and keep their outer margins, moved
        along their closing axis to the middle of the part between their fingers (a move
        along that axis seldom mends a palm or a fingertip in the object)."""
        part = grid.ev.part_y
        found = np.isfinite(part).all(axis=1)
        shift = np.zeros(len(part))
        shift[found] = 0.5 * (part[found, 0] + part[found, 1])
        move = grid.ev.in_gripper & (grid.ev.outer >= 0) & (np.abs(shift) > _CENTRING_MIN)
        P, Q = grid.P[move], grid.Q[move]
        y_axis = Rotation.from_quat(Q).apply([0.0, 1.0, 0.0]) if len(Q) else np.zeros((0, 3))
        P = P + shift[move, None] * y_axis
        return _Candidates(P, Q, self.evaluate(P, Q, options))


def holds(ev: Evaluation, options: GraspOptions) -> NDArray[np.bool_]:
    """Poses that hold the object: the paper's in-gripper test, the part at least
    ``min_depth`` between the fingers, and the surface facing both closing fingers within the
    friction cone."""
    cone = 1.0 / np.sqrt(1.0 + options.friction**2)  # cos(atan(friction))
    return np.asarray(ev.in_gripper & (ev.depth >= options.min_depth) & (ev.grip >= cone))


def _feasible(
    ev: Evaluation, options: GraspOptions, inner_margin: float | None = None
) -> NDArray[np.bool_]:
    """Poses that hold the object (:func:`holds`) and keep their margins (the inner one
    ``inner_margin`` where given, read from the room the pose leaves)."""
    inner_ok = ev.inner >= 0 if inner_margin is None else ev.room >= inner_margin
    return np.asarray(holds(ev, options) & (ev.outer >= 0) & inner_ok)


class _Refinement:
    """One SLSQP refinement; caches the batch of each gradient so that the objective and the
    clearances share it, and remembers the best feasible point it evaluated, which it returns
    when SLSQP runs out of evaluations (its line search can thrash on this non-smooth
    objective)."""

    def __init__(self, search: _Search, options: GraspOptions):
        self.search = search
        self.options = options
        self._x: FloatArray | None = None
        self._jac: tuple[FloatArray, FloatArray] | None = None
        self._at: FloatArray | None = None
        self._value: Evaluation | None = None
        self.evaluations = 0
        self.best: tuple[float, FloatArray] | None = None

    def _eval(self, X: FloatArray, soft: bool = True) -> Evaluation:
        s = self.search
        if soft:
            self.evaluations += 1
            if self.evaluations > self.options.max_evaluations:
                raise _OutOfEvaluations
        width = s.model.spacing if soft else 0.0
        return s._evaluate(X[:, :3], X[:, 3:], self.options, s.cells, soft=width)

    def exact(self, x: FloatArray) -> Evaluation:
        """The objective with the paper's hard in-gripper test."""
        return self._eval(x[None], soft=False)

    def value(self, x: FloatArray) -> Evaluation:
        if self._at is None or not np.array_equal(x, self._at):
            self._at, self._value = x.copy(), self._eval(x[None])
            psi = float(self._value.psi[0])
            if self.constraints(self._value)[:, 0].min() >= 0 and (
                self.best is None or psi < self.best[0]
            ):
                self.best = (psi, x.copy())
        assert self._value is not None
        return self._value

    def constraints(self, ev: Evaluation) -> FloatArray:
        """The inequality constraints at each pose of ``ev``, shape (4, m): the outer and the
        inner slack, how much deeper than ``min_depth`` the part is between the fingers, and
        how far inside the friction cone the surface faces the fingers."""
        cone = 1.0 / np.sqrt(1.0 + self.options.friction**2)
        return np.stack([ev.outer, ev.inner, ev.depth - self.options.min_depth, ev.grip - cone])

    def gradients(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._x is None or not np.array_equal(x, self._x):
            steps = np.diag(_FD_STEP)
            batch = self._eval(np.concatenate([x + steps, x - steps]))
            g_psi = (batch.psi[:7] - batch.psi[7:]) / (2 * _FD_STEP)
            slack = self.constraints(batch)
            g_cl = (slack[:, :7] - slack[:, 7:]) / (2 * _FD_STEP)
            self._x, self._jac = x.copy(), (g_psi, g_cl)
        assert self._jac is not None
        return self._jac

    def run(self, x0: FloatArray) -> FloatArray:
        self.evaluations, self.best = 0, None
        opt = self.options
        bounds = [(v - opt.position_bound, v + opt.position_bound) for v in x0[:3]]
        qb = opt.quaternion_bound
        bounds += [(max(v - qb, -1.0), min(v + qb, 1.0)) for v in x0[3:]]

        def slack(x: FloatArray) -> FloatArray:
            return self.constraints(self.value(x))[:, 0]

        constraints: Any = [
            {
                "type": "eq",
                "fun": lambda x: float(x[3:] @ x[3:] - 1.0),
                "jac": lambda x: np.concatenate([np.zeros(3), 2 * x[3:]]),
            },
            {"type": "ineq", "fun": slack, "jac": lambda x: self.gradients(x)[1]},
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


def _grid_stage(search: _Search) -> tuple[_Candidates, NDArray[np.bool_], GraspOptions]:
    """The grid poses, which of them may start a refinement, and the options (margins) they
    keep: the demonstrated orientations first, then their turns, then less inner room, then
    smaller margins; see the module's description."""
    opt, demonstrated = search.options, search.demonstrated
    flange_q = grid_orientations(demonstrated, opt.max_orientations)
    grid = search.grid(flange_q, opt)
    ok = _feasible(grid.ev, opt)
    if ok.any():
        return grid, ok, opt
    for degrees in TURNS_DEG:
        log.info("grasp adaption: no orientation held the object, turning by %d degrees", degrees)
        grid = _Candidates.join([grid, search.grid(turned(flange_q[0], degrees), opt)])
        ok = _feasible(grid.ev, opt)
        if ok.any():
            return grid, ok, opt
    inner = _half_the_room(grid.ev, opt)
    if inner is not None:
        log.info("grasp adaption: the part leaves %.1f mm between the fingers", 1e3 * inner)
        return grid, _feasible(grid.ev, opt, inner), dataclasses.replace(opt, inner_clearance=inner)
    # last, the outer margin shrinks to what the samples can resolve, a sample spacing
    spacing = search.model.spacing
    bare = dataclasses.replace(opt, clearance_margin=min(margins(opt, search.model)[0], spacing))
    grid = _Candidates(grid.P, grid.Q, search.evaluate(grid.P, grid.Q, bare))
    inner = _half_the_room(grid.ev, opt)
    if inner is None:
        return grid, np.zeros(len(grid.P), dtype=bool), bare
    log.info(
        "grasp adaption: no pose keeps the margins, keeping %.1f mm (outer) and %.1f mm (inner)",
        1e3 * spacing,
        1e3 * inner,
    )
    return grid, _feasible(grid.ev, opt, inner), dataclasses.replace(bare, inner_clearance=inner)


def _half_the_room(ev: Evaluation, options: GraspOptions) -> float | None:
    """The inner margin to keep where no pose keeps ``inner_clearance``: half the most room
    that a pose holding the object and keeping its outer margin leaves between its fingers
    and the part (at most ``inner_clearance``); None where no such pose leaves any."""
    holding = holds(ev, options) & (ev.outer >= 0) & (ev.room > 0)
    if not holding.any():
        return None
    return min(options.inner_clearance, 0.5 * float(ev.room[holding].max()))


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
    search = _Search(demonstrated, model, gripper, opt, candidates)
    grid, ok, kept = _grid_stage(search)
    if not ok.any():
        free = (grid.ev.outer >= 0) & (grid.ev.inner >= 0)
        where = f"within {opt.grid_margin * 100:.0f} cm of the demonstrated grasps"
        if not free.any():
            raise InfeasibleGrasp(
                f"no collision-free gripper pose on the {opt.grid_step * 100:.0f} cm grid " + where
            )
        raise InfeasibleGrasp(
            f"the object does not fit in the gripper (max opening {gripper.max_opening * 100:.1f}"
            f" cm) at any collision-free pose {where}"
        )
    order = np.flatnonzero(ok)[np.argsort(grid.ev.psi[ok], kind="stable")]
    starts: list[FloatArray] = []
    for i in order:
        x = np.concatenate([grid.P[i], grid.Q[i]])
        if not collides(model, gripper, _pose(x)):
            starts.append(x)
            if len(starts) == opt.starts:
                break
    if not starts:
        raise InfeasibleGrasp("every grid pose that keeps its clearance collides with the mesh")
    t_grid = time.perf_counter()

    refine = _Refinement(search, kept)
    best_x, best_psi = None, float("inf")
    for x0 in starts:
        refined = refine.run(x0)
        for x in (refined, x0):
            x = np.concatenate([x[:3], x[3:] / np.linalg.norm(x[3:])])
            ev = refine.exact(x)
            psi = float(ev.psi[0])
            keeps = bool(ev.in_gripper[0]) and refine.constraints(ev).min() >= -_SLACK_TOLERANCE
            if psi < best_psi and keeps and not collides(model, gripper, _pose(x)):
                best_x, best_psi = x, psi
    if best_x is None:  # cannot be: the starts are feasible on all samples and collision free
        raise InfeasibleGrasp("every grid pose that held the object lost it when checked again")
    # the answer checked exactly against the whole mesh
    result = _result(
        _pose(best_x),
        refine.exact(best_x),
        model,
        gripper,
        0.0,
        grid_poses=len(grid.P),
        starts=SE3.from_pos_quat(np.array(starts)[:, :3], np.array(starts)[:, 3:]),
        margins=margins(kept, model),
    )
    t_end = time.perf_counter()
    timings = {"grid": t_grid - t0, "refine": t_end - t_grid}
    result = dataclasses.replace(result, seconds=t_end - t0, timings=timings)
    log.info(
        "grasp adaption: %d grid poses, %d starts, psi %.4g (d_g %.4g, d_d %.4g), "
        "clearance %.1f mm, %.3f s",
        len(grid.P),
        len(starts),
        result.psi,
        result.d_g,
        result.d_d,
        1e3 * result.clearance_m,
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
    free = not collides(model, gripper, pose)
    return GraspResult(
        grasp=pose,
        psi=float(ev.psi[0]),
        d_g=float(ev.d_g[0]),
        d_d=float(ev.d_d[0]),
        object_in_gripper=bool(ev.in_gripper[0]),
        collision_free=free,
        clearance_m=surface_distance(model, gripper, pose) if free else 0.0,
        seconds=seconds,
        **extra,
    )
