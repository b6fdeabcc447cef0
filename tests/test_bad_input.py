"""Every command refuses bad input the same way (issue #6): exit code 2, one line on stderr
that names the file (and the line where there is one) and says what is wrong, no traceback,
and nothing written, not even a temporary folder."""

import json
import os

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from demo2robot.cli import app
from demo2robot.example import example_folder
from demo2robot.io import read_trajectory
from demo2robot.sim import simulate, write_demonstration
from demo2robot.sim.meshes import object_mesh

runner = CliRunner()
EXAMPLE = example_folder()
HAND, OBJECT = EXAMPLE / "hand.tum", EXAMPLE / "object.tum"
GOOD_POSE = ["0", "0", "0", "0", "0", "0", "1"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Good inputs to combine with one bad one: two door demonstrations and their mesh, the
    corrected output of one, a learnt model."""
    d = tmp_path_factory.mktemp("good")
    geometry = simulate("door", 0).geometry
    for seed in (0, 1):
        write_demonstration(simulate("door", seed, geometry=geometry), d / f"door{seed}")
    object_mesh(geometry).export(d / "door.stl")
    for args in (
        ["correct", d / "door0/hand.tum", d / "door0/object.tum", "-o", d / "corrected"],
        ["learn", d / "door0", d / "door1", "--mesh", d / "door.stl", "-o", d / "model.json"],
    ):
        r = runner.invoke(app, [str(a) for a in args])
        assert r.exit_code == 0, r.output
    return d


def _lines_of(path):
    return [line for line in path.read_text().splitlines() if line and not line.startswith("#")]


def _variant(tmp_path, name, lines):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _trajectory_cases(tmp_path):
    """(file, message) of bad trajectory files, each with what the error must say."""
    good = _lines_of(OBJECT)
    late = [" ".join([f"{float(x.split()[0]) + 1e5:.6f}", *x.split()[1:]]) for x in good]
    still = [" ".join([x.split()[0], *good[0].split()[1:]]) for x in good]
    (tmp_path / "garbage.tum").write_bytes(bytes(range(128, 256)) * 4)
    (tmp_path / "folder.tum").mkdir()
    return [
        (tmp_path / "missing.tum", "cannot read file"),
        (tmp_path / "folder.tum", "cannot read file"),
        (tmp_path / "garbage.tum", "not a text file"),
        (_variant(tmp_path, "empty.tum", []), "no poses in file"),
        (
            _variant(tmp_path, "columns.tum", [*good[:3], "1700000000.2 0 0 0 0 0 0"]),
            ":4: expected 8",
        ),
        (_variant(tmp_path, "nan.tum", [*good[:2], "1700000000.2 0 nan 0 0 0 0 1"]), ":3: NaN"),
        (_variant(tmp_path, "inf.tum", [*good[:2], "1700000000.2 0 0 inf 0 0 0 1"]), ":3: NaN"),
        (_variant(tmp_path, "text.tum", [*good[:2], "1700000000.2 0 zero 0 0 0 0 1"]), ":3:"),
        (_variant(tmp_path, "zero.tum", [*good[:2], "1700000000.2 0 0 0 0 0 0 0"]), ":3: zero"),
        (_variant(tmp_path, "dup.tum", [good[0], good[0], *good[1:]]), ":2: duplicate timestamp"),
        (_variant(tmp_path, "dec.tum", [good[1], good[0], *good[2:]]), ":2: decreasing timestamp"),
        (_variant(tmp_path, "csv.csv", ["timestamp,tx,ty", "1,2,3"]), "csv.csv"),
        (_variant(tmp_path, "late.tum", late), "no time overlap"),
        (_variant(tmp_path, "still.tum", still), "no manipulation found"),
    ]


def check_refused(tmp_path, args, message, out, name=None):
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 2, (args, r.output)
    assert r.stdout == ""
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("demo2robot: error: "), r.stderr
    assert message in err[0], (message, err[0])
    if name is not None:
        assert name in err[0], (name, err[0])
    assert "Traceback" not in r.stderr
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}*")), "a temporary was left behind"


def test_bad_trajectory_files(tmp_path):
    for bad, message in _trajectory_cases(tmp_path):
        out = tmp_path / "out"
        # the object stream never moving names the hand file, whose stream it was judged with
        name = None if message in ("no manipulation found", "no time overlap") else bad.name
        strict = ["--strict-stamps"] if bad.name == "dup.tum" else []
        check_refused(tmp_path, ["correct", HAND, bad, "-o", out, *strict], message, out, name)


def test_a_repeated_stamp_is_dropped_with_one_warning_by_default(tmp_path):
    good = _lines_of(OBJECT)
    dup = _variant(tmp_path, "dup.tum", [good[0], good[0], good[1], good[1], *good[2:]])
    r = runner.invoke(app, ["correct", str(HAND), str(dup), "-o", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    warnings = [line for line in r.stderr.splitlines() if "dropped" in line]
    stamp = good[0].split()[0]
    assert len(warnings) == 1 and "2 poses dropped" in warnings[0], r.stderr
    assert "dup.tum:2" in warnings[0] and stamp in warnings[0]


def test_unnormalised_quaternions_are_normalised_and_csv_with_a_header_is_read(tmp_path):
    rows = [x.split() for x in _lines_of(OBJECT)]
    scaled = [" ".join([r[0], *r[1:4], *(f"{3.0 * float(v):.9g}" for v in r[4:])]) for r in rows]
    csv = ["qw,qx,qy,qz,timestamp,tx,ty,tz"] + [
        ",".join([r[7], r[4], r[5], r[6], r[0], r[1], r[2], r[3]]) for r in rows
    ]
    for name, lines in (("scaled.tum", scaled), ("object.csv", csv)):
        out = tmp_path / name.split(".")[0]
        r = runner.invoke(
            app, ["correct", str(HAND), str(_variant(tmp_path, name, lines)), "-o", str(out)]
        )
        assert r.exit_code == 0, r.output
        reference = tmp_path / "reference"
        if not reference.exists():
            assert (
                runner.invoke(
                    app, ["correct", str(HAND), str(OBJECT), "-o", str(reference)]
                ).exit_code
                == 0
            )
        ours, theirs = (read_trajectory(f / "object.tum") for f in (out, reference))
        np.testing.assert_allclose(ours.as_array(), theirs.as_array(), rtol=0, atol=1e-8)


def _mesh_cases(tmp_path):
    (tmp_path / "garbage.stl").write_bytes(os.urandom(84) + b"\x00" * 16)
    (tmp_path / "nonsense.ply").write_text("ply\nnonsense\n")
    (tmp_path / "nothing.obj").write_text("# no vertices\n")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    return [
        (tmp_path / "missing.stl", "no such mesh file"),
        (tmp_path / "garbage.stl", "garbage.stl"),
        (tmp_path / "nonsense.ply", "nonsense.ply"),
        (tmp_path / "nothing.obj", "nothing.obj"),
        (tmp_path / "points.obj", "points.obj"),
    ]


def test_bad_meshes(tmp_path, inputs):
    for mesh, message in _mesh_cases(tmp_path):
        out = tmp_path / "out.json"
        for args in (
            ["adapt-grasp", inputs / "corrected", "--mesh", mesh, "-o", out],
            ["sample-grasps", "--mesh", mesh, "-o", out],
            ["learn", inputs / "door0", inputs / "door1", "--mesh", mesh, "-o", out],
        ):
            check_refused(tmp_path, args, message, out)


def test_bad_gripper_specs(tmp_path, inputs):
    good = (
        'name = "g"\nmax_opening = 0.09\nfinger_length = 0.045\nfinger_width = 0.02\n'
        "finger_thickness = 0.012\n[palm]\nsize = [0.05, 0.12, 0.06]\n"
    )
    cases = {
        "unknown-preset": (None, "no such gripper preset"),
        "notoml.toml": ("this is [not toml", "not valid TOML"),
        "missing.toml": ("max_opening = 0.09\n", "missing finger_length"),
        "negative.toml": (good.replace("0.09", "-0.09"), "max_opening must be a positive"),
        "string.toml": (good.replace("0.045", '"long"'), "finger_length"),
        "palm.toml": (good.replace("[0.05, 0.12, 0.06]", "[0.05, 0.12]"), "palm"),
        "binary.toml": (None, "not a text file"),
    }
    for name, (text, message) in cases.items():
        spec = tmp_path / name
        if text is not None:
            spec.write_text(text)
        elif name.endswith(".toml"):
            spec.write_bytes(bytes(range(128, 256)))
        out = tmp_path / "out.json"
        check_refused(
            tmp_path,
            [
                "adapt-grasp",
                inputs / "corrected",
                "--mesh",
                inputs / "door.stl",
                "--gripper",
                spec,
                "-o",
                out,
            ],
            message,
            out,
        )


def test_an_object_the_gripper_cannot_hold(tmp_path, inputs):
    trimesh.creation.box([0.6, 0.6, 0.6]).export(tmp_path / "block.stl")
    out = tmp_path / "out.json"
    args = ["adapt-grasp", inputs / "corrected", "--mesh", tmp_path / "block.stl", "-o", out]
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 2 and ("does not fit" in r.stderr or "collision-free" in r.stderr)
    assert not out.exists()


def test_bad_model_files(tmp_path, inputs):
    model = json.loads((inputs / "model.json").read_text())
    cases = {
        "other.json": ({**model, "format": "something-else"}, "not a demo2robot motion model"),
        "newer.json": ({**model, "version": 99}, "version 99"),
        "segments.json": ({**model, "segments": "none"}, "segments"),
        "list.json": ([1, 2, 3], "not a demo2robot motion model"),
        "garbage.json": (None, "not a text file"),
        "broken.json": ("{", "not valid JSON"),
        "missing.json": (..., "cannot read file"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / name
        if content is None:
            path.write_bytes(bytes(range(128, 256)))
        elif isinstance(content, str):
            path.write_text(content)
        elif content is not ...:
            path.write_text(json.dumps(content))
        out = tmp_path / "gen"
        check_refused(
            tmp_path, ["generate", path, "--object-pose", *GOOD_POSE, "-o", out], message, out, name
        )


@pytest.mark.parametrize(
    "pose", [["0", "0", "nan", "0", "0", "0", "1"], ["0", "0", "0", "0", "0", "0", "0"]]
)
def test_bad_object_pose(tmp_path, inputs, pose):
    out = tmp_path / "gen"
    check_refused(
        tmp_path,
        ["generate", inputs / "model.json", "--object-pose", *pose, "-o", out],
        "--object-pose",
        out,
    )


def test_bad_candidate_grasps_and_folders(tmp_path, inputs):
    bad = tmp_path / "grasps.json"
    bad.write_text(json.dumps([{"position": [0, 0], "quaternion_xyzw": [0, 0, 0, 1]}]))
    out = tmp_path / "out.json"
    mesh = inputs / "door.stl"
    for args, message in (
        (["adapt-grasp", inputs / "corrected", "--mesh", mesh, "--candidates", bad], "grasp 0"),
        (["adapt-grasp", tmp_path / "nowhere", "--mesh", mesh], "not a folder"),
        (["adapt-grasp", inputs / "door0", "--mesh", mesh], "missing segments.csv"),
        (
            ["learn", inputs / "door0", tmp_path / "nowhere", "--mesh", mesh],
            "not a demonstration folder",
        ),
    ):
        check_refused(tmp_path, [*args, "-o", out], message, out)


def test_unnormalised_object_pose_is_normalised(tmp_path, inputs):
    outs = []
    for w in ("1", "3"):
        out = tmp_path / f"gen{w}"
        r = runner.invoke(
            app,
            [
                "generate",
                str(inputs / "model.json"),
                "--object-pose",
                *GOOD_POSE[:6],
                w,
                "-o",
                str(out),
            ],
        )
        assert r.exit_code == 0, r.output
        outs.append((out / "tcp.tum").read_bytes())
    assert outs[0] == outs[1]
    np.testing.assert_equal(len(outs[0]) > 0, True)
