"""``demo2robot info``'s library part (issue 18): what a trajectory file or a bag holds, as a
JSON-ready record and as text."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from test_formats import kitti_text, poses, tum_rgbd_text
from test_rosbag import write_bare_mcap

from demo2robot.errors import InputError
from demo2robot.io.info import describe, format_info
from demo2robot.trajectory import Trajectory


def _tum_with_a_gap_and_repeats(tmp_path):
    # 25 Hz, a gap of 0.44 s after the 5th pose, the 8th stamp written twice
    t = 1311868229.5760 + np.concatenate([np.arange(5), 15 + np.arange(5)]) / 25
    stamps = [f"{x:.4f}" for x in t]
    stamps.insert(8, stamps[7])
    p, q = poses(len(stamps))
    path = tmp_path / "groundtruth.txt"
    path.write_text(tum_rgbd_text(stamps, p, q))
    return path, stamps


def test_a_trajectory_file_is_described(tmp_path, caplog):
    path, stamps = _tum_with_a_gap_and_repeats(tmp_path)
    with caplog.at_level("WARNING"):
        record = describe(path)
    assert not caplog.records  # the record says it; nothing is logged
    assert record["file"] == str(path) and record["format"] == "tum"
    assert record["poses"] == 10
    assert record["start"] == float(stamps[0]) and record["end"] == float(stamps[-1])
    assert record["start_stamp"] == "1311868229.5760"
    assert record["duration"] == pytest.approx(19 / 25, abs=1e-6)
    assert record["median_rate"] == pytest.approx(25, rel=1e-5)
    (gap,) = record["gaps"]
    assert (gap["start_stamp"], gap["end_stamp"]) == (stamps[4], stamps[5])
    assert gap["length"] == pytest.approx(11 / 25, abs=1e-6)
    assert record["duplicates"] == 1
    assert record["first_duplicate"] == {"file": str(path), "line": 12, "stamp": stamps[8]}
    line = json.dumps(record)
    assert "\n" not in line and json.loads(line) == record
    text = format_info(record)
    assert text.splitlines() == [
        f"{path}: tum, 10 poses",
        f"  1311868229.5760 .. {stamps[-1]} (0.760 s), median rate 25 Hz",
        "  1 gap longer than 3 periods:",
        f"    {stamps[4]} .. {stamps[5]} (0.440 s)",
        f"  1 pose dropped at a repeated timestamp, at line 12: {stamps[8]}",
    ]
    with pytest.raises(InputError, match=r"groundtruth.txt:12: duplicate timestamp"):
        describe(path, strict_stamps=True)


def test_kitti_poses_are_described_with_their_times(tmp_path):
    p, q = poses(4)
    path = tmp_path / "00.txt"
    path.write_text(kitti_text(p, q))
    times = tmp_path / "times.txt"
    times.write_text("0.000000e+00\n1.000000e-01\n2.000000e-01\n3.000000e-01\n")
    record = describe(path, times=times)
    assert (record["format"], record["poses"], record["start"], record["end"]) == (
        "kitti",
        4,
        0.0,
        0.3,
    )
    assert record["start_stamp"] == "0.000000e+00" and record["gaps"] == []
    assert "no repeated timestamps" in format_info(record)
    record = describe(path, rate=10.0)
    assert record["median_rate"] == pytest.approx(10.0)


def _trajectory(t, x):
    n = len(t)
    return Trajectory(
        t, np.column_stack([x, np.zeros(n), np.zeros(n)]), np.tile([0, 0, 0, 1], (n, 1))
    )


def test_a_bare_mcap_is_described_by_source(tmp_path):
    t = 1_700_000_000.0 + np.arange(20) / 10
    hand_t = np.delete(t, range(8, 12))  # a gap of 0.5 s
    demo = SimpleNamespace(
        hand=_trajectory(hand_t, np.linspace(0, 1, len(hand_t))), object=_trajectory(t, 0.5 * t)
    )
    bag = write_bare_mcap(tmp_path / "rec.mcap", demo)
    record = describe(bag)
    assert record["format"] == "mcap"
    assert record["poses"] == {
        "/hand_pose": 16,
        "/object_odom": 20,
        "tf:camera:wrist": 16,
    }
    assert record["duplicates"] == dict.fromkeys(record["poses"], 0)
    assert record["start"] == pytest.approx(t[0]) and record["end"] == pytest.approx(t[-1])
    assert record["topics"] == [
        {"topic": "/hand_pose", "type": "geometry_msgs/msg/PoseStamped", "messages": 16},
        {"topic": "/object_odom", "type": "nav_msgs/msg/Odometry", "messages": 20},
    ]
    assert {"parent": "wrist", "child": "marker", "transforms": 1, "static": True} in record[
        "frames"
    ]
    (gap,) = record["sources"]["/hand_pose"]["gaps"]
    assert gap["length"] == pytest.approx(0.5)
    assert record["sources"]["/object_odom"]["gaps"] == []
    assert json.loads(json.dumps(record)) == record
    text = format_info(record).splitlines()
    assert text[0] == f"{bag}: mcap"
    assert "    /hand_pose  geometry_msgs/msg/PoseStamped  16 messages" in text
    assert "    wrist -> marker  (static)" in text
    assert any(x.startswith("  /hand_pose: 16 poses, ") and "median rate 10 Hz" in x for x in text)
    assert "    1 gap longer than 3 periods:" in text
    with pytest.raises(InputError, match="for trajectory files, not bags"):
        describe(bag, format="tum")


def test_files_describe_cannot_read_raise_as_reading_does(tmp_path):
    with pytest.raises(InputError, match="cannot read file"):
        describe(tmp_path / "missing.tum")
    odd = tmp_path / "odd.txt"
    odd.write_text("hello world\n")
    with pytest.raises(InputError, match="matches no trajectory format"):
        describe(odd)


def test_the_info_command_prints_json_lines_and_refuses_a_bad_file_before_printing(tmp_path):
    from click.testing import CliRunner

    from demo2robot.cli import app

    runner = CliRunner()
    path, stamps = _tum_with_a_gap_and_repeats(tmp_path)
    p, q = poses(6)
    kitti = tmp_path / "00.txt"
    kitti.write_text(kitti_text(p, q))
    args = ["info", str(path), str(kitti), "--rate", "10", "--json"]
    r = runner.invoke(app, args)
    assert r.exit_code == 2 and "KITTI" not in r.stdout  # --rate is for kitti poses only
    r = runner.invoke(app, ["info", str(kitti), "--rate", "10", "--json"])
    assert r.exit_code == 0, r.output
    (line,) = r.stdout.splitlines()
    record = json.loads(line)
    assert record["format"] == "kitti" and record["poses"] == 6
    assert record["start"] == 0.0 and record["end"] == pytest.approx(0.5)
    assert record["duplicates"] == 0
    r = runner.invoke(app, ["info", str(path), "--json"])
    record = json.loads(r.stdout)
    assert record["format"] == "tum" and record["duplicates"] == 1
    assert record["first_duplicate"]["stamp"] == stamps[8]
    r = runner.invoke(app, ["info", str(path), str(tmp_path / "missing.tum")])
    assert r.exit_code == 2 and r.stdout == "" and "missing.tum" in r.stderr
