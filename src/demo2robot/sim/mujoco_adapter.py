"""Every MuJoCo convention in one place.

MuJoCo stores quaternions as ``(w, x, y, z)``; demo2robot as ``(x, y, z, w)`` (DESIGN.md).
MJCF angles are degrees unless the compiler says otherwise: every scene this package writes
says ``angle="radian"``. Nothing outside this module converts a quaternion for MuJoCo or reads
MuJoCo's arrays directly.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from demo2robot.se3 import SE3

FloatArray = NDArray[np.float64]

#: the compiler line of every scene: radians, limits from ranges
COMPILER = '<compiler angle="radian" autolimits="true"/>'


def xyzw_to_wxyz(q: ArrayLike) -> FloatArray:
    """``(x, y, z, w)`` -> MuJoCo's ``(w, x, y, z)``, shape (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def wxyz_to_xyzw(q: ArrayLike) -> FloatArray:
    """MuJoCo's ``(w, x, y, z)`` -> ``(x, y, z, w)``, shape (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def mjcf_pose(pose: SE3) -> str:
    """``pos="..." quat="..."`` attributes of an MJCF element for a pose (length 1), to full
    double precision (9 digits left 1e-9 of error in a chain of links)."""
    p = " ".join(repr(float(v)) for v in pose.translation[0])
    q = " ".join(repr(float(v)) for v in xyzw_to_wxyz(pose.quat_xyzw[0]))
    return f'pos="{p}" quat="{q}"'


def body_pose(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> SE3:
    """World pose of a body (after ``mj_forward`` or a step), length 1."""
    b = data.body(name)
    return SE3.from_pos_quat(np.array(b.xpos), wxyz_to_xyzw(np.array(b.xquat)))


def site_pose(data: mujoco.MjData, site: int | str) -> SE3:
    """World pose of a site, by id or name (after ``mj_forward`` or a step), length 1."""
    s = data.site(site)
    return SE3(np.array(s.xmat, dtype=np.float64).reshape(3, 3), np.array(s.xpos))


def body_velocity(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> FloatArray:
    """A body's spatial velocity in world-aligned axes, ``(wx, wy, wz, vx, vy, vz)``, the
    linear part at its centre of mass, shape (6,)."""
    out = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body(name).id, out, 0)
    return out


def joint_position(data: mujoco.MjData, name: str) -> float:
    """A hinge's angle or a slide's displacement."""
    return float(data.joint(name).qpos[0])


def geom_names(model: mujoco.MjModel) -> list[str]:
    """Every geom's name by its id (``""`` for a geom without one)."""
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or "" for i in range(model.ngeom)]


def contact_geoms(data: mujoco.MjData) -> NDArray[np.int32]:
    """The geom ids of every contact, shape (ncon, 2) (see :func:`geom_names`)."""
    return np.asarray(data.contact.geom[: data.ncon])
