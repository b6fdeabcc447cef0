"""ROS bags in and out (issue #7): bags written with rosbags' own writers (ROS 1, ROS 2 SQLite
and MCAP) from the simulated demonstrator are imported and give the same trajectories back,
also when the hand is only known through a chain of two tf frames; a generated trajectory is
exported and read back."""

import numpy as np
import pytest
from click.testing import CliRunner
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from demo2robot.cli import app
from demo2robot.io import read_trajectory
from demo2robot.io.outputs import read_joints_csv, write_joints_csv, write_robot_trajectory
from demo2robot.io.rosbag import import_bag
from demo2robot.se3 import SE3, interpolate
from demo2robot.sim import simulate

runner = CliRunner()
#: the marker in the wrist frame: the static end of the hand's tf chain
WRIST_TO_MARKER = SE3.from_pos_quat([0.01, -0.02, 0.05], [0.0, 0.0, 0.2588190, 0.9659258])
#: the recorder writes each message this long after its header stamp
DELAY = 0.25


class Bag:
    """A bag of one format: its typestore, message constructors and writer."""

    def __init__(self, path, fmt):
        self.ros1 = fmt == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if self.ros1:  # not in rosbags' noetic store: its definition, as ROS 1 has it
            tf = "geometry_msgs/TransformStamped[] transforms"
            self.store.register(get_types_from_msg(tf, "tf2_msgs/msg/TFMessage"))
        self.T = self.store.types
        if self.ros1:
            self.writer = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer2(path, version=9, storage_plugin=plugin)
        self.serialize = self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr

    def header(self, t, frame):
        sec = int(np.floor(t))
        stamp = self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9))
        extra = {"seq": 0} if self.ros1 else {}
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def pose(self, p, q):
        T = self.T
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def transform(self, p, q):
        T = self.T
        return T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    def message(self, kind, t, frame, p, q, child=""):
        T, h = self.T, self.header(t, frame)
        if kind == "PoseStamped":
            return T["geometry_msgs/msg/PoseStamped"](header=h, pose=self.pose(p, q))
        if kind == "PoseWithCovarianceStamped":
            with_cov = T["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(p, q), covariance=np.zeros(36)
            )
            return T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=h, pose=with_cov)
        if kind == "TransformStamped":
            return T["geometry_msgs/msg/TransformStamped"](
                header=h, child_frame_id=child, transform=self.transform(p, q)
            )
        assert kind == "Odometry"
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)
        )
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=self.pose(p, q), covariance=np.zeros(36)
        )
        return T["nav_msgs/msg/Odometry"](header=h, child_frame_id=child, pose=pose, twist=twist)

    def stream(self, topic, kind, trajectory, frame, child=""):
        """One message per pose, recorded DELAY after its stamp."""
        msgtype = f"nav_msgs/msg/{kind}" if kind == "Odometry" else f"geometry_msgs/msg/{kind}"
        c = self.writer.add_connection(topic, msgtype, typestore=self.store)
        for t, p, q in zip(
            trajectory.timestamps, trajectory.positions, trajectory.quat_xyzw, strict=True
        ):
            msg = self.message(kind, t, frame, p, q, child)
            self.writer.write(c, round((t + DELAY) * 1e9), self.serialize(msg, msgtype))

    def tf(self, topic, edges):
        """/tf or /tf_static: edges (parent, child, stamps, SE3)."""
        msgtype = "tf2_msgs/msg/TFMessage"
        c = self.writer.add_connection(topic, msgtype, typestore=self.store)
        for parent, child, stamps, poses in edges:
            for i, t in enumerate(stamps):
                tf = self.message(
                    "TransformStamped", t, parent, poses.translation[i], poses.quat_xyzw[i], child
                )
                msg = self.T[msgtype](transforms=[tf])
                self.writer.write(c, round((t + DELAY) * 1e9), self.serialize(msg, msgtype))


def write_bag(path, fmt, demo, layout, object_frame="camera"):
    bag = Bag(path, fmt)
    with bag.writer:
        if layout == "topics":
            bag.stream("/hand_pose", "PoseStamped", demo.hand, "camera")
            bag.stream("/object_pose", "PoseWithCovarianceStamped", demo.object, object_frame)
        else:  # the hand only through camera -> wrist (dynamic) -> marker (static)
            wrist = demo.hand.poses @ WRIST_TO_MARKER.inv()
            bag.tf("/tf", [("camera", "wrist", demo.hand.timestamps, wrist)])
            bag.tf("/tf_static", [("wrist", "marker", demo.hand.timestamps[:1], WRIST_TO_MARKER)])
            bag.stream("/object_odom", "Odometry", demo.object, "camera", "object")
            empty = "geometry_msgs/msg/TransformStamped"
            bag.writer.add_connection("/unused_pose", empty, typestore=bag.store)
            bag.writer.add_connection("/chatter", "std_msgs/msg/String", typestore=bag.store)
    return path


def assert_same(imported, raw, atol=1e-12):
    """The same poses, to ``atol`` (messages carry float64; a TUM file 9 digits), at the same
    stamps (to the nanoseconds of a ROS time)."""
    np.testing.assert_allclose(imported.timestamps, raw.timestamps, rtol=0, atol=2e-9)
    np.testing.assert_allclose(imported.positions, raw.positions, rtol=0, atol=atol)
    np.testing.assert_allclose(imported.poses.rotation, raw.poses.rotation, rtol=0, atol=atol)


FORMATS = {"ros1": "demo.bag", "sqlite3": "demo_sqlite", "mcap": "demo_mcap"}


@pytest.fixture(scope="module")
def demo():
    return simulate("drawer", 3)


@pytest.mark.parametrize("fmt", list(FORMATS))
@pytest.mark.parametrize("layout", ["topics", "tf"])
def test_imported_bags_give_the_recorded_trajectories_back(tmp_path, demo, fmt, layout):
    bag = write_bag(tmp_path / FORMATS[fmt], fmt, demo, layout)
    hand_source = "/hand_pose" if layout == "topics" else "tf:camera:marker"
    object_source = "/object_pose" if layout == "topics" else "/object_odom"
    hand, obj, frame = import_bag(bag, hand_source, object_source)
    assert frame == "camera"
    assert_same(hand, demo.hand)
    assert_same(obj, demo.object)


def test_import_on_the_command_line_and_its_listing(tmp_path, demo):
    bag = write_bag(tmp_path / "chain.mcap.d", "mcap", demo, "tf")
    out = tmp_path / "imported"
    r = runner.invoke(
        app,
        [
            "import",
            str(bag),
            "--hand",
            "tf:camera:marker",
            "--object",
            "/object_odom",
            "-o",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    assert_same(read_trajectory(out / "hand.tum"), demo.hand, atol=1e-8)
    assert_same(read_trajectory(out / "object.tum"), demo.object, atol=1e-8)
    listing = runner.invoke(app, ["import", str(bag), "--list"])
    assert listing.exit_code == 0, listing.output
    assert "/object_odom  nav_msgs/msg/Odometry" in listing.output
    assert "camera -> wrist" in listing.output and "wrist -> marker  (static)" in listing.output
    # the imported demonstration is one demo2robot can correct
    corrected = runner.invoke(
        app, ["correct", str(out / "hand.tum"), str(out / "object.tum"), "-o", str(tmp_path / "c")]
    )
    assert corrected.exit_code == 0, corrected.output


@pytest.mark.parametrize(
    ("hand", "obj", "message"),
    [
        ("/nope", "/object_odom", "no topic '/nope'"),
        ("/chatter", "/object_odom", "'/chatter' has type std_msgs/msg/String, not a pose type"),
        ("/unused_pose", "/object_odom", "'/unused_pose' has no messages"),
        ("tf:camera:nowhere", "/object_odom", "'nowhere' is not connected to 'camera'"),
        ("tf:camera", "/object_odom", "tf:PARENT:CHILD"),
        ("tf:wrist:marker", "/object_odom", "every transform of the chain is static"),
    ],
)
def test_bad_sources_exit_2_naming_the_topic_or_frame(tmp_path, demo, hand, obj, message):
    bag = write_bag(tmp_path / "bad.bag", "ros1", demo, "tf")
    out = tmp_path / "out"
    r = runner.invoke(app, ["import", str(bag), "--hand", hand, "--object", obj, "-o", str(out)])
    assert r.exit_code == 2, r.output
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


def test_not_a_bag_and_different_frames(tmp_path, demo):
    (tmp_path / "junk.bag").write_bytes(b"\x00" * 100)
    r = runner.invoke(app, ["import", str(tmp_path / "junk.bag"), "--list"])
    assert r.exit_code == 2 and "not a ROS bag" in r.stderr
    # the object tracked in a frame of its own that no transform connects to the camera
    bag = write_bag(tmp_path / "frames_sqlite", "sqlite3", demo, "topics", object_frame="table")
    args = ["import", str(bag), "--hand", "/hand_pose", "--object", "/object_pose"]
    r = runner.invoke(app, [*args, "-o", str(tmp_path / "o")])
    assert r.exit_code == 2 and "different frames (camera, table)" in r.stderr
    r = runner.invoke(app, [*args, "--frame", "camera", "-o", str(tmp_path / "o")])
    assert r.exit_code == 2 and "'table' is not connected to frame 'camera'" in r.stderr
    assert not (tmp_path / "o").exists()


def test_a_frame_given_brings_both_sources_into_it_through_the_tree(tmp_path, demo):
    bag = write_bag(tmp_path / "wrist.bag", "ros1", demo, "tf")
    hand, obj, frame = import_bag(bag, "tf:camera:marker", "/object_odom", frame="wrist")
    assert frame == "wrist" and len(hand) == len(demo.hand)
    # in the wrist's frame the marker stands still
    np.testing.assert_allclose(hand.positions - WRIST_TO_MARKER.translation, 0.0, atol=1e-12)
    # and the object is where the camera saw it, seen from the wrist (inside the hand's span)
    t = obj.timestamps
    wrist = demo.hand.poses @ WRIST_TO_MARKER.inv()
    expected = (
        interpolate(demo.hand.timestamps, wrist, t).inv()
        @ demo.object.poses[np.isin(demo.object.timestamps, t)]
    )
    np.testing.assert_allclose(obj.positions, expected.translation, atol=1e-9)


@pytest.mark.parametrize("target", ["out.bag", "out_sqlite", "out_mcap"])
def test_export_writes_the_generated_trajectory_for_replay(tmp_path, target):
    n = 40
    t = np.arange(n) / 30.0
    tcp = SE3.from_pos_quat(
        np.column_stack([t, 0.1 * t, np.zeros(n)]), np.tile([0, 0, 0, 1.0], (n, 1))
    )
    closed = (t > 0.4) & (t < 1.0)
    labels = [
        "reach" if t_ <= 0.4 else "manipulation" if c else "retreat"
        for t_, c in zip(t, closed, strict=True)
    ]
    gen = tmp_path / "generated"
    gen.mkdir()
    write_robot_trajectory(gen, t, tcp, labels, closed)
    storage = ["--storage", "mcap"] if target.endswith("mcap") else []
    r = runner.invoke(
        app, ["export", str(gen), "--to", str(tmp_path / target), "--start", "100", *storage]
    )
    assert r.exit_code == 0, r.output
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([tmp_path / target], default_typestore=typestore) as reader:
        got = {}
        for c, stamp, raw in reader.messages():
            got.setdefault(c.topic, []).append((stamp, reader.deserialize(raw, c.msgtype)))
    ((_, path),) = got["/demo2robot/path"]
    assert len(path.poses) == n
    poses = got["/demo2robot/tcp"]
    assert [s for s, _ in poses] == [round((100 + x) * 1e9) for x in t]
    # the header stamps are the same times
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in poses]
    assert stamps == [s for s, _ in poses]
    xs = [m.pose.position.x for _, m in poses]
    np.testing.assert_allclose(xs, t, atol=1e-12)
    commands = [(round(s * 1e-9 - 100, 6), m.data) for s, m in got["/demo2robot/gripper"]]
    first_closed = t[np.argmax(closed)]
    first_open = t[np.flatnonzero(closed)[-1] + 1]
    assert commands == [
        (0.0, "open"),
        (round(first_closed, 6), "closed"),
        (round(first_open, 6), "open"),
    ]
    again = runner.invoke(app, ["export", str(gen), "--to", str(tmp_path / target)])
    assert again.exit_code == 2 and "never overwritten" in again.stderr


@pytest.mark.parametrize("target", ["joints.bag", "joints_mcap"])
def test_export_writes_a_joint_trajectory_when_generate_wrote_joints(tmp_path, target):
    n = 25
    t = 2.0 + np.arange(n) / 30.0  # stamps need not start at 0
    tcp = SE3.from_pos_quat(np.column_stack([t, t, t]), np.tile([0, 0, 0, 1.0], (n, 1)))
    closed = np.arange(n) >= 10
    labels = ["reach" if not c else "manipulation" for c in closed]
    names = ["shoulder", "elbow", "wrist"]
    rng = np.random.default_rng(4)
    q = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
    gen = tmp_path / "generated"
    gen.mkdir()
    write_robot_trajectory(gen, t, tcp, labels, closed)
    write_joints_csv(gen / "joints.csv", t, names, q, closed)
    assert read_joints_csv(gen / "joints.csv")[1] == names
    storage = ["--storage", "mcap"] if target.endswith("mcap") else []
    r = runner.invoke(
        app, ["export", str(gen), "--to", str(tmp_path / target), "--start", "5", *storage]
    )
    assert r.exit_code == 0, r.output
    with AnyReader([tmp_path / target], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as rd:
        found = [
            (c.msgtype, stamp, rd.deserialize(raw, c.msgtype))
            for c, stamp, raw in rd.messages()
            if c.topic == "/demo2robot/joint_trajectory"
        ]
    ((msgtype, stamp, msg),) = found
    assert msgtype == "trajectory_msgs/msg/JointTrajectory" and stamp == 5 * 10**9
    assert list(msg.joint_names) == names and len(msg.points) == n
    np.testing.assert_allclose([p.positions for p in msg.points], q, atol=1e-11)
    offsets = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
    np.testing.assert_allclose(offsets, t - t[0], atol=2e-9)
    # a joints.csv on another timeline is refused, naming it
    write_joints_csv(gen / "joints.csv", t + 0.5, names, q, closed)
    bad = runner.invoke(app, ["export", str(gen), "--to", str(tmp_path / "again.bag")])
    assert bad.exit_code == 2 and "joints.csv" in bad.stderr and "timeline" in bad.stderr


def import_topics(bag, out):
    """``demo2robot import`` of the hand and object topics of a test bag."""
    args = ["import", str(bag), "--hand", "/hand_pose", "--object", "/object_pose", "-o", str(out)]
    return runner.invoke(app, args)


def test_bad_messages_exit_2_naming_the_topic(tmp_path, demo):
    """An unset orientation, stamps a publisher never set, and bytes that are no message."""
    zero = demo.object.select(np.arange(len(demo.object)) < 20)
    msgtype = "geometry_msgs/msg/PoseStamped"
    bag = Bag(tmp_path / "zero.bag", "ros1")
    with bag.writer:
        bag.stream("/hand_pose", "PoseStamped", demo.hand, "camera")
        c = bag.writer.add_connection("/object_pose", msgtype, typestore=bag.store)
        for i, t in enumerate(zero.timestamps):
            q = np.zeros(4) if i == 5 else zero.quat_xyzw[i]  # an orientation never set
            msg = bag.message("PoseStamped", t, "camera", zero.positions[i], q)
            bag.writer.write(c, round(t * 1e9), bag.serialize(msg, msgtype))
    r = import_topics(str(bag.writer.path), tmp_path / "o")
    assert (
        r.exit_code == 2
        and "topic '/object_pose': zero quaternion in the message stamped" in r.stderr
    )
    bag = Bag(tmp_path / "unstamped_sqlite", "sqlite3")
    with bag.writer:
        bag.stream("/hand_pose", "PoseStamped", demo.hand, "camera")
        c = bag.writer.add_connection("/object_pose", msgtype, typestore=bag.store)
        for i in range(len(zero)):
            msg = bag.message("PoseStamped", 0.0, "camera", zero.positions[i], zero.quat_xyzw[i])
            bag.writer.write(c, 10**9 + i, bag.serialize(msg, msgtype))
    r = import_topics(str(tmp_path / "unstamped_sqlite"), tmp_path / "o")
    assert r.exit_code == 2 and "header stamps are all the same" in r.stderr
    bag = Bag(tmp_path / "broken_sqlite", "sqlite3")
    with bag.writer:
        bag.stream("/hand_pose", "PoseStamped", demo.hand, "camera")
        c = bag.writer.add_connection(
            "/object_pose", "geometry_msgs/msg/PoseStamped", typestore=bag.store
        )
        bag.writer.write(c, 10**9, b"\x07\x07\x07 not a message")
    r = import_topics(str(tmp_path / "broken_sqlite"), tmp_path / "o")
    assert r.exit_code == 2 and "topic '/object_pose' cannot be read" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()


def test_ros_times_carry_the_nanoseconds_into_the_seconds():
    from demo2robot.io.rosbag import _ros_time

    types = get_typestore(Stores.ROS2_HUMBLE).types
    t = _ros_time(types, round(0.9999999999 * 1e9))
    assert (t.sec, t.nanosec) == (1, 0)
    t = _ros_time(types, 12_345_678_901)
    assert (t.sec, t.nanosec) == (12, 345_678_901)


# -- bare MCAP files (issue 18): no metadata.yaml, written with the mcap library itself ---------

MSGDEFS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance",
    "geometry_msgs/Twist": "Vector3 linear\nVector3 angular",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform"
    ),
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"
    ),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
}
#: the types each definition needs, as rosbag2 and Foxglove concatenate them
NEEDS = {
    "geometry_msgs/PoseStamped": ["std_msgs/Header", "builtin_interfaces/Time",
                                  "geometry_msgs/Pose", "geometry_msgs/Point",
                                  "geometry_msgs/Quaternion"],
    "nav_msgs/Odometry": ["std_msgs/Header", "builtin_interfaces/Time",
                          "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose",
                          "geometry_msgs/Point", "geometry_msgs/Quaternion",
                          "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
                          "geometry_msgs/Vector3"],
    "tf2_msgs/TFMessage": ["geometry_msgs/TransformStamped", "std_msgs/Header",
                           "builtin_interfaces/Time", "geometry_msgs/Transform",
                           "geometry_msgs/Vector3", "geometry_msgs/Quaternion"],
}  # fmt: skip


def msgdef(name):
    """A ROS 2 message definition with those it uses (``MSG:`` sections)."""
    parts = [MSGDEFS[name]] + [f"{'=' * 80}\nMSG: {dep}\n{MSGDEFS[dep]}" for dep in NEEDS[name]]
    return "\n".join(parts) + "\n"


def _header(t, frame):
    sec = int(np.floor(t))
    sec, nanosec = divmod(sec * 10**9 + round((t - sec) * 1e9), 10**9)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame}


def _pose(p, q):
    return {
        "position": dict(zip("xyz", map(float, p), strict=True)),
        "orientation": dict(zip("xyzw", map(float, q), strict=True)),
    }


def write_bare_mcap(path, demo, chunk_size=1024 * 1024):
    """A Foxglove-style recording: the hand on a PoseStamped topic, the object on an
    Odometry topic and the hand again through tf (camera -> wrist, static wrist -> marker)."""
    from mcap_ros2.writer import Writer

    wrist = demo.hand.poses @ WRIST_TO_MARKER.inv()
    with open(path, "wb") as fh:
        writer = Writer(fh, chunk_size=chunk_size)
        schemas = {name: writer.register_msgdef(ros2_name, msgdef(name))
                   for name, ros2_name in (
                       ("geometry_msgs/PoseStamped", "geometry_msgs/msg/PoseStamped"),
                       ("nav_msgs/Odometry", "nav_msgs/msg/Odometry"),
                       ("tf2_msgs/TFMessage", "tf2_msgs/msg/TFMessage"))}  # fmt: skip

        def write(topic, schema, t, msg):
            ns = round((t + DELAY) * 1e9)
            writer.write_message(topic, schemas[schema], msg, log_time=ns, publish_time=ns)

        def transform(t, parent, child, p, q):
            return {
                "header": _header(t, parent),
                "child_frame_id": child,
                "transform": {
                    "translation": dict(zip("xyz", map(float, p), strict=True)),
                    "rotation": dict(zip("xyzw", map(float, q), strict=True)),
                },
            }

        t0 = demo.hand.timestamps[0]
        static = transform(
            t0, "wrist", "marker", WRIST_TO_MARKER.translation[0], WRIST_TO_MARKER.quat_xyzw[0]
        )
        write("/tf_static", "tf2_msgs/TFMessage", t0, {"transforms": [static]})
        h = demo.hand
        for i, t in enumerate(h.timestamps):
            msg = {"header": _header(t, "camera"), "pose": _pose(h.positions[i], h.quat_xyzw[i])}
            write("/hand_pose", "geometry_msgs/PoseStamped", t, msg)
            tf = transform(t, "camera", "wrist", wrist.translation[i], wrist.quat_xyzw[i])
            write("/tf", "tf2_msgs/TFMessage", t, {"transforms": [tf]})
        o = demo.object
        zero = {"x": 0.0, "y": 0.0, "z": 0.0}
        for i, t in enumerate(o.timestamps):
            msg = {
                "header": _header(t, "camera"),
                "child_frame_id": "object",
                "pose": {"pose": _pose(o.positions[i], o.quat_xyzw[i]), "covariance": [0.0] * 36},
                "twist": {"twist": {"linear": zero, "angular": zero}, "covariance": [0.0] * 36},
            }
            write("/object_odom", "nav_msgs/Odometry", t, msg)
        writer.finish()
    return path


def test_a_bare_mcap_file_is_listed_and_imported_like_a_bag(tmp_path, demo):
    from demo2robot.io.rosbag import list_bag

    bag = write_bare_mcap(tmp_path / "recording.mcap", demo)
    assert not (tmp_path / "metadata.yaml").exists()
    contents = list_bag(bag)
    assert contents.topics == [
        ("/hand_pose", "geometry_msgs/msg/PoseStamped", len(demo.hand)),
        ("/object_odom", "nav_msgs/msg/Odometry", len(demo.object)),
    ]
    assert contents.frames == [
        ("camera", "wrist", len(demo.hand), False),
        ("wrist", "marker", 1, True),
    ]
    hand, obj, frame = import_bag(bag, "/hand_pose", "/object_odom")
    assert frame == "camera"
    assert_same(hand, demo.hand)
    assert_same(obj, demo.object)
    via_tf, _, _ = import_bag(bag, "tf:camera:marker", "/object_odom")
    assert_same(via_tf, demo.hand, atol=1e-9)
    listing = runner.invoke(app, ["import", str(bag), "--list"])
    assert listing.exit_code == 0, listing.output
    assert "/hand_pose  geometry_msgs/msg/PoseStamped" in listing.output
    assert "wrist -> marker  (static)" in listing.output


def test_a_bare_mcap_cut_short_is_read_up_to_its_last_whole_record(tmp_path, demo, caplog):
    whole = write_bare_mcap(tmp_path / "whole.mcap", demo, chunk_size=4096)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 4])  # power lost: no summary, no footer
    with caplog.at_level("WARNING"):
        hand, obj, _ = import_bag(cut, "/hand_pose", "/object_odom")
    assert any("the file ends inside a record" in r.getMessage() for r in caplog.records)
    assert 2 <= len(hand) < len(demo.hand) or 2 <= len(obj) < len(demo.object)
    assert_same(hand, demo.hand.select(np.arange(len(demo.hand)) < len(hand)))


def test_bare_mcap_of_another_profile_and_a_bare_db3(tmp_path, demo):
    """An MCAP whose profile is not ros2 (messages CDR, ros2msg schemas) and a SQLite bag's
    .db3 without its metadata.yaml."""
    from mcap.writer import Writer

    store = get_typestore(Stores.ROS2_HUMBLE)
    bag = Bag(tmp_path / "unused", "sqlite3")  # its message constructors
    path = tmp_path / "foxglove.mcap"
    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start(profile="", library="a robot's own recorder")
        schema = writer.register_schema(
            "geometry_msgs/msg/PoseStamped", "ros2msg", msgdef("geometry_msgs/PoseStamped").encode()
        )
        channels = {t: writer.register_channel(t, "cdr", schema) for t in ("/hand", "/object")}
        for topic, traj in (("/hand", demo.hand), ("/object", demo.object)):
            for t, p, q in zip(traj.timestamps, traj.positions, traj.quat_xyzw, strict=True):
                msg = bag.message("PoseStamped", t, "camera", p, q)
                data = store.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")
                ns = round(t * 1e9)
                writer.add_message(channels[topic], ns, bytes(data), ns)
        writer.finish()
    hand, obj, _ = import_bag(path, "/hand", "/object")
    assert_same(hand, demo.hand)
    assert_same(obj, demo.object)
    folder = write_bag(tmp_path / "demo_sqlite", "sqlite3", demo, "topics")
    (folder / "metadata.yaml").unlink()
    (db3,) = folder.glob("*.db3")
    hand, obj, _ = import_bag(db3, "/hand_pose", "/object_pose")
    assert_same(hand, demo.hand)
    assert_same(obj, demo.object)


def test_not_an_mcap_file(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    r = runner.invoke(app, ["import", str(junk), "--list"])
    assert r.exit_code == 2 and "junk.mcap: not an MCAP file" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
