"""The objective of grasp adaption (paper eq. 5–10), evaluated on batches of poses.

A candidate grasp ``x = T_object_tcp`` is a position and a unit quaternion (xyzw). For each
pose:

* ``d_d`` (eq. 5–7): the mean over the demonstrated grasps ``X_G`` of
  ``|pos(x) - pos(x_G)| + beta (1 - <q, q_G>^2)``, the same for ``q`` and ``-q``. As in the
  paper, ``x`` is the gripper's own frame and the TCP is ``x · x^t`` (eq. 10): here the flange
  of the spec (``T_tcp_flange``), the TCP itself if the spec has none. A hand's tracked marker
  sits on the back of the hand, as a gripper's wrist sits behind its palm; comparing the TCP
  with it instead pulled grasps back until only the fingertips reached the object;
* ``d_g`` (eq. 10) for the parallel gripper: the object is in the gripper when a surface sample,
  projected onto the plane of the finger tips and the TCP (the TCP's y-z plane), lies in the
  closing region and is within ``plane_tolerance`` of the plane; then ``d_g`` is the distance
  from the TCP to ``p_c``, the mean of those projections; otherwise the distance to the closest
  face centre ``p_o`` plus ``R``;
* ``psi = w d_g + (1 - w) d_d`` (eq. 9);
* the clearance, a continuous stand-in for the collision constraint that :func:`collides`
  then checks exactly: the open gripper's boxes grown by margins (the palm and the fingers'
  outer, back, tip and side faces by ``clearance_margin``, 1 cm, what a compliant arm needs on
  the way in; the fingers' inner faces, which close anyway, by ``inner_clearance``, 3 mm), and
  the slack of the surface samples against them (``outer``, ``inner``: not negative where the
  pose keeps its margins, negative when a box's centre is inside the solid).

Given candidate grasps from a planner (``candidates``), ``d_g`` becomes the distance to the
closest one, measured like ``d_d`` (the paper's last paragraph of §V-A).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import fcl
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot import compiled, threads
from demo2robot.errors import InputError
from demo2robot.grasp.gripper import GripperSpec
from demo2robot.grasp.objects import ObjectModel
from demo2robot.io.tum import read_corrected
from demo2robot.se3 import SE3
from demo2robot.segment import MANIPULATION
from demo2robot.trajectory import Trajectory

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GraspOptions:
    """Parameters of grasp adaption; the defaults are the paper's.

    Attributes
    ----------
    w : float
        Weight of grasp quality against closeness to the demonstrations (eq. 9), in [0, 1].
    beta : float
        Rotational against translational distance (eq. 5).
    R : float
        Penalty when the object is not in the gripper (eq. 10).
    plane_tolerance : float or None
        How far a sample may lie from the gripper plane and count as in the gripper, metres;
        None: half the finger width, so that the region is the closing region of
        ``DESIGN.md``, the volume the fingers sweep as they close.
    friction : float
        Friction coefficient of the finger pads on the object. Where a closing finger meets
        the part, the surface must face it within the friction cone, ``atan(friction)`` of the
        closing axis, or the part slips out: a finger that meets a box's edge at a slant
        pinches nothing. The default, 0.5, is a rubber pad on cardboard or plastic.
    min_depth : float
        How far the part must reach between the fingers, from their tips along the approach,
        for a pose to hold it, metres (1 cm: about a quarter of a finger's length). The
        paper's in-gripper test counts a single sample in the closing region; a fingertip
        grazing an edge passes it and holds nothing.
    grid_step : float
        Spacing of the position grid, metres.
    grid_margin : float
        How far the grid reaches beyond the demonstrated positions, metres.
    max_orientations : int
        Demonstrated orientations tried on the grid (their chordal mean, then the ones farthest
        from those already chosen).
    starts : int
        Best feasible grid poses refined by the local optimiser.
    position_bound, quaternion_bound : float
        Bounds of the refinement around each start, per position and per quaternion component.
    clearance_margin : float or None
        Distance the surface must keep from the open gripper's palm and from its fingers'
        outer, back, tip and side faces, metres (None: the sample spacing). The default, 1 cm,
        leaves room for the millimetres by which a compliant arm strays from its commanded
        path on the way in: with the spacing alone (3 mm), a simulated drawer grasp was
        brushed by a finger during the reach. It is a preference: where no pose keeps it, the
        search takes the collision-free poses.
    inner_clearance : float
        Distance the surface must keep from the fingers' inner faces, which close on it
        anyway, metres. Where the part leaves less room between the fingers than that, the
        search keeps half the room there is. Margins grow the gripper's boxes along their
        axes (a box grown by a margin, not rounded); the result is checked exactly against
        the mesh as well, and its distance to the mesh reported (``clearance_m``).
    max_iterations : int
        Iterations of each local refinement (SLSQP).
    max_evaluations : int
        Objective evaluations per refinement (a gradient's batch counts once); past them the
        best feasible point evaluated is taken. SLSQP's line search thrashes on this
        non-smooth objective: on the benchmark's objects 60 gave the same psi as 120 to 0.1 %
        in half the time.
    tolerance : float
        SLSQP's precision goal for the objective (``ftol``). Finer goals than the objective's
        resolution (the sample spacing) only make SLSQP's line search thrash.
    """

    w: float = 0.5
    beta: float = 10.0
    R: float = 15.0
    plane_tolerance: float | None = None
    friction: float = 0.5
    min_depth: float = 0.01
    grid_step: float = 0.02
    grid_margin: float = 0.06
    max_orientations: int = 8
    starts: int = 4
    position_bound: float = 0.03
    quaternion_bound: float = 0.5
    clearance_margin: float | None = 0.01
    inner_clearance: float = 0.003
    max_iterations: int = 60
    max_evaluations: int = 60
    tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if not 0.0 <= self.w <= 1.0:
            raise ValueError(f"w must lie in [0, 1], got {self.w}")
        positive = {
            "beta": self.beta,
            "grid_step": self.grid_step,
            "position_bound": self.position_bound,
            "quaternion_bound": self.quaternion_bound,
        }
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be positive, got {value}")
        nonnegative = {
            "R": self.R,
            "grid_margin": self.grid_margin,
            "inner_clearance": self.inner_clearance,
            "min_depth": self.min_depth,
            "friction": self.friction,
            "clearance_margin": 0.0 if self.clearance_margin is None else self.clearance_margin,
        }
        for key, value in nonnegative.items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{key} must not be negative, got {value}")
        counts = {
            "starts": self.starts,
            "max_orientations": self.max_orientations,
            "max_iterations": self.max_iterations,
            "max_evaluations": self.max_evaluations,
        }
        for key, value in counts.items():
            if value < 1:
                raise ValueError(f"{key} must be at least 1, got {value}")


def _cell_index(
    points: FloatArray, origin: FloatArray, cell: float, dims: NDArray[np.int64]
) -> NDArray[np.int64]:
    """The linear cell number of each point (m, 3) in a lattice of cubes of side ``cell``."""
    c = np.clip(((points - origin) / cell).astype(np.int64), 0, dims - 1)
    return np.asarray((c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class SampleCells:
    """Surface samples sorted into cubic cells of side ``cell``, so that the samples in a box
    are those of a block of cells.

    Attributes
    ----------
    points : ndarray, shape (m, 3)
        The samples, in cell order.
    normals : ndarray, shape (m, 3)
        Their outward unit normals.
    starts : ndarray, shape (c + 1,)
        Cell ``k`` holds ``points[starts[k]:starts[k + 1]]``.
    origin : ndarray, shape (3,)
    cell : float
    dims : ndarray, shape (3,), int
    """

    points: FloatArray
    normals: FloatArray
    starts: NDArray[np.int64]
    origin: FloatArray
    cell: float
    dims: NDArray[np.int64]

    @classmethod
    def build(
        cls,
        points: FloatArray,
        normals: FloatArray,
        cell: float = 0.02,
        max_cells: int = 2_000_000,
    ) -> SampleCells:
        """Sort ``points`` (m, 3) and their ``normals`` (m, 3) into cells of side at least
        ``cell`` (more where the points' bounding box would need over ``max_cells`` cells)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        lo = points.min(axis=0) if len(points) else np.zeros(3)
        span = (points.max(axis=0) - lo) if len(points) else np.zeros(3)
        side = max(cell, float(np.prod(span + cell) / max_cells) ** (1 / 3))
        dims = np.maximum(np.ceil((span + 1e-12) / side).astype(np.int64), 1)
        key = _cell_index(points, lo, side, dims)
        order = np.argsort(key, kind="stable")
        starts = np.searchsorted(key[order], np.arange(int(np.prod(dims)) + 1))
        return cls(
            np.ascontiguousarray(points[order]),
            np.ascontiguousarray(normals[order]),
            starts.astype(np.int64),
            lo,
            side,
            dims,
        )


#: a batch is evaluated on a thread for every this many poses, up to one per CPU
_PARALLEL_FROM = 8


def _pose_terms(
    cells: SampleCells,
    R: FloatArray,
    t: FloatArray,
    centres: FloatArray,
    halves: FloatArray,
    params: FloatArray,
) -> FloatArray:
    """Per pose ``k`` (rotation ``R[k]``, TCP ``t[k]``), shape (m, 10), with ``params`` =
    ``[half_open, half_length, half_width, plane_tol, margin_outer, margin_inner, cap, soft,
    band]``:

    0. the weight of the samples in the gripper (their number when ``soft`` is 0, else each
       weighted by ramps of width ``soft`` across the region's faces);
    1, 2. the mean y and z of their projections (TCP frame);
    3. ``outer``: the smallest slack of a sample against the palm, and against a finger from
       outside its inner face: ``max_a(e_a - margin_outer)`` over the axes a, where ``e_a`` is
       how far the sample lies beyond the box's face along a (negative inside the box);
    4. ``inner``: the same against a finger from its inner side, the inner face needing only
       ``margin_inner``: ``max(e_x - margin_outer, e_z - margin_outer, e_y - margin_inner)``;
    5. ``room``: the smallest gap ``e_y`` between a finger's inner face and a sample in front
       of it (within ``margin_outer`` of the finger's x and z extent): the largest inner margin
       the pose keeps;
    6, 7. the lowest and highest y of the samples in the fingers' footprint (``|x| <=
       half_width``, ``|z| <= half_length``) between their outer faces: where the part that the
       fingers would close on lies;
    8. ``depth``: how far the part reaches into the closing region from the fingertips, the
       largest ``half_length - z`` of a sample in it (0 where none is);
    9. ``grip``: how squarely the surface faces each finger where the closing finger meets the
       part (at 6 and 7): the cosine between the surface's outward normal and the direction
       the finger closes from, the best of the samples within two ``band`` of the part's
       extreme (the extreme's own always among them), the worse of the two fingers (-1 where
       there is no part).

    A pose keeps its margins where ``outer`` and ``inner`` are not negative. Only samples within
    ``cap`` of the gripper's bounding box count: slacks are capped at ``cap - margin_outer``,
    the room at ``cap`` (``cap`` at least the outer margin and the plane tolerance). Each pose
    looks only at the cells (sides ``cell``) that the grown box's bounding box in the object
    frame overlaps.
    """
    m = len(R)
    out = np.empty((m, 10))
    kernel = pose_kernels().pose_terms
    args = (
        *(cells.points, cells.normals, cells.starts, cells.origin, float(cells.cell), cells.dims),
        *(np.ascontiguousarray(a, dtype=np.float64) for a in (R, t, centres, halves, params)),
        out,
    )
    count = min(threads.available(), m // _PARALLEL_FROM)
    if count <= 1:
        kernel(*args, 0, m)
        return out
    # the poses' costs differ (a pose near the surface meets many samples): a few parts a
    # thread, so that none waits long for the last
    bounds = np.linspace(0, m, min(4 * count, m) + 1).astype(int)
    parts = [(int(lo), int(hi)) for lo, hi in itertools.pairwise(bounds)]
    list(_pool(count).map(lambda part: kernel(*args, *part), parts))
    return out


@functools.cache
def pose_kernels() -> ModuleType:
    """The kernels of :func:`_pose_terms`: compiled ahead of time
    (:data:`demo2robot.compiled.GRASP`, imported in milliseconds, built on first use), or
    numba's just-in-time ones (:mod:`demo2robot.grasp.kernels`: about a second to import and
    load in each process) where they cannot be built; the same sums."""
    module = compiled.load(compiled.GRASP)
    if module is not None:
        return module
    from demo2robot.grasp import kernels

    return kernels


@functools.cache
def _pool(count: int) -> ThreadPoolExecutor:
    """A pool of ``count`` threads for :func:`_pose_terms`, kept for the process."""
    return ThreadPoolExecutor(max_workers=count, thread_name_prefix="demo2robot-grasp")


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The objective's parts at a batch of poses, each of shape (m,).

    Attributes
    ----------
    psi, d_g, d_d : ndarray
        Eq. 9, 10 and 5.
    in_gripper : ndarray of bool
    outer, inner : ndarray
        Slack of the surface samples against the open gripper grown by its margins, metres:
        ``outer`` against the palm and the fingers' outer, back, tip and side faces (grown by
        ``clearance_margin``), ``inner`` against the fingers' inner faces (grown by
        ``inner_clearance``). A pose keeps its margins where both are not negative; a gripper
        buried in the solid has a negative ``outer``.
    room : ndarray
        The smallest gap between a finger's inner face and the surface in front of it: the
        largest inner margin the pose could keep.
    depth : ndarray
        How far the part reaches between the fingers from their tips (0 where nothing is in
        the closing region).
    grip : ndarray
        Where each closing finger meets the part, the cosine between the surface's outward
        normal and the direction the finger comes from (1: square on), the worse of the two
        fingers; -1 where nothing is between the fingers.
    part_y : ndarray, shape (m, 2)
        The lowest and highest y (TCP frame) of the surface in the fingers' footprint between
        their outer faces (``inf``, ``-inf`` where there is none): the part they close on.
    """

    psi: FloatArray
    d_g: FloatArray
    d_d: FloatArray
    in_gripper: NDArray[np.bool_]
    outer: FloatArray
    inner: FloatArray
    room: FloatArray
    depth: FloatArray
    grip: FloatArray
    part_y: FloatArray

    @property
    def clearance(self) -> FloatArray:
        """``min(outer, inner)``: not negative where the pose keeps every margin."""
        return np.minimum(self.outer, self.inner)


def demonstrated_grasps(hand: Trajectory, obj: Trajectory, labels: Sequence[str]) -> SE3:
    """``X_G`` of eq. 4: ``T_object_hand = T_world_object^-1 T_world_hand`` at every frame
    labelled ``manipulation`` of a corrected pair on one timeline."""
    manipulation = np.asarray(labels) == MANIPULATION
    return obj.poses[manipulation].inv() @ hand.poses[manipulation]


def load_demonstrated_grasps(folders: Sequence[str | Path]) -> SE3:
    """``X_G`` (eq. 4) of several corrected demonstrations of one object: ``T_object_hand``
    at every manipulation frame of the outputs of ``demo2robot correct`` in ``folders``.

    Raises
    ------
    InputError
        If a folder is not such an output or has no manipulation frame.
    """
    parts = []
    for folder in folders:
        hand, obj, labels = read_corrected(folder)
        grasps = demonstrated_grasps(hand, obj, labels)
        if len(grasps) == 0:
            raise InputError("no manipulation frame in segments.csv", Path(folder) / "segments.csv")
        parts.append(grasps)
    if not parts:
        raise InputError("no demonstration folder given")
    return SE3.concatenate(parts)


def _as_unit_quaternions(quat_xyzw: FloatArray) -> FloatArray:
    q = np.asarray(quat_xyzw, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def pose_distance(
    position: FloatArray, quat_xyzw: FloatArray, reference: SE3, beta: float
) -> FloatArray:
    """``|p - p_G| + beta (1 - <q, q_G>^2)`` of every pose against every reference.

    Parameters
    ----------
    position : ndarray, shape (m, 3)
    quat_xyzw : ndarray, shape (m, 4), unit
    reference : SE3, length g

    Returns
    -------
    ndarray, shape (m, g)
    """
    qg = reference.quat_xyzw
    d_t = np.linalg.norm(position[:, None, :] - reference.translation[None, :, :], axis=2)
    d_r = 1.0 - (quat_xyzw @ qg.T) ** 2
    return np.asarray(d_t + beta * d_r, dtype=np.float64)


def demonstration_distance(
    position: FloatArray, quat_xyzw: FloatArray, demonstrated: SE3, beta: float
) -> FloatArray:
    """``d_d`` (eq. 5) of each pose, shape (m,), in chunks to bound the memory."""
    out = np.empty(len(position))
    chunk = max(1, 2_000_000 // max(len(demonstrated), 1))
    for a in range(0, len(position), chunk):
        out[a : a + chunk] = pose_distance(
            position[a : a + chunk], quat_xyzw[a : a + chunk], demonstrated, beta
        ).mean(axis=1)
    return out


def _flange_poses(
    position: FloatArray, q: FloatArray, R: FloatArray, gripper: GripperSpec
) -> tuple[FloatArray, FloatArray]:
    """Positions and unit quaternions of the gripper frame for TCP poses ``(position, q)``
    (``R`` the rotation matrices of ``q``): ``T_object_tcp · T_tcp_flange``, or the TCP
    itself when the spec has no flange."""
    if gripper.tcp_in_flange is None:
        return position, q
    back = gripper.tcp_in_flange.inv()
    p = position + np.einsum("mij,j->mi", R, back.translation[0])
    if np.array_equal(back.rotation[0], np.eye(3)):  # a flange along the approach: same turn
        return p, q
    return p, Rotation.from_matrix(R @ back.rotation[0]).as_quat()


def margins(options: GraspOptions, model: ObjectModel) -> tuple[float, float]:
    """The outer and the inner clearance margin of ``options`` for ``model``, metres."""
    outer = model.spacing if options.clearance_margin is None else options.clearance_margin
    return outer, options.inner_clearance


def evaluate(
    position: FloatArray,
    quat_xyzw: FloatArray,
    model: ObjectModel,
    gripper: GripperSpec,
    demonstrated: SE3,
    options: GraspOptions,
    candidates: SE3 | None = None,
    cells: SampleCells | None = None,
    soft: float = 0.0,
) -> Evaluation:
    """The objective at poses ``(position, quat_xyzw)`` (shapes (m, 3), (m, 4)) in the
    object frame.

    ``cells`` replaces the model's surface samples (a subset near the poses, say, sorted by
    :meth:`SampleCells.build`, which is worth doing once for many calls); ``soft`` > 0
    relaxes the in-gripper test to ramps of that width, so that ``d_g`` is continuous for a
    local optimiser (0, the paper's hard test, by default).
    """
    position = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    q = _as_unit_quaternions(np.asarray(quat_xyzw).reshape(-1, 4))
    R = np.ascontiguousarray(Rotation.from_quat(q).as_matrix())
    centres, halves = gripper.boxes()
    tol = plane_tolerance(options, gripper)
    margin_outer, margin_inner = margins(options, model)
    if cells is None:
        cells = SampleCells.build(model.points, model.normals)
    params = [
        gripper.max_opening / 2,
        gripper.finger_length / 2,
        gripper.finger_width / 2,
        tol,
        margin_outer,
        margin_inner,
        sample_cap(gripper, options, model),
        soft,
        model.spacing,
    ]
    terms = _pose_terms(cells, R, position, centres, halves, np.array(params))
    weight, mean_y, mean_z, outer = terms[:, 0], terms[:, 1], terms[:, 2], terms[:, 3]
    in_gripper = weight > 0
    # a gripper wholly inside a solid touches no surface: its boxes' centres tell
    world_centres = np.einsum("mij,bj->mbi", R, centres) + position[:, None, :]
    # (only where the samples leave the pose clear: a pose they already block stays blocked)
    clear = np.flatnonzero(outer >= 0)
    inside = model.inside(world_centres[clear].reshape(-1, 3)).reshape(len(clear), len(centres))
    buried = clear[inside.any(axis=1)]
    outer = outer.copy()
    outer[buried] = -np.abs(outer[buried]) - margin_outer
    if candidates is not None:
        d_g = pose_distance(position, q, candidates, options.beta).min(axis=1)
    else:
        d_g = np.hypot(mean_y, mean_z)
        if not in_gripper.all():
            out = ~in_gripper
            nearest, _ = model.face_tree.query(position[out])
            d_g[out] = nearest + options.R
    # eq. 10 scores the TCP, x · x^t; eq. 5 compares the gripper's own frame x with the hand:
    # the frame the robot commands (the flange), where the spec gives one
    frame_p, frame_q = _flange_poses(position, q, R, gripper)
    d_d = demonstration_distance(frame_p, frame_q, demonstrated, options.beta)
    psi = options.w * d_g + (1.0 - options.w) * d_d
    return Evaluation(
        psi,
        d_g,
        d_d,
        in_gripper,
        outer,
        terms[:, 4].copy(),
        terms[:, 5].copy(),
        terms[:, 8].copy(),
        terms[:, 9].copy(),
        terms[:, 6:8].copy(),
    )


def plane_tolerance(options: GraspOptions, gripper: GripperSpec) -> float:
    """How far from the gripper plane a sample counts as in the gripper, metres."""
    if options.plane_tolerance is None:
        return gripper.finger_width / 2
    return options.plane_tolerance


#: how far beyond the outer margin a sample still counts towards a pose's slacks, metres
SLACK_RANGE = 0.01


def sample_cap(gripper: GripperSpec, options: GraspOptions, model: ObjectModel) -> float:
    """How far from the gripper's bounding box a sample can matter to a pose's terms: the
    larger of the outer margin and the plane tolerance, plus :data:`SLACK_RANGE`."""
    margin_outer, _ = margins(options, model)
    return max(margin_outer, plane_tolerance(options, gripper)) + SLACK_RANGE


def gripper_collision_objects(gripper: GripperSpec) -> list[tuple[fcl.Box, FloatArray]]:
    """The open gripper's boxes as fcl geometries with their centres in the TCP frame."""
    centres, halves = gripper.boxes()
    return [(fcl.Box(*(2 * h)), c) for c, h in zip(centres, halves, strict=True)]


def surface_distance(model: ObjectModel, gripper: GripperSpec, pose: SE3) -> float:
    """The smallest distance of the open gripper's boxes at ``pose`` to the mesh's surface,
    metres (fcl; 0 where they touch it): the clearance of a pose :func:`collides` clears (a
    gripper buried in the solid is far from the surface too)."""
    R, t = pose.rotation[0], pose.translation[0]
    request = fcl.DistanceRequest()
    nearest = math.inf
    for box, centre in gripper_collision_objects(gripper):
        obj = fcl.CollisionObject(box, fcl.Transform(R, R @ centre + t))
        d = fcl.distance(obj, model.collision_object, request, fcl.DistanceResult())
        nearest = min(nearest, max(float(d), 0.0))
    return nearest


def collides(model: ObjectModel, gripper: GripperSpec, pose: SE3) -> bool:
    """Whether the open gripper at ``pose`` (``T_object_tcp``, length 1) intersects the mesh,
    exactly (fcl, box against the mesh's BVH)."""
    R, t = pose.rotation[0], pose.translation[0]
    centres, _ = gripper.boxes()
    if model.inside(centres @ R.T + t).any():
        return True  # wholly inside the solid, where fcl sees no triangle
    request = fcl.CollisionRequest()
    for box, centre in gripper_collision_objects(gripper):
        obj = fcl.CollisionObject(box, fcl.Transform(R, R @ centre + t))
        if fcl.collide(obj, model.collision_object, request, fcl.CollisionResult()):
            return True
    return False
