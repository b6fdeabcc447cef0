"""Fuzzing (issue #6): the readers fed random bytes and near-valid files, the pipeline fed
random trajectories. Every case ends in a valid result or an InputError (naming the file, for
the readers), never another exception. The number of examples is fixed per test so that the suite
keeps its time."""

import json
import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from demo2robot.errors import InputError
from demo2robot.grasp import load_gripper
from demo2robot.io import read_trajectory
from demo2robot.io.outputs import read_grasps_json
from demo2robot.io.tum import read_segments_csv
from demo2robot.motion import load_model, model_from_record
from demo2robot.pipeline import correct_trajectories
from demo2robot.trajectory import Trajectory

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _file(content: bytes, name: str) -> Path:
    folder = Path(tempfile.mkdtemp())
    path = folder / name
    path.write_bytes(content)
    return path


def _valid_or_clean_error(read, path):
    """``read(path)``, or None after an InputError that names the file."""
    try:
        return read(path)
    except InputError as exc:
        assert str(path.name) in str(exc), str(exc)
        assert "\n" not in str(exc)
        return None


READERS = [
    (read_trajectory, "t.tum"),
    (read_trajectory, "t.csv"),
    (read_segments_csv, "segments.csv"),
    (read_grasps_json, "grasps.json"),
    (load_model, "model.json"),
    (load_gripper, "spec.toml"),
]


@FUZZ
@given(content=st.binary(max_size=400), which=st.integers(0, len(READERS) - 1))
def test_random_bytes(content, which):
    read, name = READERS[which]
    _valid_or_clean_error(read, _file(content, name))


def _tum_rows(n, rng):
    t = 1.7e9 + np.cumsum(rng.uniform(0.02, 0.05, n))
    q = Rotation.random(n, random_state=rng).as_quat()
    p = rng.normal(0, 0.3, (n, 3))
    return [
        [f"{t[i]:.6f}", *(f"{v:.6g}" for v in p[i]), *(f"{v:.6g}" for v in q[i])] for i in range(n)
    ]


MUTATIONS = ["drop", "extra", "text", "nan", "inf", "swap", "duplicate", "zero", "blank", "huge"]


@FUZZ
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(1, 30),
    mutations=st.lists(st.sampled_from(MUTATIONS), max_size=4),
    csv=st.booleans(),
)
def test_near_valid_trajectory_files(seed, n, mutations, csv):
    rng = np.random.default_rng(seed)
    rows = _tum_rows(n, rng)
    for m in mutations:
        i = int(rng.integers(len(rows)))
        if len(rows[i]) < 8:  # a blank or shortened row: mutate it no further
            continue
        if m == "drop":
            rows[i] = rows[i][:-1]
        elif m == "extra":
            rows[i] = [*rows[i], "1"]
        elif m == "text":
            rows[i][int(rng.integers(8))] = "x"
        elif m in ("nan", "inf"):
            rows[i][int(rng.integers(8))] = m
        elif m == "swap" and len(rows) > 1:
            j = (i + 1) % len(rows)
            rows[i], rows[j] = rows[j], rows[i]
        elif m == "duplicate":
            rows.insert(i, list(rows[i]))
        elif m == "zero":
            rows[i][4:8] = ["0", "0", "0", "0"]
        elif m == "blank":
            rows.insert(i, [])
        elif m == "huge":
            rows[i][1] = "1e308"
    sep = "," if csv else " "
    head = "timestamp,tx,ty,tz,qx,qy,qz,qw\n" if csv else "# timestamp tx ty tz qx qy qz qw\n"
    text = head + "\n".join(sep.join(r) for r in rows) + "\n"
    got = _valid_or_clean_error(read_trajectory, _file(text.encode(), "t.csv" if csv else "t.tum"))
    if got is not None:
        assert np.isfinite(got.as_array()).all()
        assert np.all(np.diff(got.timestamps) > 0)
        np.testing.assert_allclose(np.linalg.norm(got.quat_xyzw, axis=1), 1.0, atol=1e-9)


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=20,
)


@FUZZ
@given(data=json_values, keep=st.booleans())
def test_random_model_records(data, keep):
    """Random JSON, or a model record with one random value put in."""
    record = data
    if keep:
        record = {
            "format": "demo2robot-motion-model",
            "version": 1,
            "segments": data,
            "grasp": data,
        }
    try:
        model_from_record(record, "model.json")
    except InputError as exc:
        assert "model.json" in str(exc)


@FUZZ
@given(data=json_values)
def test_random_grasp_files(data):
    text = json.dumps(data, allow_nan=True).encode()
    _valid_or_clean_error(read_grasps_json, _file(text, "grasps.json"))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31),
    n_hand=st.integers(2, 240),
    n_object=st.integers(2, 240),
    gap=st.floats(0.0, 0.6),
    flips=st.floats(0.0, 0.5),
    jitter=st.floats(0.0, 0.02),
    outliers=st.floats(0.0, 0.1),
    moving=st.booleans(),
)
def test_random_trajectories_through_the_pipeline(
    seed, n_hand, n_object, gap, flips, jitter, outliers, moving
):
    """Random streams: lengths, rates, a gap, sign flips, jitter, outliers, an object that
    moves with the hand or never moves."""
    rng = np.random.default_rng(seed)

    def stream(n, carried):
        t = np.sort(rng.uniform(0.0, 6.0, n)) + 1.7e9
        t = t[np.concatenate([[True], np.diff(t) > 1e-6])]
        s = np.clip((t - t[0] - 2.0) / 2.0, 0.0, 1.0) if carried else np.zeros(len(t))
        p = np.outer(s, [0.3, 0.1, 0.0]) + rng.normal(0, jitter, (len(t), 3))
        q = Rotation.from_rotvec(
            np.outer(s, [0, 0, 1.0]) + rng.normal(0, jitter, (len(t), 3))
        ).as_quat()
        bad = rng.random(len(t)) < outliers
        p[bad] += 0.3
        q[rng.random(len(t)) < flips] *= -1
        hidden = (t - t[0] > 2.5) & (t - t[0] < 2.5 + gap)
        keep = ~hidden if (~hidden).sum() >= 2 else np.ones(len(t), bool)
        return Trajectory(t[keep], p[keep], q[keep])

    hand = stream(n_hand, True)
    obj = stream(n_object, moving)
    try:
        demo = correct_trajectories(hand, obj)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    result = demo.result
    assert len(result.hand) == len(demo.hand) == len(result.obj)
    assert np.isfinite(result.hand.as_array()).all() and np.isfinite(result.obj.as_array()).all()
    assert math.isfinite(result.summary.final_cost)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(content=st.binary(max_size=600), ros1=st.booleans(), keep=st.integers(0, 4000))
def test_random_and_truncated_bags(content, ros1, keep):
    """Random bytes as a ROS 1 bag, or a real bag cut short and overwritten at its end."""
    from demo2robot.io.rosbag import list_bag

    folder = Path(tempfile.mkdtemp())
    if ros1:
        bag = folder / "random.bag"
        bag.write_bytes(b"#ROSBAG V2.0\n" + content)
    else:
        bag = folder / "cut.bag"
        bag.write_bytes(_SAMPLE_BAG[:keep] + content)
    try:
        list_bag(bag)
    except InputError as exc:
        assert bag.name in str(exc) and "\n" not in str(exc)


def _sample_bag() -> bytes:
    """A small real ROS 1 bag: one PoseStamped topic."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    path = Path(tempfile.mkdtemp()) / "sample.bag"
    with Writer(path) as writer:
        c = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        for i in range(20):
            stamp = T["builtin_interfaces/msg/Time"](sec=1, nanosec=i * 1000)
            header = T["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id="camera")
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.1 * i, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            )
            msg = T["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)
            writer.write(
                c, 10**9 + i * 1000, store.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped")
            )
    return path.read_bytes()


_SAMPLE_BAG = _sample_bag()
