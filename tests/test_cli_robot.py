"""`demo2robot generate --robot`: joint trajectories for the built-in panda and for a user's
URDF and MJCF arm, checked by forward kinematics written in the tests (Franka's DH table, the
test arm's own product of transforms), not by the arm module's own."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation
from test_arm import ARM6_VELOCITY, arm6_tool0, dh_flange, write_mjcf, write_urdf

from demo2robot.cli import app
from demo2robot.grasp.gripper import parse_gripper
from demo2robot.io import read_trajectory
from demo2robot.io.outputs import read_joints_csv
from demo2robot.se3 import SE3

runner = CliRunner()
#: where the door of the bundled example stands for the arms: in reach of both
OBJECT_POSE = ["0.1", "0", "0.45", "0", "0", "0.7071068", "0.7071068"]
ARM6_OBJECT_POSE = ["0.1", "-0.45", "0.4", "0", "0", "0", "1"]


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """The model `demo2robot demo` learns from the bundled door example."""
    out = tmp_path_factory.mktemp("demo") / "out"
    r = runner.invoke(app, ["demo", "-o", str(out)])
    assert r.exit_code == 0, r.output
    return out / "model.json"


def generate(model, out, *args, pose=OBJECT_POSE):
    return runner.invoke(
        app, ["generate", str(model), "--object-pose", *pose, "-o", str(out), *args]
    )


def angle_deg(A, B):
    return np.rad2deg(Rotation.from_matrix(np.swapaxes(A, -1, -2) @ B).magnitude())


def check_output(out, fk_world_tcp, velocity):
    """Every row's FK within 2 mm and 1 degree of tcp.tum, joints within robot.json's limits,
    no step faster than the velocity limits, one timeline for the three files."""
    tcp = read_trajectory(out / "tcp.tum")
    stamps, names, q, closed = read_joints_csv(out / "joints.csv")
    robot = json.loads((out / "robot.json").read_text())
    assert names == robot["joints"]
    np.testing.assert_allclose(stamps, tcp.timestamps, atol=1e-9)
    segments = (out / "segments.csv").read_text().splitlines()[1:]
    np.testing.assert_allclose([float(s.split(",")[0]) for s in segments], stamps, atol=1e-9)
    assert [s.split(",")[2] == "closed" for s in segments] == list(closed)
    T = fk_world_tcp(q)
    dist = np.linalg.norm(T[:, :3, 3] - tcp.positions, axis=1)
    turn = angle_deg(T[:, :3, :3], tcp.poses.rotation)
    assert dist.max() < 0.002 and turn.max() < 1.0, (dist.max(), turn.max())
    limits = np.asarray(robot["limits"]["position"])
    assert np.all(q >= limits[:, 0] - 1e-9) and np.all(q <= limits[:, 1] + 1e-9)
    np.testing.assert_allclose(robot["limits"]["velocity"], velocity)
    speed = np.abs(np.diff(q, axis=0)) / np.diff(stamps)[:, None]
    assert np.all(speed <= np.asarray(velocity) * (1 + 1e-6))
    return robot, stamps, dist.max()


def world_tcp(base, flange_fk, tcp_in_flange):
    """``T_world_base · T_base_flange(q) · T_flange_tcp`` for joint rows (m, n)."""

    def fk(q):
        return np.array([base @ flange_fk(row) @ tcp_in_flange for row in q])

    return fk


def matrix(record):
    return SE3.from_pos_quat(record["position"], record["quaternion_xyzw"]).as_matrix()[0]


def test_the_panda_follows_the_generated_motion(model, tmp_path):
    out = tmp_path / "gen"
    base = ["0.02", "-0.03", "0.01", "0", "0", "0.0871557", "0.9961947"]  # 10 degrees of yaw
    r = generate(model, out, "--robot", "panda", "--base-pose", *base)
    assert r.exit_code == 0, r.output
    robot = json.loads((out / "robot.json").read_text())
    assert robot["name"] == "panda" and robot["model"] == "panda"
    assert robot["joints"] == [f"joint{i}" for i in range(1, 8)]
    np.testing.assert_allclose(robot["base_pose"], [float(v) for v in base], atol=1e-7)
    gripper = parse_gripper(robot["gripper"], "robot.json")
    model_gripper = json.loads(model.read_text())["gripper"]
    assert gripper.name == model_gripper["name"] == "pr2"  # the model's gripper, mounted
    np.testing.assert_allclose(robot["tcp_in_flange"]["position"], [0, 0, 0.0825], atol=1e-12)
    fk = world_tcp(
        matrix({"position": robot["base_pose"][:3], "quaternion_xyzw": robot["base_pose"][3:]}),
        dh_flange,
        matrix(robot["tcp_in_flange"]),
    )
    velocity = [2.175] * 4 + [2.61] * 3
    check_output(out, fk, velocity)


def test_a_pose_out_of_reach_exits_2_naming_its_stamp(model, tmp_path):
    out = tmp_path / "far"
    r = generate(model, out, "--robot", "panda", "--base-pose", "3", "0", "0", "0", "0", "0", "1")
    assert r.exit_code == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "pose at t = 0.0 s is out of reach" in err[0] and "cm" in err[0]
    assert not out.exists()


def test_options_of_the_arm_need_an_arm(model, tmp_path):
    r = generate(model, tmp_path / "x", "--flange", "tool0")
    assert r.exit_code == 2 and "need --robot" in r.stderr
    assert not (tmp_path / "x").exists()


def test_a_users_urdf_arm_is_driven_through_the_same_command(model, tmp_path):
    """The test's 6-DoF arm of capsules, its tool0 on a fixed joint."""
    path = write_urdf(tmp_path / "arm6.urdf")
    out = tmp_path / "gen"
    r = generate(model, out, "--robot", str(path), "--flange", "tool0", pose=ARM6_OBJECT_POSE)
    assert r.exit_code == 0, r.output
    robot = json.loads((out / "robot.json").read_text())
    assert robot["name"] == "arm6" and robot["model"] == str(path)
    assert robot["joints"] == [f"j{i}" for i in range(1, 7)]
    fk = world_tcp(np.eye(4), arm6_tool0, matrix(robot["tcp_in_flange"]))
    check_output(out, fk, list(ARM6_VELOCITY))


def test_a_users_mjcf_arm_is_driven_through_the_same_command(model, tmp_path):
    """The same 6-DoF arm as MJCF, its tool0 a site, its wrist unlimited as the URDF's."""
    path = write_mjcf(tmp_path / "arm6.xml")
    out = tmp_path / "gen"
    r = generate(
        model, out, "--robot", str(path), "--flange", "tool0", "--velocity-limit", "2",
        pose=ARM6_OBJECT_POSE,
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    robot = json.loads((out / "robot.json").read_text())
    assert robot["name"] == "arm6" and robot["model"] == str(path)
    fk = world_tcp(np.eye(4), arm6_tool0, matrix(robot["tcp_in_flange"]))
    check_output(out, fk, [2.0] * 6)


def test_a_wrist_limit_the_motion_needs_past_is_out_of_reach(model, tmp_path):
    """With its wrist bounded to ±2.5 rad the arm cannot turn the gripper as far as the door
    needs: exit 2, naming a stamp of the motion, nothing written."""
    path = write_mjcf(tmp_path / "arm6.xml", wrist_limit=2.5)
    out = tmp_path / "gen"
    r = generate(
        model, out, "--robot", str(path), "--flange", "tool0", "--velocity-limit", "2",
        pose=ARM6_OBJECT_POSE,
    )  # fmt: skip
    assert r.exit_code == 2
    assert not out.exists()
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "is out of reach" in err[0] and "j6 at its limit" in err[0], err
    stamp = float(err[0].split("pose at t = ")[1].split(" s ")[0])
    plain = generate(model, tmp_path / "plain", pose=ARM6_OBJECT_POSE)
    assert plain.exit_code == 0
    stamps = read_trajectory(tmp_path / "plain" / "tcp.tum").timestamps
    assert np.min(np.abs(stamps - stamp)) < 1e-9 and stamp > stamps[0]  # a pose mid-motion


def test_a_users_mjcf_arm_slower_than_the_motion_is_slowed_down(model, tmp_path):
    """The panda written out as a user's MJCF (its flange a site, its rest the straight
    zero posture), with joints limited to 0.4 rad/s: the demonstrated speed needs more, so
    the trajectory is slowed, all three files on the new stamps."""
    from demo2robot.arm import panda_mjcf

    path = tmp_path / "arm.xml"
    path.write_text(panda_mjcf(gripper_geoms=False))
    out = tmp_path / "gen"
    r = generate(model, out, "--robot", str(path), "--flange", "flange", "--velocity-limit", "0.4")
    assert r.exit_code == 0, r.output
    assert "slowed" in r.output
    robot = json.loads((out / "robot.json").read_text())
    fk = world_tcp(np.eye(4), dh_flange, matrix(robot["tcp_in_flange"]))
    _, stamps, _ = check_output(out, fk, [0.4] * 7)
    plain = generate(model, tmp_path / "plain")
    original = read_trajectory(tmp_path / "plain" / "tcp.tum").timestamps
    assert plain.exit_code == 0 and stamps[-1] - stamps[0] > 1.05 * (original[-1] - original[0])
