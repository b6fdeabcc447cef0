"""The whole chain on the simulated demonstrator: learn a door and a drawer from three raw
demonstrations each, generate for the object standing elsewhere, compare with the truth."""

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from demo2robot.cli import app
from demo2robot.evaluation import door_arc_check
from demo2robot.grasp import collides, load_gripper, object_from_mesh
from demo2robot.io import read_trajectory
from demo2robot.pipeline import learn
from demo2robot.se3 import SE3
from demo2robot.sim import write_demonstrations
from demo2robot.sim.meshes import object_mesh

RATE = 30.0
#: where the object stands for generation, relative to where it was demonstrated
MOVE = SE3.from_pos_quat([0.15, -0.2, 0.05], Rotation.from_euler("z", 25, degrees=True).as_quat())


def demonstrations(task, folder, seeds=(0, 1, 2)):
    return write_demonstrations(task, folder, seeds)


def generated(task, tmp_path):
    geometry, dirs = demonstrations(task, tmp_path)
    model = object_from_mesh(object_mesh(geometry))
    learned = learn(dirs, model, "pr2")
    moved = MOVE @ geometry.pose_at([0.0])
    traj = learned.model.generate(moved, RATE)
    m = np.asarray(traj.labels) == "manipulation"
    return geometry, model, learned, traj, m


def common_checks(model, learned, traj, m):
    assert traj.gripper_closed[m].all() and not traj.gripper_closed[~m].any()
    steps = np.linalg.norm(np.diff(traj.tcp.translation, axis=0), axis=1)
    inside = np.flatnonzero(m)
    assert steps[inside[0] - 1 : inside[-1] + 1].max() < 0.03
    assert not collides(model, load_gripper("pr2"), learned.grasp.grasp)
    assert learned.grasp.object_in_gripper


def test_door_learnt_and_opened_elsewhere(tmp_path):
    g, model, learned, traj, m = generated("door", tmp_path)
    common_checks(model, learned, traj, m)
    arc = door_arc_check(g, MOVE, traj.tcp, traj.labels, learned.grasp.grasp)
    assert arc.radius_error < 0.01  # on the grasp point's circle about the moved hinge
    assert abs(arc.sweep - arc.opening) < 0.1 * arc.opening
    assert arc.max_step < 0.03


def test_drawer_learnt_and_pulled_elsewhere(tmp_path):
    g, model, learned, traj, m = generated("drawer", tmp_path)
    common_checks(model, learned, traj, m)
    direction = MOVE.rotation[0] @ np.asarray(g.pull_direction)
    p = traj.tcp.translation[m] - traj.tcp.translation[m][0]
    along = p @ direction
    assert np.linalg.norm(p - np.outer(along, direction), axis=1).max() < 0.01  # a straight line
    assert abs((along[-1] - along[0]) - g.pull_length) < 0.1 * g.pull_length


@pytest.mark.parametrize("with_plot", [True])
def test_learn_and_generate_on_the_command_line(tmp_path, with_plot):
    geometry, dirs = demonstrations("drawer", tmp_path, seeds=(3, 4))
    mesh = tmp_path / "drawer.stl"
    object_mesh(geometry).export(mesh)
    model, fig = tmp_path / "drawer.json", tmp_path / "drawer.png"
    runner = CliRunner()
    args = ["learn", *dirs, "--mesh", mesh, "-o", model] + (["--plot", fig] if with_plot else [])
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    assert fig.read_bytes()[:4] == b"\x89PNG"
    pose = MOVE @ geometry.pose_at([0.0])
    out = tmp_path / "out"
    values = [*pose.translation[0], *pose.quat_xyzw[0]]
    r = runner.invoke(
        app,
        [
            "generate",
            str(model),
            "--object-pose",
            *map(str, values),
            "--rate",
            "20",
            "-o",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    tcp = read_trajectory(out / "tcp.tum")
    lines = (out / "segments.csv").read_text().splitlines()
    assert lines[0] == "timestamp,segment,gripper"
    rows = [line.split(",") for line in lines[1:]]
    assert len(rows) == len(tcp)
    assert {r[2] for r in rows if r[1] == "manipulation"} == {"closed"}
    assert {r[2] for r in rows if r[1] != "manipulation"} == {"open"}
    assert np.allclose(np.diff(tcp.timestamps), 1 / 20, atol=2e-3)
    # a bad pose or model exits 2 with one line and writes nothing
    bad = runner.invoke(
        app, ["generate", str(model), "--object-pose", *["0"] * 7, "-o", str(tmp_path / "x")]
    )
    assert bad.exit_code == 2 and "non-zero quaternion" in bad.output
    assert not (tmp_path / "x").exists()
    bad = runner.invoke(
        app, ["generate", str(mesh), "--object-pose", *map(str, values), "-o", str(tmp_path / "y")]
    )
    assert bad.exit_code == 2 and "not a text file" in bad.output


@pytest.fixture(scope="module")
def door(tmp_path_factory):
    geometry, dirs = demonstrations("door", tmp_path_factory.mktemp("door"), seeds=(0, 1))
    return dirs, object_from_mesh(object_mesh(geometry))


def test_without_adaption_the_flange_goes_where_the_hand_went(door):
    """§VI-A's baseline: from the interpolated tracks, no grasp adaption, the gripper's own
    frame (the flange, 8.25 cm behind the PR2's TCP along its approach) at X_h at every stamp;
    ``hand_at="tcp"`` puts the TCP there instead."""
    dirs, model = door
    spec = load_gripper("pr2")
    depth = float(spec.tcp_in_flange.translation[0, 2])
    for hand_at, expected in (("flange", depth), ("tcp", 0.0)):
        learned = learn(dirs, model, spec, corrected=False, adapted=False, hand_at=hand_at)
        for demo, robot in zip(learned.demonstrations, learned.robot, strict=True):
            hand = demo.hand.poses  # time-matched and interpolated, not corrected
            np.testing.assert_allclose(robot.timestamps, demo.hand.timestamps)
            offset = robot.tcp.translation - hand.translation
            approach = hand.rotation[:, :, 2]  # the hand's z, which the gripper's takes
            np.testing.assert_allclose(np.linalg.norm(offset, axis=1), expected, atol=1e-9)
            np.testing.assert_allclose(np.einsum("ij,ij->i", offset, approach), expected, atol=1e-9)
            np.testing.assert_allclose(robot.tcp.rotation, hand.rotation, atol=1e-9)
    with pytest.raises(ValueError, match="hand_at"):
        learn(dirs, model, spec, corrected=False, adapted=False, hand_at="palm")


def test_interpolated_tracks_are_retargeted_by_eq_11(door):
    """§VI-C's comparison: with grasp adaption from the interpolated tracks, the gripper
    holds the adapted grasp on the interpolated object through the manipulation (eq. 11),
    not the interpolated hand."""
    dirs, model = door
    learned = learn(dirs, model, "pr2", corrected=False, adapted=True)
    for demo, robot in zip(learned.demonstrations, learned.robot, strict=True):
        m = np.asarray(robot.labels) == "manipulation"
        in_object = demo.obj.poses[m].inv() @ robot.tcp[m]
        np.testing.assert_allclose(
            in_object.translation,
            learned.grasp.grasp.translation[np.zeros(int(m.sum()), dtype=int)],
            atol=1e-9,
        )
        in_hand = demo.hand.poses[m].inv() @ robot.tcp[m]
        assert np.ptp(in_hand.translation, axis=0).max() > 1e-3  # the hand moved in the grasp
