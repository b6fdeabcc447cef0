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
* ``clearance``: the smallest signed distance of a surface sample to the open gripper's boxes
  (negative inside one, and negative when a box's centre is inside the solid), a continuous
  stand-in for the collision constraint that :func:`collides` then checks exactly.

Given candidate grasps from a planner (``candidates``), ``d_g`` becomes the distance to the
closest one, measured like ``d_d`` (the paper's last paragraph of §V-A).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import fcl
import numpy as np
from numba import njit, prange
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot.grasp.gripper import GripperSpec
from demo2robot.grasp.objects import ObjectModel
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
        None: the finger thickness.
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
        Distance the samples must keep from the open gripper's boxes, metres (None: the
        sample spacing, the least that makes up for a box edge passing between samples). The
        default, 1 cm, also leaves room for the millimetres by which a compliant arm strays
        from its commanded path on the way in: with the spacing alone (3 mm), a simulated
        drawer grasp was brushed by a finger during the reach. The result is checked exactly
        against the mesh as well.
    max_iterations : int
        Iterations of each local refinement (SLSQP).
    max_evaluations : int
        Objective evaluations per refinement (a gradient's batch counts once); past them the
        best feasible point evaluated is taken.
    tolerance : float
        SLSQP's precision goal for the objective (``ftol``). Finer goals than the objective's
        resolution (the sample spacing) only make SLSQP's line search thrash.
    """

    w: float = 0.5
    beta: float = 10.0
    R: float = 15.0
    plane_tolerance: float | None = None
    grid_step: float = 0.02
    grid_margin: float = 0.06
    max_orientations: int = 8
    starts: int = 4
    position_bound: float = 0.03
    quaternion_bound: float = 0.5
    clearance_margin: float | None = 0.01
    max_iterations: int = 60
    max_evaluations: int = 120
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
        if self.R < 0 or self.grid_margin < 0:
            raise ValueError("R and grid_margin must not be negative")
        counts = {
            "starts": self.starts,
            "max_orientations": self.max_orientations,
            "max_iterations": self.max_iterations,
            "max_evaluations": self.max_evaluations,
        }
        for key, value in counts.items():
            if value < 1:
                raise ValueError(f"{key} must be at least 1, got {value}")


@njit(cache=True)
def _ramp(u, width):
    """1 inside (``u > 0``), 0 outside; with ``width > 0`` a linear ramp of that width."""
    if width <= 0.0:
        return 1.0 if u > 0.0 else 0.0
    return min(max(u / width + 0.5, 0.0), 1.0)


@njit(cache=True, parallel=True)
def _in_gripper_and_clearance(
    points,
    centre,
    first,
    last,
    R,
    t,
    half_open,
    half_length,
    plane_tol,
    centres,
    halves,
    reach,
    soft,
):
    """Per pose ``k``: the weight of the samples in the gripper (their number when ``soft`` is
    0, else each weighted by ramps of width ``soft`` across the region's faces), the mean y and
    z of their projections (TCP frame), and the clearance of the samples to the gripper boxes
    (capped at ``reach``).

    The poses come in groups ``first[g]:last[g]`` at (nearly) one position ``centre[g]``: each
    group first gathers the samples within ``reach`` (plus its spread) of that position, its
    poses (the grid's orientations, a gradient's steps) then look at those only.
    """
    m, n, groups = R.shape[0], points.shape[0], centre.shape[0]
    weight = np.zeros(m)
    mean_y = np.zeros(m)
    mean_z = np.zeros(m)
    clearance = np.full(m, reach)
    reach2 = reach * reach
    for g in prange(groups):
        spread = 0.0
        for k in range(first[g], last[g]):
            e0, e1, e2 = t[k, 0] - centre[g, 0], t[k, 1] - centre[g, 1], t[k, 2] - centre[g, 2]
            spread = max(spread, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2))
        r2 = (reach + spread) ** 2
        near = np.empty(n, dtype=np.int64)
        count = 0
        for i in range(n):
            d0 = points[i, 0] - centre[g, 0]
            d1 = points[i, 1] - centre[g, 1]
            d2 = points[i, 2] - centre[g, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 <= r2:
                near[count] = i
                count += 1
        for k in range(first[g], last[g]):
            sy = 0.0
            sz = 0.0
            sw = 0.0
            best = reach
            for j in range(count):
                i = near[j]
                d0 = points[i, 0] - t[k, 0]
                d1 = points[i, 1] - t[k, 1]
                d2 = points[i, 2] - t[k, 2]
                if d0 * d0 + d1 * d1 + d2 * d2 > reach2:
                    continue
                # q = R' (p - t)
                x = R[k, 0, 0] * d0 + R[k, 1, 0] * d1 + R[k, 2, 0] * d2
                y = R[k, 0, 1] * d0 + R[k, 1, 1] * d1 + R[k, 2, 1] * d2
                z = R[k, 0, 2] * d0 + R[k, 1, 2] * d1 + R[k, 2, 2] * d2
                wi = _ramp(half_open - abs(y), soft)
                if wi > 0.0:
                    wi *= _ramp(half_length - abs(z), soft) * _ramp(plane_tol - abs(x), soft)
                    sw += wi
                    sy += wi * y
                    sz += wi * z
                for b in range(centres.shape[0]):
                    ex = abs(x - centres[b, 0]) - halves[b, 0]
                    ey = abs(y - centres[b, 1]) - halves[b, 1]
                    ez = abs(z - centres[b, 2]) - halves[b, 2]
                    inside = max(ex, max(ey, ez))
                    if inside < 0.0:
                        sd = inside
                    else:
                        ox, oy, oz = max(ex, 0.0), max(ey, 0.0), max(ez, 0.0)
                        sd = math.sqrt(ox * ox + oy * oy + oz * oz)
                    best = min(best, sd)
            weight[k] = sw
            if sw > 0.0:
                mean_y[k] = sy / sw
                mean_z[k] = sz / sw
            clearance[k] = best
    return weight, mean_y, mean_z, clearance


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The objective's parts at a batch of poses, each of shape (m,)."""

    psi: FloatArray
    d_g: FloatArray
    d_d: FloatArray
    in_gripper: NDArray[np.bool_]
    clearance: FloatArray


def demonstrated_grasps(hand: Trajectory, obj: Trajectory, labels: Sequence[str]) -> SE3:
    """``X_G`` of eq. 4: ``T_object_hand = T_world_object^-1 T_world_hand`` at every frame
    labelled ``manipulation`` of a corrected pair on one timeline."""
    manipulation = np.asarray(labels) == MANIPULATION
    return obj.poses[manipulation].inv() @ hand.poses[manipulation]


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
    return p, Rotation.from_matrix(R @ back.rotation[0]).as_quat()


def evaluate(
    position: FloatArray,
    quat_xyzw: FloatArray,
    model: ObjectModel,
    gripper: GripperSpec,
    demonstrated: SE3,
    options: GraspOptions,
    candidates: SE3 | None = None,
    points: FloatArray | None = None,
    soft: float = 0.0,
) -> Evaluation:
    """The objective at poses ``(position, quat_xyzw)`` (shapes (m, 3), (m, 4)) in the
    object frame.

    ``points`` replaces the model's surface samples (a subset near the poses, say); ``soft``
    > 0 relaxes the in-gripper test to ramps of that width, so that ``d_g`` is continuous for a
    local optimiser (0, the paper's hard test, by default).
    """
    position = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    q = _as_unit_quaternions(np.asarray(quat_xyzw).reshape(-1, 4))
    R = np.ascontiguousarray(Rotation.from_quat(q).as_matrix())
    centres, halves = gripper.boxes()
    tol = gripper.finger_thickness if options.plane_tolerance is None else options.plane_tolerance
    reach = gripper.reach + max(tol, 0.0)
    # group the poses by position (the grid's orientations share one), rounded to 1 mm so
    # that a gradient's steps share one too
    _, group = np.unique(np.round(position, 3), axis=0, return_inverse=True)
    group = group.ravel()
    order = np.argsort(group, kind="stable")
    bounds = np.flatnonzero(np.diff(group[order])) + 1
    first = np.concatenate([[0], bounds]).astype(np.int64)
    last = np.concatenate([bounds, [len(order)]]).astype(np.int64)
    centre = np.ascontiguousarray(position[order][first])
    R_sorted = np.ascontiguousarray(R[order])
    weight, mean_y, mean_z, clearance = np.empty((4, len(position)))
    weight[order], mean_y[order], mean_z[order], clearance[order] = _in_gripper_and_clearance(
        np.ascontiguousarray(model.points if points is None else points, dtype=np.float64),
        centre,
        first,
        last,
        R_sorted,
        np.ascontiguousarray(position[order]),
        gripper.max_opening / 2,
        gripper.finger_length / 2,
        tol,
        centres,
        halves,
        reach,
        soft,
    )
    in_gripper = weight > 0
    # a gripper wholly inside a solid touches no surface: its boxes' centres tell
    world_centres = np.einsum("mij,bj->mbi", R, centres) + position[:, None, :]
    buried = model.inside(world_centres.reshape(-1, 3)).reshape(len(position), -1).any(axis=1)
    clearance = np.where(buried, -np.abs(clearance), clearance)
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
    return Evaluation(psi, d_g, d_d, in_gripper, clearance)


def gripper_collision_objects(gripper: GripperSpec) -> list[tuple[fcl.Box, FloatArray]]:
    """The open gripper's boxes as fcl geometries with their centres in the TCP frame."""
    centres, halves = gripper.boxes()
    return [(fcl.Box(*(2 * h)), c) for c, h in zip(centres, halves, strict=True)]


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
