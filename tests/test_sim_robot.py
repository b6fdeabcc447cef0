"""The simulated robot: the Panda with the pr2 gripper in a MuJoCo scene, gravity compensated,
following joint trajectories through compliant position loops, yielding to an obstacle, and
grasping and lifting a box; its geoms named so that an executor can classify contacts."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_arm import dh_flange

from demo2robot.arm import Robot, joint_trajectory, load_robot, tcp_pose
from demo2robot.grasp.gripper import GripperSpec, load_gripper
from demo2robot.se3 import SE3
from demo2robot.sim import mujoco_adapter as mj
from demo2robot.sim.robot import (
    ARM_PREFIX,
    GRIPPER_BODY,
    GRIPPER_PREFIX,
    ArmHandles,
    ArmOptions,
    JointSchedule,
    add_arm,
    arm_scene,
    insert_dwells,
    run_joint_trajectory,
)

#: a base away from the origin and turned, so that frames mixed up show
BASE = SE3.from_pos_quat([0.2, -0.1, 0.3], Rotation.from_euler("z", 30, degrees=True).as_quat())


def _scene(extra: str = "") -> str:
    return f"""<mujoco model="test">
  {mj.COMPILER}
  <option timestep="0.002" gravity="0 0 -9.81" cone="elliptic" impratio="10"/>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1"/>
    {extra}
  </worldbody>
</mujoco>"""


@pytest.fixture(scope="module")
def gripper() -> GripperSpec:
    return load_gripper("pr2")


@pytest.fixture(scope="module")
def robot(gripper: GripperSpec) -> Robot:
    return load_robot("panda", gripper=gripper, base_pose=BASE)


@pytest.fixture(scope="module")
def floor_robot(gripper: GripperSpec) -> Robot:
    return load_robot("panda", gripper=gripper)


def _sim(
    xml: str, robot: Robot, q0: np.ndarray | None = None
) -> tuple[mujoco.MjModel, mujoco.MjData, ArmHandles]:
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    handles = ArmHandles(model, robot)
    handles.reset(data, q0)
    return model, data, handles


def _dh_tcp(robot: Robot, joints: np.ndarray) -> np.ndarray:
    """World TCP poses (k, 4, 4) of joint vectors (k, 7) by Franka's DH table."""
    T = np.array([dh_flange(q) for q in joints])
    return BASE.as_matrix()[0] @ T @ robot.tcp_in_flange.as_matrix()[0]


def _path_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point (k, 3) to the nearest point of the polyline path (m, 3)."""
    a, ab = path[:-1], np.diff(path, axis=0)
    s = np.einsum("kij,ij->ki", points[:, None] - a, ab) / np.maximum(
        np.einsum("ij,ij->i", ab, ab), 1e-300
    )
    nearest = a + np.clip(s, 0.0, 1.0)[:, :, None] * ab
    return np.asarray(np.linalg.norm(points[:, None] - nearest, axis=2).min(axis=1))


def _no_warnings(data: mujoco.MjData) -> bool:
    return all(w.number == 0 for w in data.warning)


def _min_jerk(t: np.ndarray, start: float, duration: float) -> np.ndarray:
    tau = np.clip((t - start) / duration, 0.0, 1.0)
    return np.asarray(10 * tau**3 - 15 * tau**4 + 6 * tau**5)


# -- the model -------------------------------------------------------------------------------


def test_geoms_named_by_owner_and_gripper_mounted_at_tcp(
    robot: Robot, gripper: GripperSpec
) -> None:
    xml = arm_scene(
        _scene('<geom name="table" type="box" pos="1 1 0.2" size="0.2 0.2 0.2"/>'), robot, gripper
    )
    model, data, handles = _sim(xml, robot)
    # which bodies are the gripper's (its body and below) and the arm's (the rest of the tree
    # from the arm's base), from the compiled model
    parent = np.asarray(model.body_parentid)
    root = model.body(ARM_PREFIX + "link0").id
    grip = model.body(GRIPPER_BODY).id

    def under(b: int, top: int) -> bool:
        while b != 0:
            if b == top:
                return True
            b = int(parent[b])
        return False

    owners = {"arm": 0, "gripper": 0, "scene": 0}
    for g in range(model.ngeom):
        name = model.geom(g).name
        body = int(model.geom_bodyid[g])
        if under(body, grip):
            assert name.startswith(GRIPPER_PREFIX), name
            owners["gripper"] += 1
        elif under(body, root):
            assert name.startswith(ARM_PREFIX), name
            owners["arm"] += 1
        else:
            assert not name.startswith((ARM_PREFIX, GRIPPER_PREFIX)), name
            owners["scene"] += 1
    assert owners == {"arm": 12, "gripper": 3, "scene": 2}
    assert handles.arm_geoms.sum() == 12 and handles.gripper_geoms.sum() == 3
    # no mocap and no weld: the arm is an articulated chain on a fixed base
    assert model.nmocap == 0
    assert set(model.eq_type.tolist()) == {int(mujoco.mjtEq.mjEQ_JOINT)}
    # the base where the robot says, T_flange_tcp the spec's, and the gripper's boxes its own
    np.testing.assert_allclose(
        mj.body_pose(model, data, ARM_PREFIX + "link0").as_matrix(), BASE.as_matrix(), atol=1e-6
    )
    T_world_flange = mj.site_pose(data, ARM_PREFIX + "flange")
    T_world_tcp = handles.tcp_pose(data)
    np.testing.assert_allclose(
        (T_world_flange.inv() @ T_world_tcp).as_matrix(),
        gripper.tcp_in_flange.as_matrix(),
        atol=1e-6,
    )
    np.testing.assert_allclose(
        T_world_tcp.as_matrix(), tcp_pose(robot, robot.rest).as_matrix(), atol=1e-5
    )
    centres, half = gripper.boxes()
    for name, c, h in zip(("finger_left", "finger_right", "palm"), centres, half, strict=True):
        g = model.geom(GRIPPER_PREFIX + name)
        np.testing.assert_allclose(g.size, h, atol=1e-9)
        in_tcp = T_world_tcp.inv().act(data.geom_xpos[g.id])[0]
        np.testing.assert_allclose(in_tcp, c, atol=1e-6)
    # the MjSpec route builds the same scene
    spec = mujoco.MjSpec.from_string(_scene())
    add_arm(spec, robot, gripper)
    other = spec.compile()
    assert other.nbody == model.nbody and other.nu == model.nu == 8


def test_wrong_gripper_or_arm_is_refused(robot: Robot) -> None:
    with pytest.raises(ValueError, match="another gripper"):
        arm_scene(_scene(), robot, load_gripper("panda"))


def test_schedule_interpolates_holds_and_dwells() -> None:
    q = np.array([[0.0, 0.0], [1.0, -2.0], [1.0, -2.0], [2.0, 0.0], [3.0, 1.0]])
    stamps = [100.0, 101.0, 103.0, 104.0, 105.0]
    closed = [False, False, True, True, True]
    t = np.array([-1.0, 0.25, 1.0, 2.0, 3.0, 3.5, 4.0, 9.0])
    linear = JointSchedule.from_stamps(stamps, q, closed, interpolation="linear")
    qs, qd, qdd, shut = linear.at(t)
    np.testing.assert_allclose(
        qs, [[0, 0], [0.25, -0.5], [1, -2], [1, -2], [1, -2], [1.5, -1], [2, 0], [3, 1]]
    )
    np.testing.assert_allclose(
        qd, [[0, 0], [1, -2], [0, 0], [0, 0], [1, 2], [1, 2], [1, 1], [0, 0]]
    )
    assert not qdd.any()
    assert shut.tolist() == [False, False, False, False, True, True, True, True]
    # cubic: through every stamp, at rest at the dwell and the ends, smooth in between
    cubic = JointSchedule.from_stamps(stamps, q, closed)
    qs, qd, qdd, _ = cubic.at(linear.times)
    np.testing.assert_allclose(qs, q, atol=1e-12)
    np.testing.assert_allclose(qd[[0, 1, 2, 4]], 0.0, atol=1e-12)
    assert np.abs(qd[3]).min() > 0.1  # passing through, not stopping
    fine = np.linspace(-1.0, 6.0, 7001)
    qs, qd, qdd, _ = cubic.at(fine)
    np.testing.assert_allclose(np.gradient(qs, fine, axis=0), qd, atol=1e-2)
    assert np.abs(np.diff(qs, axis=0)).max() < 3e-3  # continuous
    # dwells at the gripper's changes
    d = insert_dwells(linear, 0.5)
    np.testing.assert_allclose(d.times, [0.0, 1.0, 1.0, 1.5, 3.5, 4.5, 5.5])
    assert d.closed.tolist() == [False, False, True, True, True, True, True]
    np.testing.assert_allclose(d.at([1.2])[0], [[1.0, -2.0]])  # still during the dwell
    with pytest.raises(ValueError, match="jump"):
        JointSchedule(np.array([0.0, 0.0]), q[:2], np.zeros(2, dtype=bool))


def test_feedforward_is_the_arms_inverse_dynamics(robot: Robot, gripper: GripperSpec) -> None:
    model, data, handles = _sim(arm_scene(_scene(), robot, gripper), robot)
    rng = np.random.default_rng(3)
    q = robot.rest + rng.uniform(-0.3, 0.3, 7)
    qd, qdd = rng.uniform(-1.0, 1.0, 7), rng.uniform(-2.0, 2.0, 7)
    tau = handles.inverse_dynamics(q[None], qd[None], qdd[None])[0]
    # M(q) qdd + c(q, qd) - c(q, 0) from MuJoCo's forward quantities
    dofs = handles.dof_indices
    data.qpos[handles.qpos_indices] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    weight = data.qfrc_bias[dofs].copy()
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    data.qvel[dofs] = qd
    mujoco.mj_forward(model, data)
    expected = M[np.ix_(dofs, dofs)] @ qdd + data.qfrc_bias[dofs] - weight
    np.testing.assert_allclose(tau, expected, atol=1e-9)


# -- behaviour -------------------------------------------------------------------------------


def _hold(robot: Robot, gripper: GripperSpec, options: ArmOptions) -> float:
    """TCP drift (m) of the arm commanded to hold its rest posture for 2 s."""
    model, data, handles = _sim(arm_scene(_scene(), robot, gripper, options=options), robot)
    start = handles.tcp_position(data)
    schedule = JointSchedule(np.zeros(1), robot.rest[None], np.zeros(1, dtype=bool))
    run = run_joint_trajectory(model, data, handles, schedule, settle=2.0)
    assert np.all(np.isfinite(run.q)) and _no_warnings(data)
    return float(np.linalg.norm(run.tcp.translation - start, axis=1).max())


def test_gravity_compensation_holds_and_without_it_the_arm_sags(
    robot: Robot, gripper: GripperSpec
) -> None:
    assert _hold(robot, gripper, ArmOptions()) < 1e-3
    assert _hold(robot, gripper, ArmOptions(gravity_compensation=False)) > 5e-3
    # the compensation is the actuators' torque (counted against the torque limits), not a
    # passive force: at rest on target the actuators deliver the weights' torques
    _, data, handles = _sim(arm_scene(_scene(), robot, gripper), robot)
    dofs = handles.dof_indices
    np.testing.assert_allclose(data.qfrc_actuator[dofs], data.qfrc_bias[dofs], atol=1e-6)
    assert np.abs(data.qfrc_bias[dofs]).max() > 5.0  # the weight is there, N m
    np.testing.assert_allclose(data.qfrc_passive[dofs], 0.0, atol=1e-9)


def test_tracks_a_short_tcp_arc(robot: Robot, gripper: GripperSpec) -> None:
    # a 20 cm arc (radius 15 cm, horizontal, rising 5 cm in the middle) in 2 s
    start = tcp_pose(robot, robot.rest)
    t = np.linspace(0.0, 2.0, 51)
    arc = 0.20 * _min_jerk(t, 0.0, 2.0)
    radius = 0.15
    centre = start.translation[0] + [0.0, radius, 0.0]
    phi = arc / radius
    pos = centre + radius * np.stack([np.sin(phi), -np.cos(phi), np.zeros_like(phi)], axis=1)
    pos[:, 2] += 0.05 * np.sin(np.pi * t / 2.0)
    traj = joint_trajectory(robot, t, SE3(np.repeat(start.rotation, len(t), axis=0), pos))
    model, data, handles = _sim(arm_scene(_scene(), robot, gripper), robot, traj.joints[0])
    schedule = JointSchedule.from_stamps(traj.timestamps, traj.joints, np.zeros(len(t), bool))
    run = run_joint_trajectory(model, data, handles, schedule, settle=0.3)
    assert _no_warnings(data)
    # the commanded TCP path, by the DH table from the commanded (interpolated) joints
    dense = schedule.at(np.linspace(0.0, schedule.duration, 501))[0]
    path = _dh_tcp(robot, dense)[:, :3, 3]
    error = _path_distance(run.tcp.translation, path)
    # measured: 0.12 mm at most (2.0 mm without the feed-forward)
    assert error.max() < 1e-3
    # and in time: the commanded pose of each step (velocity feed-forward, no lag)
    commanded = _dh_tcp(robot, run.commands.q)
    lag = np.linalg.norm(commanded[:, :3, 3] - run.tcp.translation, axis=1)
    assert lag.max() < 1e-3
    angle = (SE3(commanded[:, :3, :3], commanded[:, :3, 3]).inv() @ run.tcp).rotation_angle()
    assert np.degrees(angle).max() < 1.0
    assert np.linalg.norm(run.tcp.translation[-1] - path[-1]) < 1e-3


def test_an_obstacle_pushes_the_arm_off_its_path(robot: Robot, gripper: GripperSpec) -> None:
    # the TCP is commanded 10 cm straight down; a fixed box's top lies 4 cm below the
    # fingertips, so the command goes 6 cm into it
    start = tcp_pose(robot, robot.rest)
    p0 = start.translation[0]
    t = np.linspace(0.0, 2.0, 41)
    pos = p0 - np.outer(_min_jerk(t, 0.0, 2.0), [0.0, 0.0, 0.10])
    traj = joint_trajectory(robot, t, SE3(np.repeat(start.rotation, len(t), axis=0), pos))
    top = p0[2] - gripper.finger_length / 2 - 0.04
    box = (
        f'<geom name="obstacle" type="box" pos="{p0[0]} {p0[1]} {top - 0.05}" size="0.1 0.1 0.05"/>'
    )
    model, data, handles = _sim(arm_scene(_scene(box), robot, gripper), robot, traj.joints[0])
    obstacle = model.geom("obstacle").id
    schedule = JointSchedule.from_stamps(traj.timestamps, traj.joints, np.zeros(len(t), bool))
    force = np.zeros(6)
    largest = [0.0]

    def contact_force(k: int, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        total = 0.0
        for i, (a, b) in enumerate(mj.contact_geoms(data)):
            if obstacle in (a, b):
                mujoco.mj_contactForce(model, data, i, force)
                total += force[0]
        largest[0] = max(largest[0], total)

    run = run_joint_trajectory(model, data, handles, schedule, settle=1.0, observe=contact_force)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert _no_warnings(data)
    tips = run.tcp.translation[:, 2] - gripper.finger_length / 2
    assert tips.min() > top - 5e-3  # on the box, not through it
    assert run.tcp.translation[-1, 2] - pos[-1, 2] > 0.05  # pushed off the path
    # bounded by the arm's compliance: measured 94 N (about 1.6 kN/m over the 6 cm)
    assert 20.0 < largest[0] < 150.0


def test_closes_on_a_box_and_lifts_it(floor_robot: Robot, gripper: GripperSpec) -> None:
    robot = floor_robot
    ready = tcp_pose(robot, robot.rest)
    yaw = math.atan2(ready.rotation[0, 1, 0], ready.rotation[0, 0, 0])  # the fingers' axes
    centre = np.array([0.45, 0.0, 0.02])
    body = (
        f'<body name="box" pos="{centre[0]} {centre[1]} {centre[2]}" euler="0 0 {yaw}">'
        '<freejoint/><geom name="box" type="box" size="0.02 0.02 0.02" mass="0.2"/></body>'
    )
    # the TCP 1.5 cm above the box's centre, fingers open around it; close, then lift 5 cm
    t = np.linspace(0.0, 2.0, 41)
    pos = centre + np.array([0.0, 0.0, 0.015]) + np.outer(_min_jerk(t, 0.4, 1.5), [0.0, 0.0, 0.05])
    traj = joint_trajectory(robot, t, SE3(np.repeat(ready.rotation, len(t), axis=0), pos))
    model, data, handles = _sim(arm_scene(_scene(body), robot, gripper), robot, traj.joints[0])
    schedule = insert_dwells(JointSchedule.from_stamps(traj.timestamps, traj.joints, t >= 0.2), 0.5)
    run_joint_trajectory(model, data, handles, schedule, settle=0.5)
    assert _no_warnings(data)
    box = model.geom("box").id
    names = mj.geom_names(model)
    touching = {names[b if a == box else a] for a, b in mj.contact_geoms(data) if box in (a, b)}
    assert touching == {"gripper_finger_left", "gripper_finger_right"}
    lifted = data.body("box").xpos[2] - centre[2]
    assert 0.04 < lifted < 0.06
