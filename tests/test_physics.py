"""MuJoCo scenes of the five tasks: they load and step, a scripted grasp does each task, a
scripted bump is detected as a collision."""

import mujoco
import numpy as np
import pytest

from demo2robot.grasp import load_gripper
from demo2robot.retarget import RobotTrajectory
from demo2robot.se3 import SE3, interpolate
from demo2robot.sim import TASKS, moved, simulate
from demo2robot.sim import mujoco_adapter as mj
from demo2robot.sim.physics import (
    build_scene,
    error_profile,
    execute,
    path_distance,
    placed,
    succeeded,
)

GRIPPER = load_gripper("pr2")
RATE = 60.0
#: half a turn about x: from a grasp-point frame (z out of the object) to a TCP (z into it)
FACING = SE3.from_pos_quat([0, 0, 0], [1.0, 0, 0, 0])
#: how deep (m, along the approach) the scripted TCP goes past each task's grasp point
DEPTH = {"cereal": 0.02, "bowl": 0.015, "door": 0.0, "drawer": 0.0, "slide": 0.0}


def robot_grasp(task, seed=0):
    """A gripper grasp ``T_object_tcp`` at the task's grasp point, approaching it along the
    grasp-point frame's -z, closing across the handle, the box or the bowl's rim."""
    g = simulate(task, seed).geometry
    if task == "drawer":  # the hand comes from above; the gripper goes straight in
        bar = [0.5 * g.depth + g.handle_standoff, 0.0, 0.0]
        R = np.column_stack([[0, -1.0, 0], [0, 0, 1.0], [-1.0, 0, 0]])  # z into the front
        return g, SE3(R[None], np.asarray(bar, dtype=float)[None])
    depth = SE3.from_pos_quat([0.0, 0.0, DEPTH[task]], [0, 0, 0, 1])
    return g, g.handle_frame() @ FACING @ depth


def scripted(g, grasp, approach=0.15):
    """Reach the grasp along its approach axis, move the object along its demonstrated path
    holding it, let go and back off."""
    pre = grasp @ SE3.from_pos_quat([0.0, 0.0, -approach], [0, 0, 0, 1])
    jerk = lambda n: (lambda s: 10 * s**3 - 15 * s**4 + 6 * s**5)(np.linspace(0, 1, n))  # noqa: E731
    n1, n2, n3 = int(1.5 * RATE), int(3.0 * RATE), int(1.0 * RATE)
    start, end = g.pose_at([0.0]), g.pose_at([1.0])
    reach = interpolate([0, 1], SE3.concatenate([start @ pre, start @ grasp]), jerk(n1))
    held = g.pose_at(jerk(n2)) @ grasp
    back = interpolate([0, 1], SE3.concatenate([end @ grasp, end @ pre]), jerk(n3))
    labels = ("reach",) * n1 + ("manipulation",) * n2 + ("retreat",) * n3
    tcp = SE3.concatenate([reach, held, back])
    closed = np.array([label == "manipulation" for label in labels])
    return RobotTrajectory(np.arange(len(tcp)) / RATE, tcp, labels, closed)


@pytest.mark.parametrize("task", TASKS)
def test_scene_loads_and_steps_with_the_gripper_at_rest(task):
    g, grasp = robot_grasp(task)
    start = g.pose_at([0.0]) @ grasp @ SE3.from_pos_quat([0, 0, -0.2], [0, 0, 0, 1])
    scene = build_scene(g, GRIPPER, start)
    model = mujoco.MjModel.from_xml_string(scene.xml)
    data = mujoco.MjData(model)
    mj.set_free_joint(model, data, "gripper_free", start)
    mj.set_mocap(model, data, "target", start)
    mujoco.mj_forward(model, data)
    object_start = mj.body_pose(model, data, scene.body)
    for _ in range(500):
        mujoco.mj_step(model, data)
    # the welded gripper stays where it is held, the object where it stands
    drift = mj.body_pose(model, data, "gripper").translation[0] - start.translation[0]
    assert np.linalg.norm(drift) < 0.005
    moved_by = mj.body_pose(model, data, scene.body).translation[0] - object_start.translation[0]
    assert np.linalg.norm(moved_by) < 1e-3
    assert scene.xml.count('angle="radian"') == 1
    # the tracked object frame is where the demonstrator put it
    frame = mj.body_pose(model, data, scene.body) @ scene.body_to_object
    np.testing.assert_allclose(frame.translation, g.pose_at([0.0]).translation, atol=1e-3)


@pytest.mark.parametrize("task", TASKS)
def test_scripted_grasp_does_the_task(task):
    g, grasp = robot_grasp(task)
    traj = scripted(g, grasp)
    scene = build_scene(g, GRIPPER, traj.tcp[0])
    result = execute(scene, traj, GRIPPER)
    assert result.grasped and not result.collisions, result.collisions[:3]
    if scene.joint is None:
        assert placed(result, scene)
    else:
        assert result.travel >= 0.8 * scene.demonstrated_travel
    assert succeeded(result, scene)
    # the compliant arm follows the commanded path within a centimetre
    assert path_distance(result.tcp, result.commanded.translation).max() < 0.01


def test_pushing_the_sliding_door_open_with_one_finger_is_no_success():
    g, grasp = robot_grasp("slide")
    # 5 cm along the closing axis: the bar is beside a finger, not between the fingers
    traj = scripted(g, grasp @ SE3.from_pos_quat([0.0, 0.05, 0.0], [0, 0, 0, 1]))
    scene = build_scene(g, GRIPPER, traj.tcp[0])
    result = execute(scene, traj, GRIPPER)
    assert result.travel >= 0.8 * scene.demonstrated_travel  # the finger pushed it open
    assert not (result.grasped and result.held) and not succeeded(result, scene)


def test_a_carried_object_that_is_not_let_go_of_is_not_placed():
    g, grasp = robot_grasp("cereal")
    traj = scripted(g, grasp)
    # never open: the box is carried back off the shelf with the retreat
    held = RobotTrajectory(traj.timestamps, traj.tcp, traj.labels, np.ones(len(traj), bool))
    scene = build_scene(g, GRIPPER, held.tcp[0])
    result = execute(scene, held, GRIPPER)
    assert result.grasped and not placed(result, scene) and not succeeded(result, scene)


def test_bumping_the_door_is_a_collision():
    g, grasp = robot_grasp("door")
    # 10 cm to the side of the bar and 6 cm deeper: the fingers run into the panel
    traj = scripted(g, grasp @ SE3.from_pos_quat([0.0, 0.1, 0.06], [0, 0, 0, 1]))
    result = execute(build_scene(g, GRIPPER, traj.tcp[0]), traj, GRIPPER)
    assert {name for pair in result.collisions for name in pair} >= {"door_panel"}
    assert result.travel < 0.5 * g.opening_angle


def test_reaching_through_the_table_is_a_collision():
    g, grasp = robot_grasp("bowl")
    # 7 cm lower: the outer finger runs into the table beside the bowl
    traj = scripted(g, grasp @ SE3.from_pos_quat([0.0, 0.0, 0.07], [0, 0, 0, 1]))
    result = execute(build_scene(g, GRIPPER, traj.tcp[0]), traj, GRIPPER)
    assert "table" in {name for pair in result.collisions for name in pair}
    assert not succeeded(result, build_scene(g, GRIPPER, traj.tcp[0]))


def test_a_moved_carry_scene_moves_its_target_with_it():
    g, grasp = robot_grasp("cereal")
    turn = SE3.from_pos_quat([0.05, -0.03, 0.0], [0.0, 0.0, np.sin(0.1), np.cos(0.1)])
    there = moved(g, turn)
    traj = scripted(there, grasp)
    scene = build_scene(there, GRIPPER, traj.tcp[0])
    assert scene.target is not None
    np.testing.assert_allclose(
        scene.target.centre, (turn @ g.pose_at([1.0])).translation[0], atol=1e-12
    )
    assert succeeded(execute(scene, traj, GRIPPER), scene)


def test_quaternion_conventions_round_trip():
    q = np.array([0.1, -0.2, 0.3, 0.9])
    np.testing.assert_array_equal(mj.wxyz_to_xyzw(mj.xyzw_to_wxyz(q)), q)
    assert mj.xyzw_to_wxyz(q)[0] == 0.9


def test_path_distance_is_the_distance_to_the_nearest_point_of_the_path():
    path = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    points = np.array([[0.5, 0.005, 0], [1.2, 0.5, 0], [-0.1, 0, 0], [1.0, 1.0, 0.3]])
    np.testing.assert_allclose(path_distance(points, path), [0.005, 0.2, 0.1, 0.3], atol=1e-12)
    # a follower that lags behind the commanded pose along the path has no error
    dense = np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)])
    assert path_distance(dense[:-5], dense).max() < 1e-12


def test_error_profile_puts_each_error_where_it_happened_along_the_path():
    path = np.column_stack([np.linspace(0, 2.0, 201), np.zeros(201), np.zeros(201)])
    x = np.linspace(0, 2.0, 400)
    lateral = np.where(x > 1.5, 0.01, 0.0)  # 1 cm off the path over its last quarter
    s, err = error_profile(np.column_stack([x, lateral, np.zeros_like(x)]), path, bins=4)
    np.testing.assert_allclose(s, [0.125, 0.375, 0.625, 0.875])
    np.testing.assert_allclose(err, [0.0, 0.0, 0.0, 0.01], atol=1e-12)
