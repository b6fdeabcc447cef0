"""`adapt-grasp` and `sample-grasps` on the command line: outputs and errors."""

import json

import numpy as np
import trimesh
from click.testing import CliRunner
from scipy.spatial.transform import Rotation
from test_grasp import gripper_clear_of_box

from demo2robot.cli import app
from demo2robot.io import write_segments_csv, write_tum
from demo2robot.io.outputs import read_grasps_json
from demo2robot.se3 import SE3
from demo2robot.trajectory import Trajectory

runner = CliRunner()
APPROACH_X = Rotation.from_euler("y", 90, degrees=True)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def corrected_folder(path, hand_in_object, seed=0, n=40):
    """A folder as `correct` writes it: the object still at a pose, the hand holding it."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    obj = SE3.from_pos_quat([0.6, 0.1, 0.8], Rotation.from_euler("z", 30, degrees=True).as_quat())
    obj = SE3(np.repeat(obj.rotation, n, 0), np.repeat(obj.translation, n, 0))
    noise = SE3.exp(rng.normal(scale=0.002, size=(n, 6)))
    hand = obj @ hand_in_object @ noise
    path.mkdir()
    write_tum(path / "hand.tum", Trajectory.from_poses(t, hand))
    write_tum(path / "object.tum", Trajectory.from_poses(t, obj))
    labels = ["reach"] * 5 + ["manipulation"] * (n - 10) + ["retreat"] * 5
    write_segments_csv(path / "segments.csv", t, labels, np.ones(n), np.ones(n))
    return path


def box_mesh(tmp_path, size=(0.20, 0.06, 0.25)):
    path = tmp_path / "box.stl"
    trimesh.creation.box(size).export(path)
    return path


def test_adapt_grasp_writes_the_grasp_and_a_figure(tmp_path):
    grasp = SE3.from_pos_quat([-0.07, 0.01, 0.05], APPROACH_X.as_quat())
    demos = [corrected_folder(tmp_path / f"d{i}", grasp, seed=i) for i in range(2)]
    out, fig = tmp_path / "grasp.json", tmp_path / "grasp.png"
    r = invoke("adapt-grasp", *demos, "--mesh", box_mesh(tmp_path), "-o", out, "--plot", fig)
    assert r.exit_code == 0, r.output
    record = json.loads(out.read_text())
    for key in ("position", "quaternion_xyzw", "psi", "d_g", "d_d", "seconds"):
        assert key in record
    assert record["object_in_gripper"] is True and record["collision_free"] is True
    assert abs(np.linalg.norm(record["quaternion_xyzw"]) - 1) < 1e-9
    # the written grasp misses the box, by the boxes' separating axes (not the file's flag)
    written = SE3.from_pos_quat(record["position"], record["quaternion_xyzw"])
    assert gripper_clear_of_box(written, np.zeros(3), np.array([0.20, 0.06, 0.25]) / 2)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in r.output


def test_infeasible_grasp_exits_2_and_writes_nothing(tmp_path):
    grasp = SE3.from_pos_quat([-0.12, 0.0, 0.0], APPROACH_X.as_quat())
    demo = corrected_folder(tmp_path / "d", grasp)
    out = tmp_path / "grasp.json"
    r = invoke("adapt-grasp", demo, "--mesh", box_mesh(tmp_path, (0.2, 0.2, 0.2)), "-o", out)
    assert r.exit_code == 2
    assert "does not fit in the gripper" in r.output
    assert not out.exists() and list(tmp_path.glob(".grasp.json*")) == []


def test_bad_inputs_exit_2_with_one_line(tmp_path):
    grasp = SE3.from_pos_quat([-0.07, 0.0, 0.0], APPROACH_X.as_quat())
    demo = corrected_folder(tmp_path / "d", grasp)
    mesh = box_mesh(tmp_path)
    bad_mesh = tmp_path / "bad.ply"
    bad_mesh.write_text("ply\nnonsense\n")
    bad_spec = tmp_path / "g.toml"
    bad_spec.write_text("max_opening = 0.09\n")
    cases = [
        (["adapt-grasp", tmp_path / "nowhere", "--mesh", mesh], "not a folder"),
        (["adapt-grasp", demo, "--mesh", bad_mesh], "bad.ply"),
        (["adapt-grasp", demo, "--mesh", mesh, "--gripper", bad_spec], "missing finger_length"),
        (["adapt-grasp", demo, "--mesh", mesh, "--gripper", "nope"], "no such gripper preset"),
        (["adapt-grasp", demo, "--mesh", mesh, "-w", "1.5"], "w must lie in [0, 1]"),
    ]
    for args, message in cases:
        out = tmp_path / "grasp.json"
        r = invoke(*args, "-o", out)
        assert r.exit_code == 2, (args, r.output)
        assert message in r.output, (args, r.output)
        assert len(r.output.strip().splitlines()) == 1
        assert not out.exists()


def test_sampled_grasps_feed_adapt_grasp(tmp_path):
    mesh = box_mesh(tmp_path)
    grasps = tmp_path / "grasps.json"
    r = invoke("sample-grasps", "--mesh", mesh, "-o", grasps, "--count", 20)
    assert r.exit_code == 0, r.output
    planned = read_grasps_json(grasps)
    assert len(planned) == 20
    # every sampled grasp closes across the box's 6 cm side: its closing axis is the y axis
    assert np.all(np.abs(planned.rotation[:, 1, 1]) > 0.9)
    demo = corrected_folder(
        tmp_path / "d", SE3.from_pos_quat([-0.07, 0.0, 0.0], APPROACH_X.as_quat())
    )
    out = tmp_path / "grasp.json"
    r = invoke("adapt-grasp", demo, "--mesh", mesh, "--candidates", grasps, "-o", out)
    assert r.exit_code == 0, r.output
    record = json.loads(out.read_text())
    assert record["collision_free"] is True
    written = SE3.from_pos_quat(record["position"], record["quaternion_xyzw"])
    assert gripper_clear_of_box(written, np.zeros(3), np.array([0.20, 0.06, 0.25]) / 2)


def test_a_box_just_wider_than_the_opening_exits_2_with_one_line(tmp_path):
    # 9.5 cm thick, 5 mm more than the PR2 opens; demonstrated where a centred grasp of a box
    # that fits would be (TCP 1.05 cm past the near face, the hand 8.25 cm behind the TCP)
    hand = SE3.from_pos_quat([-0.10 + 0.0105 - 0.0825, 0.0, 0.0], APPROACH_X.as_quat())
    demos = [corrected_folder(tmp_path / f"d{i}", hand, seed=i) for i in range(2)]
    out = tmp_path / "grasp.json"
    mesh = box_mesh(tmp_path, (0.20, 0.095, 0.25))
    r = invoke("adapt-grasp", *demos, "--mesh", mesh, "-o", out)
    assert r.exit_code == 2, r.output
    assert r.stdout == ""
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("demo2robot: error: "), r.stderr
    assert "does not fit in the gripper" in err[0]
    assert "Traceback" not in r.stderr
    assert not out.exists() and list(tmp_path.glob(".grasp.json*")) == []
