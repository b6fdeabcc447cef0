"""Arm models: the built-in Franka Panda, a user's MJCF or URDF, and forward kinematics.

Every arm is a :class:`mujoco.MjModel` whose world frame is the arm's **base frame**; the base
stands at :attr:`Robot.base_pose` in the world (``T_world_base``). The arm's joints are the
hinge and slide joints on the kinematic path from the root to the flange, in that order. The
mounted gripper's TCP is a site on the flange's body at ``T_flange_tcp``
(:attr:`Robot.tcp_in_flange`), so that ``T_base_tcp = T_base_flange · T_flange_tcp`` and
``T_world_tcp = T_world_base · T_base_tcp``.

Choices (see :func:`load_robot`):

* URDF is read with MuJoCo's own URDF importer, with static-body fusion switched off
  (``MjSpec.compiler.fusestatic = False``): links on fixed joints, such as ``tool0``, stay bodies
  and can be named as the flange.
* A robot description whose mesh files cannot be found is bad input: :class:`InputError`
  naming the first missing file (no primitive stand-ins are made up).
* Velocity limits: the ``velocity_limits`` keyword if given; else, for URDF, each joint's
  ``<limit velocity="..."/>``. MJCF has no velocity-limit attribute, so an MJCF arm needs the
  keyword (an :class:`InputError` says so otherwise). A URDF joint without a positive velocity
  limit is an error too.
* Position limits: the model's joint ranges; a hinge without one (a URDF ``continuous`` joint)
  gets ``[-2 pi, 2 pi]``, written into the model so that the IK enforces it too. A slide joint
  without a range is an error.
* Rest posture (the IK's posture target and first start): Franka's "ready" pose for the
  ``panda``; for other arms the ``rest`` keyword, else an MJCF's keyframe ``home`` (or its
  first keyframe), else zero clipped into each joint's range.
"""

from __future__ import annotations

import itertools
import logging
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from demo2robot.errors import InputError
from demo2robot.grasp.gripper import DEFAULT_GRIPPER, GripperSpec, load_gripper
from demo2robot.se3 import SE3
from demo2robot.sim.mujoco_adapter import COMPILER, mjcf_pose, wxyz_to_xyzw, xyzw_to_wxyz

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: the name of the built-in arm
PANDA = "panda"

# Franka Emika Panda, modified Denavit-Hartenberg parameters (Craig's convention), per row
# (a_{i-1}, d_i, alpha_{i-1}) for joints 1..7 and the flange, and the joint limits, from
# Franka's "Robot and interface specifications" / "Control parameters" documentation
# (frankaemika.github.io/docs/control_parameters.html). Each joint's frame is
# T_{i-1,i} = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i).
PANDA_DH: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
#: the flange row (a, d, alpha) after joint 7
PANDA_FLANGE_DH = (0.0, 0.107, 0.0)
#: position limits, rad
PANDA_Q_MIN = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
PANDA_Q_MAX = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
#: velocity limits, rad/s
PANDA_DQ_MAX = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
#: Franka's "ready" pose, the built-in arm's rest posture, rad
PANDA_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)

# Capsules roughly the size of the real links, per joint body: (radius of the housing along
# the joint's own axis at the body's origin, 0 for none; its half length; radius of the link's
# column along d_i and of its offset along a). The pitch joints 2, 4, 6 and joint 7 have their
# motor housing at the DH origin; the roll joints 1, 3, 5 are columns (base, upper arm,
# forearm) ending short of the housings they join.
_PANDA_LINK_SIZES = (
    (0.0, 0.0, 0.060),
    (0.060, 0.060, 0.060),
    (0.0, 0.0, 0.060),
    (0.055, 0.055, 0.055),
    (0.0, 0.0, 0.042),
    (0.050, 0.045, 0.045),
    (0.045, 0.030, 0.040),
)
# a column along d_i starts this far past the joint before and ends this far short of its own
_COLUMN_START_GAP = 0.11
_COLUMN_END_GAP = 0.07

#: position range given to hinges without one (continuous joints), rad
UNLIMITED_HINGE_RANGE = (-2 * math.pi, 2 * math.pi)

#: names of the sites this module adds to a model
FLANGE_SITE = "flange"
TCP_SITE = "tcp"
#: the keyframe of a user's MJCF taken as the rest posture (else its first keyframe)
HOME_KEY = "home"


@dataclass(frozen=True, eq=False)
class Robot:
    """A fixed-base arm with a mounted gripper.

    Attributes
    ----------
    model : mujoco.MjModel
        The arm; its world frame is the base frame. It has a site named :attr:`tcp_site`.
    joint_names : tuple of str, length n
        The arm's joints, root to flange (the columns of every joint array).
    position_limits : ndarray, shape (n, 2)
        ``[lower, upper]`` per joint, rad (m for slide joints).
    velocity_limits : ndarray, shape (n,)
        Largest speed per joint, rad/s (m/s).
    flange : str
        Name of the flange frame in the model (a body or a site, see :attr:`flange_type`).
    flange_type : str
        ``"body"`` or ``"site"``.
    tcp_in_flange : SE3, length 1
        ``T_flange_tcp``.
    base_pose : SE3, length 1
        ``T_world_base``.
    source : str
        ``"panda"`` or the robot file's path as given.
    gripper : str
        Name of the mounted gripper spec.
    rest : ndarray, shape (n,)
        Rest posture, rad: the IK's posture target and first start.
    qpos_indices : ndarray of int, shape (n,)
        Each joint's address in ``qpos``.
    dof_indices : ndarray of int, shape (n,)
        Each joint's address in ``qvel``.
    tcp_site : str
        Name of the TCP site.
    """

    model: mujoco.MjModel
    joint_names: tuple[str, ...]
    position_limits: FloatArray
    velocity_limits: FloatArray
    flange: str
    flange_type: str
    tcp_in_flange: SE3
    base_pose: SE3
    source: str
    gripper: str
    rest: FloatArray
    qpos_indices: NDArray[np.intp]
    dof_indices: NDArray[np.intp]
    tcp_site: str = TCP_SITE

    @property
    def n_joints(self) -> int:
        """Number of arm joints, n."""
        return len(self.joint_names)

    def qpos(self, q: ArrayLike) -> FloatArray:
        """The model's full ``qpos`` for arm joints ``q`` (shape (n,)); other joints at rest."""
        full = np.array(self.model.qpos0, dtype=np.float64)
        full[self.qpos_indices] = np.asarray(q, dtype=np.float64)
        return full


# -- the built-in arm ------------------------------------------------------------------------


def _dh_pose(a: float, d: float, alpha: float) -> SE3:
    """``RotX(alpha) TransX(a) TransZ(d)``: a child's frame before its joint's rotation."""
    c, s = math.cos(alpha), math.sin(alpha)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return SE3(R, np.array([a, -s * d, c * d]))


def _fmt(values: ArrayLike) -> str:
    return " ".join(f"{v:.9g}" for v in np.asarray(values, dtype=np.float64).ravel())


def _gripper_geoms(gripper: GripperSpec, T_body_tcp: SE3, indent: str) -> list[str]:
    """The gripper's boxes as MJCF geoms in a body whose frame is at ``T_body_tcp``."""
    centres, half = gripper.boxes()
    names = ("finger_left", "finger_right", "palm")
    lines = []
    for name, c, h in zip(names, centres, half, strict=True):
        pose = T_body_tcp @ SE3(np.eye(3), c)
        lines.append(
            f'{indent}<geom name="gripper_{name}" type="box" size="{_fmt(h)}" {mjcf_pose(pose)}'
            ' rgba="0.3 0.3 0.3 1"/>'
        )
    return lines


def panda_mjcf(gripper: GripperSpec | None = None, gripper_geoms: bool = True) -> str:
    """The built-in Franka Panda as an MJCF document.

    Parameters
    ----------
    gripper : GripperSpec, optional
        The mounted gripper (default: the ``pr2`` preset): a site ``tcp`` at its
        ``tcp_in_flange`` (identity if none) and its boxes as geoms on link 7.

    Returns
    -------
    str
        Bodies ``link0`` .. ``link7`` with hinges ``joint1`` .. ``joint7`` built from
        :data:`PANDA_DH`; sites ``flange`` and ``tcp`` on ``link7``; capsules for the links,
        contacts between links one or two apart excluded; the gripper's boxes on ``link7`` unless
        ``gripper_geoms`` is False.
    """
    spec = gripper if gripper is not None else load_gripper(DEFAULT_GRIPPER)
    T_flange_tcp = spec.tcp_in_flange if spec.tcp_in_flange is not None else SE3.identity()
    lines = [
        '<mujoco model="panda">',
        f"  {COMPILER}",
        '  <default><geom rgba="0.9 0.9 0.9 1" density="800"/></default>',
        "  <worldbody>",
        '    <body name="link0">',
        '      <geom name="link0" type="capsule" fromto="0 0 0.03 0 0 0.12" size="0.07"/>',
    ]
    indent = "      "
    depth = 0
    for i, (a, d, alpha) in enumerate(PANDA_DH):
        radius, half_length, link_radius = _PANDA_LINK_SIZES[i]
        lo, hi, vmax = PANDA_Q_MIN[i], PANDA_Q_MAX[i], PANDA_DQ_MAX[i]
        lines.append(f'{indent}<body name="link{i + 1}" {mjcf_pose(_dh_pose(a, d, alpha))}>')
        indent += "  "
        depth += 1
        lines.append(
            f'{indent}<joint name="joint{i + 1}" type="hinge" axis="0 0 1" '
            f'range="{lo:.9g} {hi:.9g}" limited="true"/>'
        )
        lines.append(f"{indent}<!-- velocity limit {vmax} rad/s -->")
        if radius > 0:
            lines.append(
                f'{indent}<geom name="link{i + 1}_housing" type="capsule" '
                f'fromto="0 0 {-half_length:.9g} 0 0 {half_length:.9g}" size="{radius:.9g}"/>'
            )
        # the link's offsets: a column along d_i (its own axis, before the joint) and a
        # capsule along a_i (x) to the next joint's axis
        if d > 0:
            lo_z, hi_z = -d + _COLUMN_START_GAP, -_COLUMN_END_GAP
            if hi_z > lo_z:
                lines.append(
                    f'{indent}<geom name="link{i + 1}_column" type="capsule" '
                    f'fromto="0 0 {lo_z:.9g} 0 0 {hi_z:.9g}" size="{link_radius:.9g}"/>'
                )
        a_next = PANDA_DH[i + 1][0] if i + 1 < len(PANDA_DH) else PANDA_FLANGE_DH[0]
        if abs(a_next) > 1e-9:
            lines.append(
                f'{indent}<geom name="link{i + 1}_offset" type="capsule" '
                f'fromto="0 0 0 {a_next:.9g} 0 0" size="{link_radius:.9g}"/>'
            )
        if i + 1 == len(PANDA_DH):  # link 7 carries the flange plate
            lines.append(
                f'{indent}<geom name="link7_plate" type="cylinder" '
                f'pos="0 0 {PANDA_FLANGE_DH[1] - 0.01:.9g}" size="0.04 0.01"/>'
            )
    T_link7_flange = _dh_pose(*PANDA_FLANGE_DH)
    lines.append(f'{indent}<site name="{FLANGE_SITE}" {mjcf_pose(T_link7_flange)} size="0.01"/>')
    lines.append(
        f'{indent}<site name="{TCP_SITE}" {mjcf_pose(T_link7_flange @ T_flange_tcp)} '
        'size="0.01" rgba="1 0 0 1"/>'
    )
    if gripper_geoms:
        lines.extend(_gripper_geoms(spec, T_link7_flange @ T_flange_tcp, indent))
    for _ in range(depth + 1):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("  </worldbody>")
    lines.append("  <contact>")
    names = [f"link{i}" for i in range(len(PANDA_DH) + 1)]
    # links one and two apart: the real arm's joint limits keep them apart, the capsules
    # (coarser than the castings about the joints) would touch near the limits
    for b1, b2 in [*itertools.pairwise(names), *zip(names, names[2:], strict=False)]:
        lines.append(f'    <exclude body1="{b1}" body2="{b2}"/>')
    lines.append("  </contact>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


# -- loading ---------------------------------------------------------------------------------


def _body_of_frame(spec: mujoco.MjSpec, name: str) -> tuple[str, mujoco.MjsBody] | None:
    """``(kind, body)`` for a body or a site (on that body) named ``name``, or None."""
    for body in spec.bodies:
        if body.name == name:
            return "body", body
    for site in spec.sites:
        if site.name == name:
            return "site", site.parent
    return None


def _site_in_body(model: mujoco.MjModel, name: str) -> SE3:
    """A compiled site's pose in its body's frame (whatever way the file wrote it)."""
    site = model.site(name)
    q_xyzw = wxyz_to_xyzw(np.asarray(site.quat, dtype=np.float64))
    return SE3.from_pos_quat(np.asarray(site.pos, dtype=np.float64), q_xyzw)


def _compile(spec: mujoco.MjSpec, source: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        message = str(exc).removeprefix("Error: ").strip()
        match = re.search(r"Error opening file '([^']*)'", message)
        if match:
            raise InputError(f"file {match.group(1)!r} not found", source) from None
        raise InputError(f"MuJoCo cannot compile the robot: {message}", source) from None


def _frame_names(spec: mujoco.MjSpec) -> list[str]:
    names = [b.name for b in spec.bodies if b.name and b.name != "world"]
    return names + [s.name for s in spec.sites if s.name]


def _check_meshes(spec: mujoco.MjSpec, path: Path) -> None:
    """Raise :class:`InputError` naming the first mesh file that does not exist."""
    base = path.parent
    meshdir = Path(spec.meshdir) if spec.meshdir else Path()
    if not meshdir.is_absolute():
        meshdir = base / meshdir
    for mesh in spec.meshes:
        if not mesh.file:
            continue
        name = str(mesh.file)
        if "://" in name:
            raise InputError(f"mesh file {name!r} is a URI, which MuJoCo cannot open", path)
        candidate = Path(name)
        if not candidate.is_absolute():
            candidate = meshdir / candidate
        if not candidate.is_file():
            raise InputError(f"mesh file {name!r} not found (looked for {candidate})", path)


def _urdf_velocity_limits(path: Path) -> dict[str, float]:
    """Each URDF joint's ``<limit velocity=...>`` (joints without one are left out)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"not valid XML: {exc}", path) from None
    out: dict[str, float] = {}
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if limit is None or joint.get("name") is None or limit.get("velocity") is None:
            continue
        try:
            out[str(joint.get("name"))] = float(str(limit.get("velocity")))
        except ValueError:
            raise InputError(
                f"joint {joint.get('name')!r} has velocity {limit.get('velocity')!r}", path
            ) from None
    return out


def _chain_joints(spec: mujoco.MjSpec, body: mujoco.MjsBody, source: str) -> list[mujoco.MjsJoint]:
    """The hinge and slide joints from the root to ``body``, root first."""
    chain: list[mujoco.MjsBody] = []
    b = body
    while b.name != "world":
        chain.append(b)
        b = b.parent
    joints: list[mujoco.MjsJoint] = []
    for b in reversed(chain):
        for j in b.joints:
            if j.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                raise InputError(
                    f"joint {j.name or '(unnamed)'} on the path to the flange is not a hinge "
                    "or a slide (a fixed-base arm is expected)",
                    source,
                )
            if not j.name:
                raise InputError(f"an unnamed joint in body {b.name!r}", source)
            joints.append(j)
    if not joints:
        raise InputError("no joint between the base and the flange", source)
    return joints


def _velocity_vector(
    given: float | Sequence[float] | Mapping[str, float] | None,
    names: Sequence[str],
    from_file: Mapping[str, float],
    source: str,
    kind: str,
) -> FloatArray:
    n = len(names)
    if given is None:
        missing = [name for name in names if from_file.get(name, 0.0) <= 0.0]
        if missing:
            if kind == "mjcf":
                why = "MJCF has no joint velocity limits: pass velocity_limits"
            else:
                why = f"joint {missing[0]!r} has no positive <limit velocity=...>"
            raise InputError(why, source)
        out = np.array([from_file[name] for name in names])
    elif isinstance(given, Mapping):
        unknown = sorted(set(given) - set(names))
        if unknown:
            raise InputError(f"velocity limit for unknown joint {unknown[0]!r}", source)
        merged = {**from_file, **given}
        missing = [name for name in names if name not in merged]
        if missing:
            raise InputError(f"no velocity limit for joint {missing[0]!r}", source)
        out = np.array([float(merged[name]) for name in names])
    else:
        out = np.broadcast_to(np.asarray(given, dtype=np.float64), (n,)).copy()
    if not np.all(np.isfinite(out) & (out > 0)):
        raise InputError(f"velocity limits must be positive, got {out.tolist()}", source)
    return out


def _read_spec(path: Path, source: str) -> tuple[mujoco.MjSpec, str]:
    if not path.is_file():
        raise InputError("no such robot file (or give 'panda')", source)
    kind = "urdf" if path.suffix.lower() == ".urdf" else "mjcf"
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise InputError(f"cannot read the robot description: {exc}", source) from None
    if kind == "mjcf":
        # MuJoCo's URDF importer takes any root; a .xml that is a URDF is read as one
        try:
            root_tag = ET.parse(path).getroot().tag
        except ET.ParseError as exc:
            raise InputError(f"not valid XML: {exc}", source) from None
        kind = "urdf" if root_tag == "robot" else "mjcf"
    if kind == "urdf":
        spec.compiler.fusestatic = False  # keep links on fixed joints (tool0) as bodies
    _check_meshes(spec, path)
    return spec, kind


def load_robot(
    robot: str | Path = PANDA,
    *,
    flange: str | None = None,
    gripper: GripperSpec | None = None,
    base_pose: SE3 | None = None,
    velocity_limits: float | Sequence[float] | Mapping[str, float] | None = None,
    rest: ArrayLike | None = None,
    gripper_geoms: bool | None = None,
) -> Robot:
    """The built-in ``panda`` or a user's arm from an MJCF or URDF file.

    Parameters
    ----------
    robot : str or Path
        ``"panda"`` or the path of an MJCF (``.xml``) or URDF (``.urdf``, or any XML whose root
        is ``<robot>``) file.
    flange : str, optional
        The frame the gripper is mounted on: a body or site of the MJCF, a link of the URDF.
        For ``panda`` only its ``flange`` site (Franka's flange frame), the default; required
        for a user's arm.
    gripper : GripperSpec, optional
        The mounted gripper (default: the ``pr2`` preset); the TCP is at its
        ``tcp_in_flange`` (identity if it has none).
    base_pose : SE3, optional
        ``T_world_base``, length 1 (default identity).
    velocity_limits : float, sequence of n floats or mapping joint name -> float, optional
        rad/s (m/s); overrides the file's limits (a mapping overrides the joints it names).
        Required for an MJCF arm, which has no velocity limits of its own.
    rest : array-like, shape (n,), optional
        Rest posture, where the IK starts and what its posture task tends to; default
        Franka's "ready" pose for ``panda``, an MJCF's keyframe named ``home`` (else its
        first keyframe), else zero clipped into the joint ranges.
    gripper_geoms : bool, optional
        Add the gripper's boxes as collision geoms on the flange's body (default: True for
        ``panda``, False for a user's arm, which may carry its own hand).

    Returns
    -------
    Robot

    Raises
    ------
    InputError
        For a missing or unreadable file, a missing mesh file (named), an unknown flange (the
        available names listed), missing velocity limits, a slide joint without a range, or a
        ball or free joint between base and flange.
    """
    source = str(robot)
    spec_gripper = gripper if gripper is not None else load_gripper(DEFAULT_GRIPPER)
    T_flange_tcp = (
        spec_gripper.tcp_in_flange if spec_gripper.tcp_in_flange is not None else SE3.identity()
    )
    if base_pose is None:
        base_pose = SE3.identity()
    if len(base_pose) != 1:
        raise ValueError(f"base_pose must be one pose, got {len(base_pose)}")
    from_file: dict[str, float] = {}
    if source == PANDA:
        spec = mujoco.MjSpec.from_string(panda_mjcf(spec_gripper, gripper_geoms is not False))
        kind = "panda"
        if flange not in (None, FLANGE_SITE):
            raise InputError(f"the panda's flange is {FLANGE_SITE!r}, not {flange!r}", source)
        flange = FLANGE_SITE
        from_file = {f"joint{i + 1}": v for i, v in enumerate(PANDA_DQ_MAX)}
        add_geoms = False  # panda_mjcf mounted them
    else:
        path = Path(robot)
        spec, kind = _read_spec(path, source)
        if kind == "urdf":
            from_file = _urdf_velocity_limits(path)
        add_geoms = bool(gripper_geoms)
        if flange is None:
            raise InputError(f"name the flange (one of: {', '.join(_frame_names(spec))})", source)
    found = _body_of_frame(spec, flange)
    if found is None:
        what = "link" if kind == "urdf" else "body or site"
        raise InputError(
            f"no {what} named {flange!r} for the flange (available: "
            f"{', '.join(_frame_names(spec))})",
            source,
        )
    flange_type, body = found
    joints = _chain_joints(spec, body, source)
    names = [j.name for j in joints]
    for j in joints:
        if j.limited == mujoco.mjtLimited.mjLIMITED_FALSE or (
            j.limited == mujoco.mjtLimited.mjLIMITED_AUTO and j.range[0] >= j.range[1]
        ):
            if j.type == mujoco.mjtJoint.mjJNT_SLIDE:
                raise InputError(f"slide joint {j.name!r} has no range", source)
            j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            lo, hi = UNLIMITED_HINGE_RANGE
            if kind == "mjcf" and spec.compiler.degree:
                lo, hi = math.degrees(lo), math.degrees(hi)
            j.range = [lo, hi]
    if source != PANDA:
        taken = {s.name for s in spec.sites}
        tcp_name = TCP_SITE if TCP_SITE not in taken else "demo2robot_tcp"
        T_body_flange = (
            _site_in_body(_compile(spec, source), flange)
            if flange_type == "site"
            else SE3.identity()
        )
        T_body_tcp = T_body_flange @ T_flange_tcp
        site = body.add_site()
        site.name = tcp_name
        site.pos = T_body_tcp.translation[0]
        site.quat = xyzw_to_wxyz(T_body_tcp.quat_xyzw[0])
        if add_geoms:
            centres, half = spec_gripper.boxes()
            for label, c, h in zip(
                ("finger_left", "finger_right", "palm"), centres, half, strict=True
            ):
                pose = T_body_tcp @ SE3(np.eye(3), c)
                geom = body.add_geom()
                geom.name = f"demo2robot_gripper_{label}"
                geom.type = mujoco.mjtGeom.mjGEOM_BOX
                geom.size = h
                geom.pos = pose.translation[0]
                geom.quat = xyzw_to_wxyz(pose.quat_xyzw[0])
    else:
        tcp_name = TCP_SITE
    model = _compile(spec, source)
    velocity = _velocity_vector(velocity_limits, names, from_file, source, kind)
    ids = [model.joint(name).id for name in names]
    limits = np.array(model.jnt_range[ids], dtype=np.float64)
    qpos_indices = np.array(model.jnt_qposadr[ids], dtype=np.intp)
    if rest is None:
        if source == PANDA:
            rest_q = np.array(PANDA_READY)
        elif model.nkey:
            keys = [model.key(i).name for i in range(model.nkey)]
            key = keys.index(HOME_KEY) if HOME_KEY in keys else 0
            rest_q = np.clip(model.key_qpos[key][qpos_indices], *limits.T)
            log.debug("rest posture from the keyframe %r", keys[key] or key)
        else:
            rest_q = np.clip(0.0, *limits.T)
    else:
        rest_q = np.asarray(rest, dtype=np.float64).reshape(-1)
        if rest_q.shape != (len(names),):
            raise ValueError(f"rest must have shape ({len(names)},), got {rest_q.shape}")
    log.debug("loaded robot %s: %d joints %s, flange %s", source, len(names), names, flange)
    return Robot(
        model=model,
        joint_names=tuple(names),
        position_limits=limits,
        velocity_limits=velocity,
        flange=flange,
        flange_type=flange_type,
        tcp_in_flange=T_flange_tcp,
        base_pose=base_pose,
        source=source,
        gripper=spec_gripper.name,
        rest=rest_q,
        qpos_indices=qpos_indices,
        dof_indices=np.array(model.jnt_dofadr[ids], dtype=np.intp),
        tcp_site=tcp_name,
    )


# -- forward kinematics ----------------------------------------------------------------------


def _frame_poses(robot: Robot, q: ArrayLike, kind: str, name: str) -> SE3:
    """Poses of a body or site in the base frame, for joint vectors (n,) or (m, n)."""
    Q = np.asarray(q, dtype=np.float64)
    if Q.ndim == 1:
        Q = Q[None]
    if Q.ndim != 2 or Q.shape[1] != robot.n_joints:
        raise ValueError(
            f"joints must have shape (m, {robot.n_joints}) or ({robot.n_joints},), "
            f"got {np.shape(q)}"
        )
    model = robot.model
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    m = len(Q)
    R = np.empty((m, 3, 3))
    t = np.empty((m, 3))
    if kind == "site":
        i = model.site(name).id
        xpos, xmat = data.site_xpos, data.site_xmat
    else:
        i = model.body(name).id
        xpos, xmat = data.xpos, data.xmat
    for k in range(m):
        data.qpos[robot.qpos_indices] = Q[k]
        mujoco.mj_kinematics(model, data)
        t[k] = xpos[i]
        R[k] = xmat[i].reshape(3, 3)
    return SE3(R, t)


def flange_pose(robot: Robot, q: ArrayLike) -> SE3:
    """Forward kinematics of the flange, ``T_base_flange``.

    Parameters
    ----------
    robot : Robot
    q : array-like, shape (n,) or (m, n)
        Joint vectors, in :attr:`Robot.joint_names` order.

    Returns
    -------
    SE3, length m (1 for a single vector)
    """
    return _frame_poses(robot, q, robot.flange_type, robot.flange)


def tcp_pose(robot: Robot, q: ArrayLike, *, world: bool = True) -> SE3:
    """Forward kinematics of the TCP: ``T_world_tcp`` (or ``T_base_tcp`` with ``world=False``).

    Parameters
    ----------
    robot : Robot
    q : array-like, shape (n,) or (m, n)
    world : bool
        Compose with :attr:`Robot.base_pose`.

    Returns
    -------
    SE3, length m
    """
    T_base_tcp = _frame_poses(robot, q, "site", robot.tcp_site)
    return robot.base_pose @ T_base_tcp if world else T_base_tcp
