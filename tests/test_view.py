"""`demo2robot view`: the three kinds of view on the bundled example, checked by decoding the
recording that viser embeds in the page (base64, then zstd, then msgpack), not by the view
module's own bookkeeping; and bad input refused. No browser (tests/test_view_browser.py)."""

import base64
import json
import re

import msgspec
import numpy as np
import pytest
import trimesh
import zstandard
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st
from test_arm import DH, _craig

from demo2robot.cli import app
from demo2robot.example import example_folder
from demo2robot.grasp.gripper import load_gripper
from demo2robot.io import read_corrected, read_segments_csv, read_trajectory
from demo2robot.io.outputs import (
    read_robot_trajectory,
    write_grasp_json,
    write_joints_csv,
    write_robot_trajectory,
)
from demo2robot.pipeline import correct_files, write_outputs
from demo2robot.se3 import SE3
from demo2robot.trajectory import Trajectory
from demo2robot.view import (
    MAX_RATE,
    MAX_STEPS,
    SEGMENT_COLOURS,
    _step_times,
    demonstration_html,
    view_kind,
)

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


# -- reading viser's page ---------------------------------------------------------------------


def recording(html, with_buffers=False):
    """The recording embedded in a page: (duration in seconds, [(time, message dict)]) and,
    ``with_buffers``, the binary buffers that the messages' arrays refer to by index."""
    found = re.search(r'__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', html)
    assert found, "no embedded recording"
    raw = base64.b64decode(found.group(1))
    size = int.from_bytes(raw[:8], "little")  # the uncompressed size, then one zstd frame
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=size)
    n = int.from_bytes(inner[:8], "little")  # the msgpack length, then msgpack, then buffers
    data = msgspec.msgpack.decode(inner[8 : 8 + n])
    messages = [(float(t), m) for t, m in data["messages"]]
    if not with_buffers:
        return data["durationSeconds"], messages
    buffers, offset = [], 8 + n
    for length in data["binaryBufferLengths"]:  # each 8-byte aligned
        offset += (8 - offset % 8) % 8
        buffers.append(inner[offset : offset + length])
        offset += length
    return data["durationSeconds"], messages, buffers


def array(placeholder, buffers):
    """A message's array: ``{"__binary_index": i, "dtype": ...}`` read from the buffers."""
    return np.frombuffer(buffers[placeholder["__binary_index"]], dtype=placeholder["dtype"])


def props(messages, name):
    (found,) = [m["props"] for _, m in messages if m.get("name") == name and "props" in m]
    return found


def nodes(messages):
    """Names of the scene nodes created, to their message type."""
    return {m["name"]: m["type"] for _, m in messages if "props" in m and m.get("name")}


def updates(messages, name, kind):
    """(time, value) of every ``SetPositionMessage`` or ``SetOrientationMessage`` of a node."""
    key = {"SetPositionMessage": "position", "SetOrientationMessage": "wxyz"}[kind]
    return [(t, np.array(m[key])) for t, m in messages if m["type"] == kind and m["name"] == name]


def same_rotation_wxyz(wxyz, quat_xyzw):
    q = np.asarray(quat_xyzw)
    return abs(abs(np.dot(wxyz, [q[3], q[0], q[1], q[2]])) - 1) < 1e-6


def self_contained(html):
    external = re.compile(r"<(script|link)\b[^>]*\b(src|href)\s*=\s*[\"']?(https?:)?//", re.I)
    return external.search(html) is None


def check_follows(messages, node, traj, t0):
    """Each recorded pose of ``node`` is the pose of ``traj`` at its latest stamp at or
    before ``t0`` plus the message's time; returns how many positions there were."""
    positions = updates(messages, node, "SetPositionMessage")
    for t, p in positions:
        i = max(int(np.searchsorted(traj.timestamps, t0 + t + 1e-6, side="right")) - 1, 0)
        np.testing.assert_allclose(p, traj.positions[i], atol=1e-9)
    for t, q in updates(messages, node, "SetOrientationMessage"):
        i = max(int(np.searchsorted(traj.timestamps, t0 + t + 1e-6, side="right")) - 1, 0)
        assert same_rotation_wxyz(q, traj.quat_xyzw[i]), (t, q, traj.quat_xyzw[i])
    return len(positions)


# -- inputs -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The bundled example corrected, a motion generated from it (the corrected hand as the
    TCP, the gripper closed in manipulation, the panda gripper in robot.json), a box mesh and
    a grasp.json as adapt-grasp writes it."""
    root = tmp_path_factory.mktemp("view")
    src = example_folder()
    corrected = write_outputs(correct_files(src / "hand.tum", src / "object.tum"), root / "c")
    hand, _, labels = read_corrected(corrected)
    generated = root / "g"
    generated.mkdir()
    closed = np.asarray(labels) == "manipulation"
    write_robot_trajectory(generated, hand.timestamps, hand.poses, labels, closed)
    robot = {
        "name": "test",
        "base_pose": [0.1, -0.5, 0.0, 0.0, 0.0, 0.0, 1.0],
        "gripper": load_gripper("panda").record(),
    }
    (generated / "robot.json").write_text(json.dumps(robot))
    mesh = root / "box.stl"
    trimesh.creation.box((0.3, 0.05, 0.6)).export(mesh)
    grasp = root / "grasp.json"
    record = {
        "position": [0.2, 0.05, 0.0],
        "quaternion_xyzw": [0.0, 0.7071068, 0.0, 0.7071068],
        "psi": 0.5,
        "d_g": 0.01,
        "d_d": 0.9,
        "object_in_gripper": True,
        "collision_free": True,
        "gripper": "pr2",
    }
    grasp.write_text(json.dumps(record))
    return {
        "raw": src,
        "corrected": corrected,
        "generated": generated,
        "mesh": mesh,
        "grasp": grasp,
    }


def write_view(tmp_path, *args):
    out = tmp_path / "view.html"
    r = invoke("view", *args, "-o", out)
    assert r.exit_code == 0, r.output
    assert r.stdout.count("\n") == 1 and "wrote" in r.stdout and "MB" in r.stdout
    html = out.read_text()
    assert self_contained(html)
    return html


# -- the views ----------------------------------------------------------------------------------


def test_view_kinds(inputs, tmp_path):
    assert view_kind(inputs["raw"]) == "demonstration"
    assert view_kind(inputs["corrected"]) == "corrected"
    assert view_kind(inputs["generated"]) == "generated"
    assert view_kind(inputs["grasp"]) == "grasp"


def test_a_raw_demonstration(inputs, tmp_path):
    html = write_view(tmp_path, inputs["raw"])
    duration, messages = recording(html)
    found = nodes(messages)
    for name in ("/hand", "/object", "/hand_path", "/object_path", "/grid"):
        assert name in found
    assert found["/hand_samples"] == "PointCloudMessage"
    assert "/object/grasp" not in found and "/hand_filled" not in found
    hand = read_trajectory(inputs["raw"] / "hand.tum")
    obj = read_trajectory(inputs["raw"] / "object.tum")
    t0 = min(hand.timestamps[0], obj.timestamps[0])
    end = max(hand.timestamps[-1], obj.timestamps[-1])
    assert duration == pytest.approx(end - t0, abs=1e-6)
    assert check_follows(messages, "/hand", hand, t0) > 50
    assert check_follows(messages, "/object", obj, t0) > 10


def test_a_corrected_demonstration_with_the_mesh(inputs, tmp_path):
    html = write_view(tmp_path, inputs["corrected"], "--mesh", inputs["mesh"])
    duration, messages, buffers = recording(html, with_buffers=True)
    found = nodes(messages)
    for name in ("/hand_filled", "/object/mesh", "/object/grasp", "/hand_samples"):
        assert name in found, name
    assert any(name.startswith("/labels/manipulation") for name in found)
    hand = read_trajectory(inputs["corrected"] / "hand.tum")
    obj = read_trajectory(inputs["corrected"] / "object.tum")
    assert duration == pytest.approx(hand.duration, abs=1e-6)
    assert check_follows(messages, "/hand", hand, hand.timestamps[0]) > 100
    check_follows(messages, "/object", obj, hand.timestamps[0])
    # the grasp frame sits at grasp.json's pose, in the object's frame
    g = json.loads((inputs["corrected"] / "grasp.json").read_text())
    (_, p), *_ = updates(messages, "/object/grasp", "SetPositionMessage")
    np.testing.assert_allclose(p, g["position"], atol=1e-9)
    (_, q), *_ = updates(messages, "/object/grasp", "SetOrientationMessage")
    assert same_rotation_wxyz(q, g["quaternion_xyzw"])
    # the path is coloured by segment, as segments.csv labels its stamps
    _, labels = read_segments_csv(inputs["corrected"] / "segments.csv")
    colours = array(props(messages, "/hand_path")["colors"], buffers).reshape(-1, 2, 3)
    assert len(colours) == len(hand) - 1
    expected = np.array([SEGMENT_COLOURS[label] for label in labels[:-1]])
    np.testing.assert_array_equal(colours[:, 0], expected)
    assert len({tuple(c) for c in colours[:, 0]}) == 3
    # the filled stamps, as segments.csv marks them, are the grey points
    rows = [r.split(",") for r in (inputs["corrected"] / "segments.csv").read_text().split()[1:]]
    filled = np.array([r[2] == "0" for r in rows])
    assert 0 < filled.sum() < len(filled)
    points = array(props(messages, "/hand_filled")["points"], buffers).reshape(-1, 3)
    np.testing.assert_allclose(points, hand.positions[filled], atol=1e-6)


def test_a_generated_motion_opens_and_closes_the_gripper(inputs, tmp_path):
    html = write_view(tmp_path, inputs["generated"])
    duration, messages = recording(html)
    found = nodes(messages)
    for name in ("/tcp", "/tcp/palm", "/tcp/finger_left", "/tcp/finger_right", "/tcp_path"):
        assert name in found, name
    assert "/robot_base" in found
    tcp, _, closed = read_robot_trajectory(inputs["generated"])
    t0 = tcp.timestamps[0]
    assert check_follows(messages, "/tcp", tcp, t0) > 100
    spec = load_gripper("panda")  # robot.json's gripper, not the default pr2
    fingers = updates(messages, "/tcp/finger_left", "SetPositionMessage")
    ys = {round(float(p[1]), 9) for _, p in fingers}
    open_y, closed_y = spec.max_opening / 2 + spec.finger_thickness / 2, spec.finger_thickness / 2
    assert ys == {round(open_y, 9), round(closed_y, 9)}
    for t, p in fingers:
        i = max(int(np.searchsorted(tcp.timestamps, t0 + t + 1e-6, side="right")) - 1, 0)
        assert p[1] == pytest.approx(closed_y if closed[i] else open_y)
    assert duration == pytest.approx(tcp.duration, abs=1e-6)


def dh_link7(q):
    """Franka's link 7 frame in the base frame by the modified DH table (no flange row)."""
    T = np.eye(4)
    for (a, d, alpha), theta in zip(DH, q, strict=True):
        T = T @ _craig(a, d, alpha, theta)
    return T


def test_a_generated_motion_on_the_panda_moves_the_arm(tmp_path):
    t = np.arange(60) / 30.0
    ready = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
    q = ready + np.outer(np.sin(t), [0.6, 0.2, -0.3, 0.3, 0.5, -0.4, 0.8])
    base = SE3.from_pos_quat([0.2, -0.3, 0.1], [0.0, 0.0, 0.3826834, 0.9238795])
    flange = np.array([dh_link7(row) @ _craig(0.0, 0.107, 0.0, 0.0) for row in q])
    tcp = base @ SE3.from_matrix(flange)
    labels = ["reach"] * 20 + ["manipulation"] * 20 + ["retreat"] * 20
    closed = np.array([label == "manipulation" for label in labels])
    out = tmp_path / "g"
    out.mkdir()
    write_robot_trajectory(out, t, tcp, labels, closed)
    names = [f"joint{i}" for i in range(1, 8)]
    write_joints_csv(out / "joints.csv", t, names, q, closed)
    robot = {
        "name": "panda",
        "base_pose": base.as_array()[0].tolist(),
        "joints": names,
        "gripper": load_gripper("pr2").record(),
        "model": "panda",
    }
    write_grasp_json(out / "robot.json", robot)
    _, messages = recording(write_view(tmp_path, out))
    found = nodes(messages)
    for i in range(8):
        assert f"/robot_base/arm/link{i}" in found
    assert found["/robot_base/arm/link7/geom_0"] == "MeshMessage"
    (_, p), *_ = updates(messages, "/robot_base", "SetPositionMessage")
    np.testing.assert_allclose(p, base.translation[0], atol=1e-9)
    positions = updates(messages, "/robot_base/arm/link7", "SetPositionMessage")
    turns = updates(messages, "/robot_base/arm/link7", "SetOrientationMessage")
    assert len(positions) == len(turns) > 50
    for (time, p), (_, w) in zip(positions, turns, strict=True):
        i = round(time * 30)
        T = dh_link7(q[i])
        np.testing.assert_allclose(p, T[:3, 3], atol=1e-6)
        assert same_rotation_wxyz(w, SE3.from_matrix(T).quat_xyzw[0])


def test_an_adapted_grasp_with_its_demonstrations(inputs, tmp_path):
    html = write_view(
        tmp_path,
        inputs["grasp"],
        "--mesh",
        inputs["mesh"],
        "--demos",
        inputs["corrected"],
        "--gripper",
        "panda",
    )
    _, messages = recording(html)
    found = nodes(messages)
    for name in ("/object/mesh", "/object/gripper", "/object/gripper/palm"):
        assert name in found, name
    assert found["/object/demonstrated_0"] == "BatchedAxesMessage"
    assert "/object/demonstrated_1" not in found
    g = json.loads(inputs["grasp"].read_text())
    (_, p), *_ = updates(messages, "/object/gripper", "SetPositionMessage")
    np.testing.assert_allclose(p, g["position"], atol=1e-9)
    (_, q), *_ = updates(messages, "/object/gripper", "SetOrientationMessage")
    assert same_rotation_wxyz(q, g["quaternion_xyzw"])
    # --gripper panda: the fingers stand at the panda's opening
    spec = load_gripper("panda")
    finger = updates(messages, "/object/gripper/finger_left", "SetPositionMessage")
    assert found["/object/gripper/finger_left"] == "BoxMessage"
    assert finger[0][1][1] == pytest.approx(spec.max_opening / 2 + spec.finger_thickness / 2)


def test_a_long_trajectory_is_subsampled():
    t = np.arange(0, 200.0, 0.01)  # 200 s at 100 Hz: 20000 poses
    positions = np.column_stack([np.cos(t / 10), np.sin(t / 10), 0.5 + 0 * t])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    hand = Trajectory(t, positions, quat)
    obj = Trajectory(t[::50], positions[::50] * 0.5, quat[::50])
    _, messages = recording(demonstration_html(hand, obj))
    steps = updates(messages, "/hand", "SetPositionMessage")
    assert 0.5 * MAX_STEPS < len(steps) <= MAX_STEPS
    check_follows(messages, "/hand", hand, 0.0)


@given(
    st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=300, unique=True),
)
def test_step_times_are_stamps_at_a_bounded_rate(values):
    stamps = np.sort(np.asarray(values))
    steps = _step_times(stamps)
    assert steps[0] == stamps[0] and steps[-1] == stamps[-1]
    assert np.isin(steps, stamps).all() and np.all(np.diff(steps) > 0)
    span = stamps[-1] - stamps[0]
    assert len(steps) <= max(2, min(MAX_STEPS, int(span * MAX_RATE) + 1), 1)


def test_the_conversion_to_viser_order():
    from demo2robot.view import wxyz

    pose = SE3.from_pos_quat([0, 0, 0], [0.1, 0.2, 0.3, 0.9])
    np.testing.assert_allclose(wxyz(pose.quat_xyzw)[0], pose.quat_xyzw[0][[3, 0, 1, 2]])


# -- bad input --------------------------------------------------------------------------------


def refused(tmp_path, *args, message=""):
    out = tmp_path / "out" / "view.html"
    out.parent.mkdir(exist_ok=True)
    r = invoke("view", *args, "-o", out)
    assert r.exit_code == 2, r.output
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("demo2robot: error: "), r.stderr
    assert message in err[0], err[0]
    assert list(out.parent.iterdir()) == []  # no view, no temporary file


def test_bad_input_exits_2_writes_nothing(inputs, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    bad_mesh = tmp_path / "bad.ply"
    bad_mesh.write_text("ply\nnonsense\n")
    not_grasp = tmp_path / "other.json"
    not_grasp.write_text('{"position": [0, 0, 0]}')
    refused(tmp_path, tmp_path / "missing", message="no such file or folder")
    refused(tmp_path, empty, message="not a demonstration")
    refused(tmp_path, not_grasp, message="no psi key")
    refused(tmp_path, inputs["grasp"], message="--mesh")
    refused(tmp_path, inputs["corrected"], "--mesh", bad_mesh, message="bad.ply")
    refused(tmp_path, inputs["corrected"], "--mesh", tmp_path / "nope.stl", message="mesh")
    refused(tmp_path, inputs["raw"], "--demos", inputs["corrected"], message="--demos")
    refused(tmp_path, inputs["generated"], "--gripper", "nosuch", message="nosuch")
    refused(
        tmp_path, inputs["grasp"], "--mesh", inputs["mesh"], "--demos", empty, message="missing"
    )


def test_a_broken_file_in_the_folder_is_named(inputs, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(inputs["corrected"], broken)
    lines = (broken / "hand.tum").read_text().splitlines()
    lines[5] = "1 2 3"
    (broken / "hand.tum").write_text("\n".join(lines) + "\n")
    refused(tmp_path, broken, message="hand.tum:6")


def test_an_output_that_is_a_folder_is_refused(inputs, tmp_path):
    out = tmp_path / "view.html"
    out.mkdir()
    r = invoke("view", inputs["raw"], "-o", out)
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1
