"""Determinism (issue #6): every command, run twice on the same inputs with the same options,
writes byte-identical files. The only wall-clock values in any output (``seconds`` and
``timings`` in adapt-grasp's grasp.json and in the experiment's results.json, which the file
contracts ask for) are written as 0 under ``--reproducible``; without it they are the only
difference."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from demo2robot.cli import app
from demo2robot.example import example_folder

runner = CliRunner()
EXAMPLE = example_folder()
POSE = "0.9 0.1 0.2 0 0 0.38 0.92".split()
TCP = "/demo2robot/tcp"


def run_all(root: Path, reproducible: bool) -> None:
    """Every command once, each on the outputs of the ones before, into ``root``."""
    flag = ["--reproducible"] if reproducible else []
    commands = [
        ["correct", EXAMPLE / "hand.tum", EXAMPLE / "object.tum", "-o", "corrected", "--figure"],
        ["simulate", "drawer", "-o", "simulated", "--seed", "4"],
        ["demonstrate", "--task", "door", "-n", "2", "-o", "demos"],
        [
            "adapt-grasp",
            "corrected",
            "--mesh",
            "demos/door.stl",
            "-o",
            "grasp.json",
            "--plot",
            "g.png",
        ],
        ["sample-grasps", "--mesh", "demos/door.stl", "-o", "samples.json"],
        ["learn", "demos/door00", "demos/door01", "--mesh", "demos/door.stl", "-o", "model.json"],
        ["generate", "model.json", "--object-pose", *POSE, "-o", "generated"],
        ["export", "generated", "--to", "motion.bag"],
        ["export", "generated", "--to", "motion_mcap", "--storage", "mcap"],
        ["export", "generated", "--to", "motion_sqlite"],
        ["import", "motion.bag", "--hand", TCP, "--object", TCP, "-o", "imported"],
        ["demo", "-o", "demo"],
        ["experiment", "--quick", "--tasks", "slide", "-o", "report"],
    ]
    root.mkdir()
    for args in commands:
        full = [*flag, *(str(a) for a in args)]
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(root)
            r = runner.invoke(app, full)
        assert r.exit_code == 0, (args, r.output)


def files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("determinism")
    for name in ("a", "b"):
        run_all(base / name, reproducible=True)
    return base


def test_every_output_is_byte_identical(runs):
    a, b = files(runs / "a"), files(runs / "b")
    assert a.keys() == b.keys() and len(a) > 40
    differ = [name for name in a if a[name] != b[name]]
    assert differ == []


def test_without_the_flag_only_the_wall_clock_differs(runs, tmp_path):
    outputs = []
    for k in range(2):
        out = tmp_path / f"grasp{k}.json"
        args = ["adapt-grasp", runs / "a/corrected", "--mesh", runs / "a/demos/door.stl", "-o", out]
        assert runner.invoke(app, [str(a) for a in args]).exit_code == 0
        record = json.loads(out.read_text())
        assert record["seconds"] > 0
        record.pop("seconds"), record.pop("timings")
        outputs.append(record)
    assert outputs[0] == outputs[1]
