"""The arm in the tasks' scenes: scripted motions planned by the arm's IK and executed through
its joint actuators do the task; a bump is a collision; an execution's outcome is its first
failure in time."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_arm import dh_flange
from test_physics import GRIPPER, robot_grasp, scripted

from demo2robot.arm import joint_trajectory, load_robot
from demo2robot.se3 import SE3
from demo2robot.sim.physics import (
    Execution,
    Plan,
    Scene,
    build_arm_scene,
    execute_arm,
    outcome,
    path_distance,
)

#: where the arm stands for each scripted task, relative to the grasp: (how far behind it
#: along the approach, how far below it, how far to its left), m; each found to be in reach
#: of the whole scripted motion
STANDS = {"door": (0.65, 0.45, 0.0), "slide": (0.5, 0.2, 0.0), "cereal": (0.5, 0.5, 0.0)}


def stand(g, grasp, behind, below, left):
    """The arm's base facing the grasp's approach direction in the floor plane."""
    T = g.pose_at([0.0]) @ grasp
    a = T.rotation[0][:, 2]
    forward = a[:2] / np.linalg.norm(a[:2])
    side = np.array([-forward[1], forward[0]])
    xy = T.translation[0, :2] - behind * forward + left * side
    yaw = np.arctan2(forward[1], forward[0])
    quat = Rotation.from_euler("z", yaw).as_quat()
    return SE3.from_pos_quat([xy[0], xy[1], T.translation[0, 2] - below], quat)


def planned(task, grasp_offset=None):
    g, grasp = robot_grasp(task)
    base = stand(g, grasp, *STANDS[task])
    if grasp_offset is not None:
        grasp = grasp @ grasp_offset
    traj = scripted(g, grasp)
    robot = load_robot("panda", gripper=GRIPPER, base_pose=base)
    plan = Plan.of(traj, joint_trajectory(robot, traj.timestamps, traj.tcp))
    return g, robot, plan


@pytest.mark.parametrize("task", sorted(STANDS))
def test_the_arm_does_the_scripted_task(task):
    g, robot, plan = planned(task)
    scene = build_arm_scene(g, robot, GRIPPER, plan.joints[0])
    run = execute_arm(scene, plan)
    assert run.grasped and run.held and not run.collisions, run.collisions[:3]
    if scene.joint is not None:  # the mechanism moved as far as demonstrated, nearly
        assert run.travel >= 0.8 * scene.demonstrated_travel
    assert outcome(run, scene) is None
    # the compliant arm stays within a centimetre of the commanded path, which is where
    # Franka's DH table puts the TCP for the planned joints (not the IK's own figures)
    T = np.array([dh_flange(q) for q in plan.joints]) @ robot.tcp_in_flange.as_matrix()[0]
    world = robot.base_pose.as_matrix()[0] @ T
    np.testing.assert_allclose(world[:, :3, 3], plan.tcp.translation, atol=2e-3)
    assert path_distance(run.tcp, plan.tcp.translation).max() < 0.01


def test_the_arm_bumping_the_door_is_a_collision_before_the_grasp():
    # 10 cm to the side of the bar and 6 cm deeper: the fingers run into the panel
    g, robot, plan = planned("door", SE3.from_pos_quat([0.0, 0.1, 0.06], [0, 0, 0, 1]))
    scene = build_arm_scene(g, robot, GRIPPER, plan.joints[0])
    run = execute_arm(scene, plan)
    assert "door_panel" in {other for _, other in run.collisions}
    assert run.collision_time is not None and run.collision_time <= run.grasp_due
    assert outcome(run, scene) == "collision"


def _execution(**kw):
    base = dict(
        times=np.linspace(0.002, 10.0, 5000),
        tcp=np.zeros((5000, 3)),
        commanded=SE3.identity(2),
        travel=1.0,
        object_pose=SE3.identity(),
        object_speed=0.0,
        grasped=True,
        held=True,
        grasp_due=2.0,
    )
    base.update(kw)
    return Execution(**base)


def test_the_outcome_is_the_first_failure_in_time():
    scene = Scene("", "object", SE3.identity(), ("handle",), "hinge", 1.0)
    assert outcome(_execution(), scene) is None
    assert outcome(_execution(travel=0.5), scene) == "not_done"
    assert outcome(_execution(held=False), scene) == "not_done"
    assert outcome(_execution(grasped=False, collision_time=3.0), scene) == "no_grasp"
    assert outcome(_execution(grasped=False, collision_time=1.0), scene) == "collision"
    late = _execution(collision_time=9.0, travel=0.5)  # a collision comes before the end
    assert outcome(late, scene) == "collision"
