"""MuJoCo scenes of the five tasks with the arm: they load and hold still, scripted motions
planned by the arm's IK and executed through its joint actuators do each task, a push with one
finger or a carried object not let go of is no success, a bump is a collision, and an
execution's outcome is its first failure in time."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_arm import dh_flange

from demo2robot.arm import joint_trajectory, load_robot
from demo2robot.grasp import load_gripper
from demo2robot.retarget import RobotTrajectory
from demo2robot.se3 import SE3, interpolate
from demo2robot.sim import TASKS, moved, simulate
from demo2robot.sim import mujoco_adapter as mj
from demo2robot.sim.physics import (
    Execution,
    Plan,
    Scene,
    build_scene,
    error_profile,
    execute,
    outcome,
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


#: where the arm stands for each scripted task, relative to the grasp: (how far behind it
#: along the approach, how far below it, how far to its left), m; door, slide and cereal found
#: by hand, bowl and drawer by demo2robot.arm.stand.choose_stand over a grid, each in reach of
#: the whole scripted motion
STANDS = {
    "door": (0.65, 0.45, 0.0),
    "slide": (0.5, 0.2, 0.0),
    "cereal": (0.5, 0.5, 0.0),
    "bowl": (0.5, 0.45, 0.2),
    "drawer": (0.65, 0.2, 0.2),
}


def stand(g, grasp, behind, below, left):
    """The arm's base facing the grasp's approach direction in the floor plane (its x axis
    where it approaches from above)."""
    T = g.pose_at([0.0]) @ grasp
    R = T.rotation[0]
    a = R[:, 2] if np.linalg.norm(R[:2, 2]) > 0.3 else R[:, 0]
    forward = a[:2] / np.linalg.norm(a[:2])
    side = np.array([-forward[1], forward[0]])
    xy = T.translation[0, :2] - behind * forward + left * side
    yaw = np.arctan2(forward[1], forward[0])
    quat = Rotation.from_euler("z", yaw).as_quat()
    return SE3.from_pos_quat([xy[0], xy[1], T.translation[0, 2] - below], quat)


def planned(task, grasp_offset=None, g=None, traj=None):
    """The arm at the task's stand (for the scripted grasp, in the scene ``g``, default the
    task's) and the joints of the scripted motion, with the grasp moved by ``grasp_offset``,
    or along ``traj``."""
    g0, grasp = robot_grasp(task)
    g = g0 if g is None else g
    base = stand(g, grasp, *STANDS[task])
    if grasp_offset is not None:
        grasp = grasp @ grasp_offset
    traj = scripted(g, grasp) if traj is None else traj
    robot = load_robot("panda", gripper=GRIPPER, base_pose=base)
    plan = Plan.of(traj, joint_trajectory(robot, traj.timestamps, traj.tcp))
    return g, robot, plan


def run_planned(g, robot, plan):
    scene = build_scene(g, robot, GRIPPER, plan.joints[0])
    return scene, execute(scene, plan)


@pytest.mark.parametrize("task", TASKS)
def test_the_arm_holds_still_at_its_start_and_the_object_stays_where_it_stands(task):
    g, robot, plan = planned(task)
    q0 = plan.joints[:1].repeat(2, axis=0)
    hold = Plan(np.array([0.0, 1.0]), q0, np.zeros(2, bool), plan.tcp[[0, 0]])
    scene = build_scene(g, robot, GRIPPER, q0[0])
    run = execute(scene, hold)
    # the arm holds its joints against gravity (the TCP within a millimetre of its start)
    assert np.linalg.norm(run.tcp - plan.tcp.translation[0], axis=1).max() < 1e-3
    # the tracked object frame is where the demonstrator put it, and stays there
    np.testing.assert_allclose(run.object_pose.translation, g.pose_at([0.0]).translation, atol=1e-3)
    assert run.object_speed < 1e-3 and not run.collisions and not run.grasped


@pytest.mark.parametrize("task", TASKS)
def test_the_arm_does_the_scripted_task(task):
    g, robot, plan = planned(task)
    scene, run = run_planned(g, robot, plan)
    assert run.grasped and run.held and not run.collisions, run.collisions[:3]
    if scene.joint is None:
        assert placed(run, scene)
    else:  # the mechanism moved as far as demonstrated, nearly
        assert run.travel >= 0.8 * scene.demonstrated_travel
    assert outcome(run, scene) is None and succeeded(run, scene)
    # the compliant arm stays within a centimetre of the commanded path, which is where
    # Franka's DH table puts the TCP for the planned joints (not the IK's own figures)
    T = np.array([dh_flange(q) for q in plan.joints]) @ robot.tcp_in_flange.as_matrix()[0]
    world = robot.base_pose.as_matrix()[0] @ T
    np.testing.assert_allclose(world[:, :3, 3], plan.tcp.translation, atol=2e-3)
    assert path_distance(run.tcp, plan.tcp.translation).max() < 0.01


def test_pushing_the_sliding_door_open_with_one_finger_is_no_success():
    # 5 cm along the closing axis: the bar is beside a finger, not between the fingers
    scene, run = run_planned(*planned("slide", SE3.from_pos_quat([0, 0.05, 0], [0, 0, 0, 1])))
    assert run.travel >= 0.8 * scene.demonstrated_travel  # the finger pushed it open
    assert not (run.grasped and run.held) and not succeeded(run, scene)


def test_a_carried_object_that_is_not_let_go_of_is_not_placed():
    g, grasp = robot_grasp("cereal")
    traj = scripted(g, grasp)
    # never open: the box is carried back off the shelf with the retreat
    held = RobotTrajectory(traj.timestamps, traj.tcp, traj.labels, np.ones(len(traj), bool))
    scene, run = run_planned(*planned("cereal", traj=held))
    assert run.grasped and not placed(run, scene) and not succeeded(run, scene)


def test_the_arm_bumping_the_door_is_a_collision_before_the_grasp():
    # 10 cm to the side of the bar and 6 cm deeper: the fingers run into the panel
    scene, run = run_planned(*planned("door", SE3.from_pos_quat([0.0, 0.1, 0.06], [0, 0, 0, 1])))
    assert "door_panel" in {other for _, other in run.collisions}
    assert run.collision_time is not None and run.collision_time <= run.grasp_due
    assert outcome(run, scene) == "collision"


def test_reaching_through_the_table_is_a_collision():
    # 6 cm across and 8 cm lower: the fingers come down on the table beside the bowl
    scene, run = run_planned(*planned("bowl", SE3.from_pos_quat([0, 0.06, 0.08], [0, 0, 0, 1])))
    assert run.collisions[0][1] == "table" and not run.grasped
    assert run.collision_time is not None and run.collision_time <= run.grasp_due
    assert outcome(run, scene) == "collision" and not succeeded(run, scene)


def test_a_moved_carry_scene_moves_its_target_with_it():
    g, _ = robot_grasp("cereal")
    turn = SE3.from_pos_quat([0.05, -0.03, 0.0], [0.0, 0.0, np.sin(0.1), np.cos(0.1)])
    there = moved(g, turn)
    scene, run = run_planned(*planned("cereal", g=there))
    assert scene.target is not None
    np.testing.assert_allclose(
        scene.target.centre, (turn @ g.pose_at([1.0])).translation[0], atol=1e-12
    )
    assert placed(run, scene) and succeeded(run, scene)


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


def _touching(robot_geom, other_geom):
    """A model of two overlapping boxes, stepped once: the robot's geom on the other."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        f"""<mujoco><worldbody>
        <body><freejoint/><geom name="{robot_geom}" type="box" size="0.05 0.05 0.05"/></body>
        <body pos="0.09 0 0"><freejoint/>
          <geom name="{other_geom}" type="box" size="0.05 0.05 0.05"/></body>
        </worldbody></mujoco>"""
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.mark.parametrize(
    ("robot_geom", "other_geom", "grasped", "collides"),
    [
        ("arm_link2_housing", "door_panel", True, True),  # the door swung into the arm
        ("arm_link2_housing", "handle_bar", True, True),  # a link is never on the object
        ("gripper_palm", "door_panel", True, False),  # the hand holding the door may touch it
        ("gripper_palm", "door_panel", False, True),  # ... not before its grasp
        ("gripper_palm", "handle_bar", False, False),  # the grasp's own part
        ("gripper_palm", "table", True, True),  # the furniture never
    ],
)
def test_what_counts_as_a_collision(robot_geom, other_geom, grasped, collides):
    from demo2robot.sim.physics import _Watch

    model, data = _touching(robot_geom, other_geom)
    names = mj.geom_names(model)
    scene = Scene("", "object", SE3.identity(), ("handle_bar",), furniture=("table",))
    arm = np.array([n.startswith("arm_") for n in names])
    gripper = np.array([n.startswith("gripper_") for n in names])
    closing = np.array([False, True])
    watch = _Watch(scene, names, gripper, arm, np.zeros(len(names), bool), closing, 0.4)
    watch.grasped = grasped
    assert data.ncon > 0
    watch.step(0, data)
    assert bool(watch.collisions) == collides
