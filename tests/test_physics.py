"""MuJoCo scenes of the door and the drawer: they load and step, a scripted grasp opens them, a
scripted bump into the door is detected."""

import mujoco
import numpy as np
import pytest

from demo2robot.grasp import load_gripper
from demo2robot.retarget import RobotTrajectory
from demo2robot.se3 import SE3, interpolate
from demo2robot.sim import mujoco_adapter as mj
from demo2robot.sim import simulate
from demo2robot.sim.physics import build_scene, execute, path_distance, succeeded

GRIPPER = load_gripper("pr2")
RATE = 60.0


def handle_grasp(task):
    """A gripper grasp of the task's handle bar, ``T_object_tcp``: the TCP on the bar's axis,
    approaching the face the bar stands on, closing across the bar."""
    g = simulate(task, 0).geometry
    if task == "door":
        bar = [g.handle_radius - 0.5 * g.width, g.handle_standoff, g.handle_height - 0.5 * g.height]
        R = np.column_stack([[0, 0, -1.0], [1.0, 0, 0], [0, -1.0, 0]])  # z into the panel
    else:
        bar = [0.5 * g.depth + g.handle_standoff, 0.0, 0.0]
        R = np.column_stack([[0, -1.0, 0], [0, 0, 1.0], [-1.0, 0, 0]])  # z into the front
    assert np.isclose(np.linalg.det(R), 1.0)
    return g, SE3(R[None], np.asarray(bar, dtype=float)[None])


def scripted(g, grasp, approach=0.15):
    """Reach the grasp along its approach axis, move the object through its whole
    demonstrated travel holding it, let go and back off."""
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


@pytest.mark.parametrize("task", ["door", "drawer"])
def test_scene_loads_and_steps_with_the_gripper_at_rest(task):
    g, grasp = handle_grasp(task)
    start = g.pose_at([0.0]) @ grasp @ SE3.from_pos_quat([0, 0, -0.2], [0, 0, 0, 1])
    scene = build_scene(g, GRIPPER, start)
    model = mujoco.MjModel.from_xml_string(scene.xml)
    data = mujoco.MjData(model)
    mj.set_free_joint(model, data, "gripper_free", start)
    mj.set_mocap(model, data, "target", start)
    for _ in range(500):
        mujoco.mj_step(model, data)
    # the welded gripper stays where it is held, the object where it stands
    drift = mj.body_pose(model, data, "gripper").translation[0] - start.translation[0]
    assert np.linalg.norm(drift) < 0.005
    assert abs(mj.joint_position(data, scene.joint)) < 1e-3
    assert scene.xml.count('angle="radian"') == 1


@pytest.mark.parametrize("task", ["door", "drawer"])
def test_scripted_grasp_moves_the_object_its_whole_way(task):
    g, grasp = handle_grasp(task)
    traj = scripted(g, grasp)
    scene = build_scene(g, GRIPPER, traj.tcp[0])
    result = execute(scene, traj, GRIPPER)
    assert result.grasped and not result.collisions
    assert result.travel >= 0.8 * scene.demonstrated_travel
    assert succeeded(result, scene)
    # the welded gripper follows the commanded path within a centimetre
    assert path_distance(result.tcp, result.commanded.translation).mean() < 0.01


def test_bumping_the_door_is_a_collision():
    g, grasp = handle_grasp("door")
    # 10 cm to the side of the bar and 6 cm deeper: the fingers run into the panel
    traj = scripted(g, grasp @ SE3.from_pos_quat([0.0, 0.1, 0.06], [0, 0, 0, 1]))
    result = execute(build_scene(g, GRIPPER, traj.tcp[0]), traj, GRIPPER)
    assert ("gripper_finger_right", "door_panel") in result.collisions or (
        "gripper_finger_left",
        "door_panel",
    ) in result.collisions
    assert result.travel < 0.5 * g.opening_angle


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
