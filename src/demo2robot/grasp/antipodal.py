"""A simple antipodal grasp sampler: a set of candidate grasps from the mesh alone.

The paper's alternative to a quality function (§V-A, last paragraph) is the distance to the
closest of a set of good grasps from a grasp planner. This sampler produces such a set: pairs
of surface samples whose normals face each other and the line between them within a friction
cone, no wider apart than the gripper opens; the TCP midway, closing along the pair, the
approach turned about the closing axis in a few steps; kept when the open gripper is collision
free there.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from demo2robot.grasp.gripper import GripperSpec
from demo2robot.grasp.objects import ObjectModel
from demo2robot.grasp.quality import GraspOptions, collides, evaluate
from demo2robot.se3 import SE3

FloatArray = NDArray[np.float64]


def _perpendicular(v: FloatArray) -> FloatArray:
    """A unit vector perpendicular to the unit vector ``v``."""
    other = np.array([1.0, 0.0, 0.0]) if abs(v[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(v, other)
    return np.asarray(u / np.linalg.norm(u), dtype=np.float64)


def sample_antipodal(
    model: ObjectModel,
    gripper: GripperSpec,
    count: int = 100,
    friction: float = 0.4,
    approaches: int = 8,
    seed: int = 0,
    max_pairs: int | None = None,
) -> SE3:
    """Up to ``count`` collision-free antipodal grasps ``T_object_tcp``.

    Parameters
    ----------
    model : ObjectModel
    gripper : GripperSpec
    count : int
        Grasps wanted.
    friction : float
        Friction coefficient: the line between the contacts must lie within ``atan(friction)``
        of both inward normals.
    approaches : int
        Approach directions tried per contact pair, evenly about the closing axis.
    seed : int
    max_pairs : int, optional
        Contact pairs to try at most (default ``20 * count``).

    Returns
    -------
    SE3
        The grasps found, possibly fewer than ``count`` (none for an object that no
        contact pair fits).
    """
    rng = np.random.default_rng(seed)
    cos_cone = np.cos(np.arctan(friction))
    width = gripper.max_opening
    tried = 0
    limit = max_pairs if max_pairs is not None else 20 * count
    found_R: list[FloatArray] = []
    found_t: list[FloatArray] = []
    P, N = model.points, model.normals
    # every face of the open gripper keeps a sample spacing from the surface
    options = GraspOptions(clearance_margin=model.spacing, inner_clearance=model.spacing)
    demo = SE3.identity(1)  # d_d is not needed here; evaluate() wants a reference
    while len(found_t) < count and tried < limit:
        i = int(rng.integers(len(P)))
        tried += 1
        near = np.asarray(model.sample_tree.query_ball_point(P[i], width), dtype=np.intp)
        d = P[near] - P[i]
        dist = np.linalg.norm(d, axis=1)
        ok = dist > 2 * model.spacing
        if not ok.any():
            continue
        u = d[ok] / dist[ok, None]
        # the pair's line within the cone of both inward normals: -n_i and -n_j
        good = (u @ -N[i] >= cos_cone) & (np.einsum("ij,ij->i", -u, -N[near[ok]]) >= cos_cone)
        if not good.any():
            continue
        j = near[ok][good][int(np.argmax((u @ -N[i])[good]))]
        y = P[j] - P[i]
        y /= np.linalg.norm(y)
        centre = 0.5 * (P[i] + P[j])
        z0 = _perpendicular(y)
        angles = rng.uniform(0, 2 * np.pi) + np.arange(approaches) * 2 * np.pi / approaches
        Rs = []
        for a in angles:
            z = np.cos(a) * z0 + np.sin(a) * np.cross(y, z0)
            Rs.append(np.stack([np.cross(y, z), y, z], axis=1))
        R = np.array(Rs)
        poses = SE3(R, np.repeat(centre[None], approaches, axis=0))
        ev = evaluate(poses.translation, poses.quat_xyzw, model, gripper, demo, options)
        for k in np.flatnonzero(ev.clearance >= 0):
            if not collides(model, gripper, poses[int(k)]):
                found_R.append(R[k])
                found_t.append(centre)
                break
    if not found_t:
        return SE3(np.zeros((0, 3, 3)), np.zeros((0, 3)))
    return SE3(np.array(found_R), np.array(found_t))
