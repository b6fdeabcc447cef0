"""The arm: the built-in Panda against Franka's published kinematics, IK round trips and
trajectories through mink, retiming to velocity limits, and a user's own URDF and MJCF arm."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from demo2robot.arm.ik import IKOptions, Unreachable, retime, solve_trajectory, time_scaling
from demo2robot.arm.model import (
    PANDA_DQ_MAX,
    PANDA_Q_MAX,
    PANDA_Q_MIN,
    PANDA_READY,
    Robot,
    flange_pose,
    load_robot,
    tcp_pose,
)
from demo2robot.errors import InputError
from demo2robot.grasp.gripper import load_gripper
from demo2robot.se3 import SE3

READY = np.array(PANDA_READY)
LO, HI = np.array(PANDA_Q_MIN), np.array(PANDA_Q_MAX)


@pytest.fixture(scope="module")
def panda() -> Robot:
    return load_robot("panda", gripper=load_gripper("panda"))


# -- an independent model of the Panda: Franka's modified DH table, in numpy ------------------

DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]


def _craig(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """RotX(alpha) TransX(a) RotZ(theta) TransZ(d), 4x4."""
    ca, sa, ct, st_ = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st_, 0.0, a],
            [st_ * ca, ct * ca, -sa, -d * sa],
            [st_ * sa, ct * sa, ca, d * ca],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_flange(q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    for (a, d, alpha), theta in zip(DH, q, strict=True):
        T = T @ _craig(a, d, alpha, theta)
    return T @ _craig(0.0, 0.107, 0.0, 0.0)


def pose_errors(A: SE3, B: SE3) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and angle (degrees) between two batches."""
    return (
        np.linalg.norm(A.translation - B.translation, axis=1),
        np.degrees((A.inv() @ B).rotation_angle()),
    )


def dh_tcp_errors(robot: Robot, joints: np.ndarray, targets: SE3) -> tuple[np.ndarray, ...]:
    """Errors of the TCP by the DH table (base at the origin) against targets."""
    T = np.array([dh_flange(q) for q in joints]) @ robot.tcp_in_flange.as_matrix()[0]
    return pose_errors(SE3(T[:, :3, :3], T[:, :3, 3]), targets)


# -- forward kinematics --------------------------------------------------------------------------


def test_panda_flange_at_franka_published_poses(panda: Robot) -> None:
    assert panda.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    np.testing.assert_allclose(panda.position_limits, np.stack([LO, HI], axis=1))
    np.testing.assert_allclose(panda.velocity_limits, PANDA_DQ_MAX)
    zero = flange_pose(panda, np.zeros(7))
    np.testing.assert_allclose(zero.translation[0], [0.088, 0.0, 0.926], atol=1e-9)
    ready = flange_pose(panda, READY)
    np.testing.assert_allclose(ready.translation[0], [0.307, 0.0, 0.590], atol=1e-3)
    # the ready pose points the flange's z straight down
    np.testing.assert_allclose(ready.rotation[0][:, 2], [0.0, 0.0, -1.0], atol=1e-9)


def test_panda_tcp_is_flange_times_tcp_in_flange(panda: Robot) -> None:
    q = np.stack([READY, 0.5 * (LO + HI)])
    T_flange_tcp = load_gripper("panda").tcp_in_flange
    assert T_flange_tcp is not None
    expected = flange_pose(panda, q) @ T_flange_tcp
    tcp = tcp_pose(panda, q, world=False)
    np.testing.assert_allclose(tcp.as_matrix(), expected.as_matrix(), atol=1e-12)
    # a base pose moves the world TCP, not the base-frame one
    base = SE3.from_pos_quat([1.0, 2.0, 0.5], Rotation.from_euler("z", 0.7).as_quat())
    moved = load_robot("panda", gripper=load_gripper("panda"), base_pose=base)
    np.testing.assert_allclose(
        tcp_pose(moved, q).as_matrix(), (base @ expected).as_matrix(), atol=1e-12
    )


joint_vectors = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=7, max_size=7).map(
    lambda u: LO + np.asarray(u) * (HI - LO)
)


@settings(max_examples=60)
@given(joint_vectors)
def test_panda_matches_the_dh_product(panda: Robot, q: np.ndarray) -> None:
    T = flange_pose(panda, q).as_matrix()[0]
    np.testing.assert_allclose(T, dh_flange(q), atol=1e-9)


def test_panda_batched_fk_and_collision_geometry(panda: Robot) -> None:
    rng = np.random.default_rng(3)
    Q = rng.uniform(LO, HI, size=(20, 7))
    batch = flange_pose(panda, Q).as_matrix()
    for k in range(len(Q)):
        np.testing.assert_allclose(batch[k], dh_flange(Q[k]), atol=1e-9)
    # links and hand can collide, and the ready pose is free of self-contact
    model = panda.model
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(model.ngeom)}
    assert {"gripper_palm", "gripper_finger_left", "gripper_finger_right"} <= names
    data = mujoco.MjData(model)
    data.qpos[:] = READY
    mujoco.mj_forward(model, data)
    assert data.ncon == 0
    # folding the elbow fully drives the hand into the base: a self-collision is seen
    data.qpos[:] = [0.0, 1.7, 0.0, -3.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    assert data.ncon > 0
    bare = load_robot("panda", gripper_geoms=False)
    assert bare.model.ngeom == model.ngeom - 3
    with pytest.raises(InputError, match="flange"):
        load_robot("panda", flange="link6")


# -- inverse kinematics ---------------------------------------------------------------------------


def test_ik_round_trips_random_reachable_poses(panda: Robot) -> None:
    rng = np.random.default_rng(7)
    margin = 0.15 * (HI - LO)
    solved = 0
    for _ in range(30):
        q = rng.uniform(LO + margin, HI - margin)
        J = np.zeros((6, panda.model.nv))
        data = mujoco.MjData(panda.model)
        data.qpos[:] = q
        mujoco.mj_forward(panda.model, data)
        mujoco.mj_jacSite(panda.model, data, J[:3], J[3:], panda.model.site("tcp").id)
        if np.linalg.svd(J, compute_uv=False)[-1] < 0.05:  # away from singularities
            continue
        target = tcp_pose(panda, q)
        result = solve_trajectory(panda, [0.0], target)
        dp, da = pose_errors(tcp_pose(panda, result.joints), target)
        assert dp[0] < 2e-3 and da[0] < 1.0
        assert result.converged.all()
        assert np.all(result.joints >= LO - 1e-9) and np.all(result.joints <= HI + 1e-9)
        solved += 1
    assert solved >= 20


def arc(duration: float, n: int) -> tuple[np.ndarray, SE3]:
    """A 30 cm arc (radius 0.2 m, 1.5 rad) at z = 0.35 m in front of the robot, the TCP
    pointing down and turning with the arc."""
    t = np.linspace(0.0, duration, n)
    phi = np.linspace(-0.75, 0.75, n)
    p = np.stack([0.25 + 0.2 * np.cos(phi), 0.2 * np.sin(phi), np.full(n, 0.35)], axis=1)
    R = Rotation.from_euler("z", phi[:, None]) * Rotation.from_euler("x", np.pi)
    return t, SE3(R.as_matrix(), p)


def test_long_trajectory_solved_continuously(panda: Robot) -> None:
    t, targets = arc(2.0, 61)  # 30 Hz
    result = solve_trajectory(panda, t, targets)
    assert result.joints.shape == (61, 7)
    dp, da = pose_errors(tcp_pose(panda, result.joints), targets)
    assert dp.max() < 2e-3 and da.max() < 1.0
    np.testing.assert_allclose(dp, result.position_error, atol=1e-9)
    assert result.converged.all()
    assert np.all(result.joints >= LO) and np.all(result.joints <= HI)
    # continuous: small joint steps, and within the velocity limits at 30 Hz
    assert np.abs(np.diff(result.joints, axis=0)).max() < 0.1
    assert result.time_scaling.max() <= 1.0
    stamps, factor = retime(t, result.joints, panda.velocity_limits)
    assert factor == 1.0
    np.testing.assert_array_equal(stamps, t)
    assert result.seconds.shape == (61,) and np.all(result.seconds > 0)


def test_a_trajectory_not_followed_from_rest_is_tracked_again_from_other_starts() -> None:
    """From the stretched zero posture (a singularity) the arc's first pose is not reached;
    restarts from random joints follow the whole arc."""
    stretched = load_robot("panda", gripper=load_gripper("panda"), rest=np.clip(0.0, LO, HI))
    t, targets = arc(2.0, 61)
    with pytest.raises(Unreachable, match=r"t = 0\.0 s"):
        solve_trajectory(stretched, t, targets, IKOptions(first_pose_starts=1))
    result = solve_trajectory(stretched, t, targets)
    assert result.starts > 1
    dp, da = dh_tcp_errors(stretched, result.joints, targets)
    assert dp.max() < 2e-3 and da.max() < 1.0
    assert np.abs(np.diff(result.joints, axis=0)).max() < 0.1  # one configuration throughout


def test_a_path_no_start_follows_is_refused_though_each_pose_is_in_reach(panda: Robot) -> None:
    """The TCP turned 240 degrees about its own axis in place: more than joint 7's range
    can give on the way, so tracking stops however it starts, and the error says that
    the pose by itself is in reach (which a solve of that pose alone confirms)."""
    T0 = tcp_pose(panda, READY)
    n = 25
    turn = np.linspace(0.0, np.radians(240.0), n)
    R = T0.rotation[0] @ Rotation.from_euler("z", turn[:, None]).as_matrix()
    targets = SE3(R, np.repeat(T0.translation, n, axis=0))
    t = np.linspace(0.0, 3.0, n)
    with pytest.raises(Unreachable, match="along the motion") as info:
        solve_trajectory(panda, t, targets)
    err = info.value
    assert err.alone and "joint7" in err.at_limits and 0 < err.index < n
    k = err.index
    assert err.stamp == t[k]
    # without the explanation the same pose is refused, not said to be in reach alone
    with pytest.raises(Unreachable) as quiet:
        solve_trajectory(panda, t, targets, IKOptions(explain=False))
    assert quiet.value.index == k and not quiet.value.alone
    assert "along the motion" not in str(quiet.value)
    one = solve_trajectory(panda, [0.0], targets[k]).joints
    assert np.all(one >= LO) and np.all(one <= HI)
    dp, da = dh_tcp_errors(panda, one, targets[k])
    assert dp[0] < 2e-3 and da[0] < 1.0


def self_contacts(robot: Robot, joints: np.ndarray) -> list[int]:
    """The number of contacts MuJoCo finds in the arm's own model (its exclusions applied)
    at each joint vector: any is the arm touching itself."""
    data = mujoco.MjData(robot.model)
    counts = []
    for q in joints:
        data.qpos[:] = robot.qpos(q)
        mujoco.mj_forward(robot.model, data)
        counts.append(int(data.ncon))
    return counts


def test_the_ik_does_not_fold_the_arm_onto_itself() -> None:
    robot = load_robot("panda", gripper=load_gripper("pr2"))
    # the TCP pointing down, pulled in from 0.5 m to 0.15 m in front of the base, 5 cm
    # below its foot: straight tracking runs the gripper into the arm's base
    n = 30
    t = np.linspace(0.0, 3.0, n)
    p = np.stack([np.linspace(0.5, 0.15, n), np.zeros(n), np.linspace(0.4, -0.05, n)], axis=1)
    down = np.repeat(Rotation.from_euler("x", np.pi).as_matrix()[None], n, axis=0)
    path = SE3(down, p)
    free = solve_trajectory(robot, t, path, IKOptions(self_clearance=None))
    assert max(self_contacts(robot, free.joints)) > 0
    kept = solve_trajectory(robot, t, path)  # the default keeps 1 cm of self-clearance
    assert max(self_contacts(robot, kept.joints)) == 0
    dp, da = dh_tcp_errors(robot, kept.joints, path)
    assert dp.max() < 2e-3 and da.max() < 1.0


def test_too_fast_trajectory_reported_and_retimed(panda: Robot) -> None:
    t, targets = arc(0.25, 31)
    result = solve_trajectory(panda, t, targets)
    assert result.converged.all()
    q, v = result.joints, panda.velocity_limits
    dt = np.diff(t)
    need = np.abs(np.diff(q, axis=0)) / v  # the shortest time each step may take, per joint
    expected_scaling = need.max(axis=1) / dt
    np.testing.assert_allclose(result.time_scaling, expected_scaling, rtol=1e-12)
    assert expected_scaling.max() > 1.0  # too fast for the limits: reported, not clipped
    stamps, factor = retime(t, q, v)
    expected_duration = np.maximum(dt, need.max(axis=1)).sum()
    assert factor == pytest.approx(expected_duration / (t[-1] - t[0]), rel=1e-12)
    assert factor > 1.0
    assert stamps[0] == t[0]
    assert time_scaling(stamps, q, v).max() <= 1.0 + 1e-9
    assert np.all(np.diff(stamps) >= dt - 1e-15)  # no step made faster


@settings(max_examples=40)
@given(
    st.integers(2, 12),
    st.floats(0.01, 2.0),
    st.integers(0, 2**32 - 1),
)
def test_retime_properties(m: int, speed: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.1, m))
    q = np.cumsum(rng.normal(0.0, speed * 0.1, (m, 3)), axis=0)
    v = rng.uniform(0.5, 2.0, 3)
    stamps, factor = retime(t, q, v)
    assert time_scaling(stamps, q, v).max() <= 1.0 + 1e-9
    assert factor >= 1.0
    assert factor == pytest.approx((stamps[-1] - stamps[0]) / (t[-1] - t[0]))
    within = time_scaling(t, q, v) <= 1.0
    np.testing.assert_allclose(np.diff(stamps)[within], np.diff(t)[within], rtol=1e-12)


def test_unreachable_pose_names_stamp_and_distance(panda: Robot) -> None:
    t, targets = arc(1.0, 11)
    far = targets.translation.copy()
    far[6] = [2.0, 0.0, 0.35]  # 2 m away from the base
    moved = SE3(targets.rotation, far)
    stamps = t + 1.234 - t[6]
    with pytest.raises(Unreachable) as info:
        solve_trajectory(panda, stamps, moved, source="tcp.tum")
    err = info.value
    assert isinstance(err, InputError)
    assert err.stamp == stamps[6] and err.index == 6
    # the arm reaches about 1 m (with the hand) from its shoulder at z = 0.333 m
    assert 0.8 < err.distance < 1.4
    assert (
        f"pose at t = {float(stamps[6])!r} s is out of reach: {100 * err.distance:.1f} cm"
        in str(err)
    )
    assert str(err).startswith("tcp.tum: ")
    # without raising, the pose is reported as not converged
    result = solve_trajectory(
        panda, stamps, moved, IKOptions(raise_unreachable=False, extra_iterations=50)
    )
    assert not result.converged[6] and result.converged[:6].all()
    assert result.position_error[6] > 0.8


# -- a user's own arm: URDF and MJCF ---------------------------------------------------------------

# (parent-to-joint origin xyz, rpy, axis) of a 6-DoF arm; the last joint continuous in the URDF
ARM6 = [
    ((0.0, 0.0, 0.1), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    ((0.0, 0.0, 0.1), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ((0.0, 0.0, 0.3), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ((0.0, 0.05, 0.25), (0.2, 0.0, 0.0), (0.0, 1.0, 0.0)),
    ((0.0, 0.0, 0.08), (0.0, 0.0, 0.3), (0.0, 0.0, 1.0)),
    ((0.0, 0.0, 0.08), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
]
TOOL0 = ((0.0, 0.0, 0.06), (0.0, math.pi / 2, 0.0))
ARM6_LIMIT = 2.5
ARM6_VELOCITY = (2.0, 2.0, 2.5, 3.0, 3.0, 3.0)


def _rot(rpy: tuple[float, float, float]) -> np.ndarray:
    return Rotation.from_euler("xyz", rpy).as_matrix()  # URDF: Rz(yaw) Ry(pitch) Rx(roll)


def arm6_tool0(q: np.ndarray) -> np.ndarray:
    """The test's own product of transforms, base -> tool0."""
    T = np.eye(4)
    for (xyz, rpy, axis), angle in zip(ARM6, q, strict=True):
        step = np.eye(4)
        step[:3, :3] = _rot(rpy) @ Rotation.from_rotvec(angle * np.asarray(axis)).as_matrix()
        step[:3, 3] = xyz
        T = T @ step
    tool = np.eye(4)
    tool[:3, :3] = _rot(TOOL0[1])
    tool[:3, 3] = TOOL0[0]
    return T @ tool


def _v(values: tuple[float, ...]) -> str:
    return " ".join(repr(float(x)) for x in values)


def write_urdf(path: Path, mesh: str | None = None) -> Path:
    inertia = (
        '<inertial><mass value="1"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    )
    links = [
        '<link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry>'
        "</collision></link>"
    ]
    joints = []
    for i, (xyz, rpy, axis) in enumerate(ARM6, start=1):
        shape = (
            f'<mesh filename="{mesh}"/>'
            if (mesh and i == 3)
            else '<capsule radius="0.03" length="0.1"/>'
        )
        links.append(
            f'<link name="l{i}">{inertia}<collision><origin xyz="0 0 0.05"/>'
            f"<geometry>{shape}</geometry></collision></link>"
        )
        kind = "continuous" if i == 6 else "revolute"
        bounds = "" if i == 6 else f'lower="{-ARM6_LIMIT}" upper="{ARM6_LIMIT}" '
        joints.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{"base" if i == 1 else f"l{i - 1}"}"/>'
            f'<child link="l{i}"/><origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>'
            f'<axis xyz="{_v(axis)}"/>'
            f'<limit {bounds}effort="10" velocity="{ARM6_VELOCITY[i - 1]}"/></joint>'
        )
    links.append('<link name="tool0"/>')
    joints.append(
        '<joint name="l6-tool0" type="fixed"><parent link="l6"/><child link="tool0"/>'
        f'<origin xyz="{_v(TOOL0[0])}" rpy="{_v(TOOL0[1])}"/></joint>'
    )
    path.write_text('<robot name="arm6">' + "".join(links + joints) + "</robot>\n")
    return path


def write_mjcf(
    path: Path, wrist_limit: float | None = None, home: tuple[float, ...] | None = None
) -> Path:
    """The arm as MJCF: its last joint unlimited as the URDF's continuous one, unless
    ``wrist_limit`` bounds it; a keyframe ``home`` if given."""
    # eulerseq XYZ: fixed axes, as URDF's rpy
    body = [
        '<mujoco model="arm6"><compiler angle="radian" eulerseq="XYZ"/><worldbody>',
        '<geom type="box" size="0.05 0.05 0.05"/>',
    ]
    for i, (xyz, rpy, axis) in enumerate(ARM6, start=1):
        bound = ARM6_LIMIT if i < 6 else wrist_limit
        limits = 'limited="false"' if bound is None else f'range="{-bound} {bound}" limited="true"'
        body.append(
            f'<body name="l{i}" pos="{_v(xyz)}" euler="{_v(rpy)}">'
            f'<joint name="j{i}" type="hinge" axis="{_v(axis)}" {limits}/>'
            '<geom type="capsule" fromto="0 0 0.0 0 0 0.1" size="0.03"/>'
        )
    body.append(f'<site name="tool0" pos="{_v(TOOL0[0])}" euler="{_v(TOOL0[1])}"/>')
    body.append("</body>" * len(ARM6))
    body.append("</worldbody>")
    if home is not None:
        body.append(f'<keyframe><key name="home" qpos="{_v(home)}"/></keyframe>')
    body.append("</mujoco>\n")
    path.write_text("".join(body))
    return path


def _round_trip(robot: Robot, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(4):
        q = rng.uniform(-1.2, 1.2, 6)
        q[2] = rng.uniform(0.5, 1.5)  # a bent elbow, away from the stretched singularity
        q[4] = rng.uniform(0.5, 1.5)
        target = tcp_pose(robot, q)
        result = solve_trajectory(robot, [0.0], target)
        dp, da = pose_errors(tcp_pose(robot, result.joints), target)
        assert dp[0] < 2e-3 and da[0] < 1.0


def test_user_urdf_arm(tmp_path: Path) -> None:
    path = write_urdf(tmp_path / "arm6.urdf")
    gripper = load_gripper("panda")
    T_flange_tcp = gripper.tcp_in_flange
    assert T_flange_tcp is not None
    robot = load_robot(path, flange="tool0", gripper=gripper)
    assert robot.source == str(path)
    assert robot.joint_names == tuple(f"j{i}" for i in range(1, 7))
    np.testing.assert_allclose(robot.velocity_limits, ARM6_VELOCITY)
    np.testing.assert_allclose(robot.position_limits[:5], [[-ARM6_LIMIT, ARM6_LIMIT]] * 5)
    np.testing.assert_allclose(robot.position_limits[5], [-2 * np.pi, 2 * np.pi])  # continuous
    rng = np.random.default_rng(0)
    for q in rng.uniform(-ARM6_LIMIT, ARM6_LIMIT, (10, 6)):
        np.testing.assert_allclose(flange_pose(robot, q).as_matrix()[0], arm6_tool0(q), atol=1e-9)
        expected = SE3.from_matrix(arm6_tool0(q)) @ T_flange_tcp
        np.testing.assert_allclose(tcp_pose(robot, q).as_matrix(), expected.as_matrix(), atol=1e-9)
    _round_trip(robot, 1)
    # tool0 hangs on a fixed joint: MuJoCo's default import fuses it away, load_robot keeps it
    fused = mujoco.MjModel.from_xml_path(str(path))
    assert "tool0" not in {fused.body(i).name for i in range(fused.nbody)}
    with_hand = load_robot(path, flange="tool0", gripper=gripper, gripper_geoms=True)
    assert with_hand.model.ngeom == robot.model.ngeom + 3
    with pytest.raises(InputError, match=r"no link named 'nope'.*tool0"):
        load_robot(path, flange="nope")
    with pytest.raises(InputError, match="name the flange"):
        load_robot(path)


def test_user_mjcf_arm(tmp_path: Path) -> None:
    path = write_mjcf(tmp_path / "arm6.xml")
    with pytest.raises(InputError, match="velocity"):
        load_robot(path, flange="tool0")
    bare = dataclasses.replace(load_gripper("pr2"), tcp_in_flange=None)
    robot = load_robot(path, flange="tool0", velocity_limits=1.5, gripper=bare)
    assert robot.flange_type == "site"
    np.testing.assert_allclose(robot.velocity_limits, [1.5] * 6)
    rng = np.random.default_rng(1)
    for q in rng.uniform(-ARM6_LIMIT, ARM6_LIMIT, (10, 6)):
        np.testing.assert_allclose(flange_pose(robot, q).as_matrix()[0], arm6_tool0(q), atol=1e-9)
    # no tcp_in_flange: the TCP is the flange
    q = np.full(6, 0.3)
    np.testing.assert_allclose(
        tcp_pose(robot, q).as_matrix(), flange_pose(robot, q).as_matrix(), atol=1e-12
    )
    _round_trip(robot, 2)
    # a TCP offset on a flange site turned by the file's euler angles
    pr2 = load_gripper("pr2")
    assert pr2.tcp_in_flange is not None
    offset = load_robot(path, flange="tool0", velocity_limits=1.5, gripper=pr2)
    np.testing.assert_allclose(
        tcp_pose(offset, q).as_matrix(),
        (flange_pose(offset, q) @ pr2.tcp_in_flange).as_matrix(),
        atol=1e-12,
    )
    np.testing.assert_array_equal(robot.rest, np.zeros(6))  # no keyframe: zero
    np.testing.assert_allclose(robot.position_limits[5], [-2 * np.pi, 2 * np.pi])  # unlimited
    home = (0.1, 0.5, -0.4, 0.3, 0.0, 3.0)
    keyed = write_mjcf(tmp_path / "keyed.xml", wrist_limit=2.0, home=home)
    keyed_rest = load_robot(keyed, flange="tool0", velocity_limits=1.0).rest
    np.testing.assert_allclose(keyed_rest, (*home[:5], 2.0))  # the keyframe, into the limits
    named = load_robot(path, flange="l6", velocity_limits={f"j{i}": 1.0 for i in range(1, 7)})
    assert named.flange_type == "body"
    with pytest.raises(InputError, match=r"available: .*l6.*tool0"):
        load_robot(path, flange="hand", velocity_limits=1.0)


def test_missing_mesh_names_the_file(tmp_path: Path) -> None:
    path = write_urdf(tmp_path / "arm6.urdf", mesh="meshes/upper_arm.stl")
    with pytest.raises(InputError, match=r"meshes/upper_arm\.stl") as info:
        load_robot(path, flange="tool0")
    assert info.value.source == str(path)
    with pytest.raises(InputError, match="no such robot file"):
        load_robot(tmp_path / "missing.urdf", flange="tool0")


@pytest.mark.parametrize(
    "bad",
    [
        {"position_tolerance": 0.0},
        {"max_step": float("nan")},
        {"max_iterations": 0},
        {"restarts": -1},
        {"self_clearance": -0.01},
    ],
)
def test_bad_ik_options_are_refused(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        IKOptions(**bad)
