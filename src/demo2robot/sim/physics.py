"""MuJoCo scenes of the simulated tasks and a robot that executes TCP trajectories in them.

The robot is a free-floating parallel gripper with the geometry of a gripper spec (fingers and
palm as in ``DESIGN.md``), welded with finite stiffness to a mocap body that follows the
commanded TCP poses: a stand-in for an impedance-controlled arm. Its fingers are coupled (one
equality, one force-limited position actuator), as a real parallel gripper's are. The objects
hang on their articulation (a door on a damped hinge, a drawer on a damped slide) with
friction, so that a motion that fights the constraint meets resistance.

All MuJoCo conventions live in :mod:`demo2robot.sim.mujoco_adapter`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from demo2robot.grasp.gripper import GripperSpec
from demo2robot.retarget import RobotTrajectory
from demo2robot.se3 import SE3, interpolate
from demo2robot.sim import mujoco_adapter as mj
from demo2robot.sim.demonstrator import DoorGeometry, DrawerGeometry, Geometry
from demo2robot.sim.meshes import BAR_RADIUS, Parts, object_parts

FloatArray = NDArray[np.float64]

#: physics time step, seconds
TIMESTEP = 0.002
#: geoms whose names start so are the gripper's; those starting with ``handle`` may be touched
#: before the grasp closes, every other contact of the gripper before then is a collision
GRIPPER, GRASPABLE = "gripper_", "handle"


@dataclass(frozen=True)
class Scene:
    """A task's MJCF scene and what the executor needs to read from it.

    Attributes
    ----------
    xml : str
    joint : str
        The object's articulation (hinge or slide).
    body : str
        The object's body.
    body_to_object : SE3
        ``T_body_object``: the tracked object frame in the body's frame.
    demonstrated_travel : float
        How far the demonstrator moved the articulation (radians or metres).
    """

    xml: str
    joint: str
    body: str
    body_to_object: SE3
    demonstrated_travel: float


def _box(name: str, half: FloatArray, pos: FloatArray, extra: str = "") -> str:
    h = " ".join(f"{v:.6g}" for v in half)
    p = " ".join(f"{v:.6g}" for v in pos)
    return f'<geom name="{name}" type="box" size="{h}" pos="{p}" {extra}/>'


def _bar(name: str, a: FloatArray, b: FloatArray) -> str:
    ends = " ".join(f"{v:.6g}" for v in (*a, *b))
    return (
        f'<geom name="{name}" type="capsule" size="{BAR_RADIUS}" fromto="{ends}" '
        'friction="1.2 0.005 0.0001"/>'
    )


def _geoms(parts: Parts, offset: FloatArray, mass: float) -> str:
    """An object's primitives (:func:`demo2robot.sim.meshes.object_parts`) as MJCF geoms of a
    body whose frame has the object frame at ``offset``."""
    geoms = [_box(parts.name, parts.extents / 2, offset, f'mass="{mass:g}"')]
    if parts.bar is not None:
        geoms.append(_bar("handle_bar", parts.bar[0] + offset, parts.bar[1] + offset))
    for k, (centre, half) in enumerate(parts.posts):
        geoms.append(_box(f"handle_post{k}", half, centre + offset))
    return "\n".join(geoms)


def _gripper(spec: GripperSpec, start: SE3) -> tuple[str, str, str]:
    """The gripper's bodies, its equalities and its actuator."""
    o, t, w, length = (
        spec.max_opening / 2,
        spec.finger_thickness,
        spec.finger_width,
        spec.finger_length,
    )
    palm = np.asarray(spec.palm_size) / 2
    finger = np.array([w / 2, t / 2, length / 2])
    pad = 'friction="1.5 0.005 0.0001" condim="4" mass="0.05"'
    bodies = f"""
    <body name="target" mocap="true" {mj.mjcf_pose(start)}/>
    <body name="gripper" {mj.mjcf_pose(start)} gravcomp="1">
      <freejoint name="gripper_free"/>
      <inertial pos="0 0 {-length / 2 - palm[2]:.6g}" mass="1.0" diaginertia="0.004 0.004 0.004"/>
      {_box("gripper_palm", palm, np.array([0.0, 0.0, -length / 2 - palm[2]]))}
      <body name="finger_left" gravcomp="1">
        <joint name="finger_left" type="slide" axis="0 -1 0" range="0 {o - 0.002:.6g}"
               damping="5" solreflimit="0.002 1"/>
        {_box("gripper_finger_left", finger, np.array([0.0, o + t / 2, 0.0]), pad)}
      </body>
      <body name="finger_right" gravcomp="1">
        <joint name="finger_right" type="slide" axis="0 1 0" range="0 {o - 0.002:.6g}"
               damping="5" solreflimit="0.002 1"/>
        {_box("gripper_finger_right", finger, np.array([0.0, -o - t / 2, 0.0]), pad)}
      </body>
    </body>"""
    equality = """
    <weld body1="target" body2="gripper" relpose="0 0 0 1 0 0 0" solref="0.02 1"/>
    <joint joint1="finger_left" joint2="finger_right" polycoef="0 1 0 0 0" solref="0.005 1"/>"""
    # one actuator on the fingers' mean opening: it pushes both, the equality keeps them equal
    actuator = f"""
    <position name="grip" tendon="grip" kp="1500" forcerange="-40 40" ctrlrange="0 {o:.6g}"/>"""
    return bodies, equality, actuator


_TENDON = """
  <tendon>
    <fixed name="grip">
      <joint joint="finger_left" coef="0.5"/>
      <joint joint="finger_right" coef="0.5"/>
    </fixed>
  </tendon>"""


def build_scene(geometry: Geometry, gripper: GripperSpec, start: SE3) -> Scene:
    """The MJCF scene of a door or drawer with the gripper at ``start`` (``T_world_tcp``)."""
    parts = object_parts(geometry)
    if isinstance(geometry, DoorGeometry):
        g = geometry
        body = SE3.from_pos_quat(np.asarray(g.hinge_position), np.asarray(g.closed_quat_xyzw))
        centre = np.array([0.5 * g.width, 0.0, 0.5 * g.height])  # the panel frame, in the body
        geoms = _geoms(parts, centre, mass=4.0)
        joint = (
            '<joint name="hinge" type="hinge" axis="0 0 1" range="-0.05 2.0" damping="1.5" '
            'frictionloss="0.4"/>'
        )
        offset, travel, name = SE3.from_pos_quat(centre, [0, 0, 0, 1]), g.opening_angle, "hinge"
    elif isinstance(geometry, DrawerGeometry):
        d = geometry
        body = SE3.from_pos_quat(np.asarray(d.closed_position), np.asarray(d.quat_xyzw))
        geoms = _geoms(parts, np.zeros(3), mass=3.0)
        joint = (
            '<joint name="slide" type="slide" axis="1 0 0" range="-0.01 0.6" damping="8" '
            'frictionloss="2"/>'
        )
        offset, travel, name = SE3.identity(1), d.pull_length, "slide"
    else:
        raise TypeError(f"no physics scene for {type(geometry).__name__}")
    bodies, equality, actuator = _gripper(gripper, start)
    xml = f"""<mujoco model="demo2robot">
  {mj.COMPILER}
  <option timestep="{TIMESTEP}" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="object" {mj.mjcf_pose(body)}>
      {joint}
      {geoms}
    </body>
    {bodies}
  </worldbody>
  {_TENDON}
  <equality>{equality}
  </equality>
  <actuator>{actuator}
  </actuator>
</mujoco>"""
    return Scene(xml, name, "object", offset, float(travel))


@dataclass(frozen=True, eq=False)
class Execution:
    """What happened when the robot executed a trajectory.

    Attributes
    ----------
    times : ndarray, shape (k,)
    tcp : ndarray, shape (k, 3)
        Executed TCP positions, one per physics step.
    commanded : SE3
        The commanded TCP path (with the dwells at the grasp and the release).
    travel : float
        How far the object's articulation moved (radians or metres).
    collisions : list of (str, str)
        Gripper contacts with anything but the handle before the grasp closed.
    grasped : bool
        Both fingers touched the handle while closed.
    """

    times: FloatArray
    tcp: FloatArray
    commanded: SE3
    travel: float
    collisions: list[tuple[str, str]] = field(default_factory=list)
    grasped: bool = False


def _with_dwells(traj: RobotTrajectory, dwell: float) -> tuple[FloatArray, SE3, NDArray[np.bool_]]:
    """The commanded schedule: the trajectory from time 0, held still for ``dwell`` seconds
    wherever the gripper closes or opens (it does so at the last pose before the change)."""
    t = np.asarray(traj.timestamps, dtype=np.float64) - traj.timestamps[0]
    closed = np.asarray(traj.gripper_closed, dtype=bool)
    times: list[float] = []
    index: list[int] = []
    states: list[bool] = []
    shift = 0.0
    for i in range(len(t)):
        if i and closed[i] != closed[i - 1]:
            for extra in (1e-6, dwell):  # the new state from just after the old pose, held
                times.append(t[i - 1] + shift + extra)
                index.append(i - 1)
                states.append(bool(closed[i]))
            shift += dwell
        times.append(t[i] + shift)
        index.append(i)
        states.append(bool(closed[i]))
    return np.asarray(times), traj.tcp[np.asarray(index)], np.asarray(states)


def execute(
    scene: Scene,
    traj: RobotTrajectory,
    gripper: GripperSpec,
    dwell: float = 0.4,
    settle: float = 0.5,
) -> Execution:
    """Run the gripper along ``traj`` in the scene: follow the TCP poses in time, close at the
    grasp and open before the retreat (each after a ``dwell`` at rest), then ``settle``."""
    model = mujoco.MjModel.from_xml_string(scene.xml)
    data = mujoco.MjData(model)
    times, poses, closed = _with_dwells(traj, dwell)
    mj.set_free_joint(model, data, "gripper_free", poses[0])
    mj.set_mocap(model, data, "target", poses[0])
    mujoco.mj_forward(model, data)
    start = mj.joint_position(data, scene.joint)
    steps = int(np.ceil((times[-1] + settle) / TIMESTEP))
    executed = np.empty((steps, 3))
    stamps = np.arange(steps, dtype=np.float64) * TIMESTEP
    # the commanded pose and gripper state of every step, at once (the settle holds the end)
    held = np.minimum(stamps, times[-1])
    targets = interpolate(times, poses, held)
    closing = closed[np.searchsorted(times, held, side="right") - 1]
    collisions: list[tuple[str, str]] = []
    grasped = False
    close = gripper.max_opening / 2
    for k in range(steps):
        mj.set_mocap(model, data, "target", targets[k])
        mj.set_control(model, data, "grip", close if closing[k] else 0.0)
        mujoco.mj_step(model, data)
        executed[k] = mj.body_position(data, "gripper")
        touching = mj.contacts(model, data)
        if not closing[k] and not grasped:
            for a, b in touching:
                ours, other = (a, b) if a.startswith(GRIPPER) else (b, a)
                if ours.startswith(GRIPPER) and not other.startswith((GRIPPER, GRASPABLE)):
                    collisions.append((ours, other))
        if closing[k]:
            fingers = {
                (a if a.startswith(GRIPPER) else b)
                for a, b in touching
                if a.startswith(GRASPABLE) or b.startswith(GRASPABLE)
            }
            grasped |= {"gripper_finger_left", "gripper_finger_right"} <= fingers
    travel = mj.joint_position(data, scene.joint) - start
    return Execution(stamps, executed, poses, travel, collisions, grasped)


def path_distance(points: FloatArray, path: FloatArray) -> FloatArray:
    """Distance of each point (k, 3) to the nearest point of a polyline (m, 3), shape (k,):
    the execution error of the paper's Fig. 7, which a lagging follower does not inflate."""
    a, b = path[:-1], path[1:]
    if len(a) == 0:
        return np.asarray(np.linalg.norm(points - path[0], axis=1), dtype=np.float64)
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    out = np.empty(len(points))
    for lo in range(0, len(points), 512):  # bounded memory: 512 points x segments at a time
        p = points[lo : lo + 512, None, :]
        s = np.clip(np.einsum("kij,ij->ki", p - a, ab) / length2, 0.0, 1.0)
        nearest = a + s[:, :, None] * ab
        out[lo : lo + 512] = np.linalg.norm(p - nearest, axis=2).min(axis=1)
    return out


def succeeded(execution: Execution, scene: Scene, fraction: float = 0.8) -> bool:
    """The paper's success: grasped, no collision before the grasp, and at least ``fraction``
    of the demonstrated opening."""
    return (
        execution.grasped
        and not execution.collisions
        and execution.travel >= fraction * scene.demonstrated_travel
    )
