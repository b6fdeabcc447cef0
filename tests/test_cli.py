"""The command line: outputs of `correct` (DESIGN.md contract) and its error behaviour."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from demo2robot.cli import app
from demo2robot.example import example_folder
from demo2robot.io import read_trajectory

runner = CliRunner()
EXAMPLE = example_folder()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_correct_writes_the_contract_outputs(tmp_path):
    out = tmp_path / "out"
    r = invoke("correct", EXAMPLE / "hand.tum", EXAMPLE / "object.tum", "-o", out)
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == [
        "grasp.json",
        "hand.tum",
        "object.tum",
        "segments.csv",
    ]
    hand, obj = read_trajectory(out / "hand.tum"), read_trajectory(out / "object.tum")
    np.testing.assert_array_equal(hand.timestamps, obj.timestamps)
    # the timeline: union of the input stamps inside the common span
    hin, oin = read_trajectory(EXAMPLE / "hand.tum"), read_trajectory(EXAMPLE / "object.tum")
    union = np.union1d(hin.timestamps, oin.timestamps)
    lo, hi = max(hin.timestamps[0], oin.timestamps[0]), min(hin.timestamps[-1], oin.timestamps[-1])
    np.testing.assert_allclose(hand.timestamps, union[(union >= lo) & (union <= hi)], atol=1e-6)
    lines = (out / "segments.csv").read_text().splitlines()
    assert lines[0] == "timestamp,segment,hand_observed,object_observed"
    rows = [line.split(",") for line in lines[1:]]
    assert len(rows) == len(hand)
    assert {r[1] for r in rows} == {"reach", "manipulation", "retreat"}
    assert {r[2] for r in rows} <= {"0", "1"} and {r[3] for r in rows} <= {"0", "1"}
    # a stamp of the hand stream is observed for the hand
    assert all(
        r[2] == "1" for r, t in zip(rows, hand.timestamps, strict=True) if t in set(hin.timestamps)
    )
    g = json.loads((out / "grasp.json").read_text())
    assert len(g["position"]) == 3 and len(g["quaternion_xyzw"]) == 4
    assert abs(np.linalg.norm(g["quaternion_xyzw"]) - 1) < 1e-9
    assert len(g["segments"]) == 1 and g["segments"][0]["position"] == g["position"]


def _bad_copy(tmp_path: Path, line_no: int, replacement: str) -> Path:
    lines = (EXAMPLE / "hand.tum").read_text().splitlines()
    lines[line_no - 1] = replacement
    p = tmp_path / "bad_hand.tum"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize(
    ("line", "text", "message"),
    [
        (10, "1700000000.3 0 0 nan 0 0 0 1", ":10: NaN or infinite value"),
        (12, "1700000000.3 0 0 0 0 0 0", ":12: expected 8 columns"),
        (15, "1700000000.3 0 0 0 0 0 0 0", ":15: zero quaternion"),
        (20, "1600000000 0 0 0 0 0 0 1", ":20: decreasing timestamp"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, line, text, message):
    bad = _bad_copy(tmp_path, line, text)
    out = tmp_path / "out"
    r = invoke("correct", bad, EXAMPLE / "object.tum", "-o", out)
    assert r.exit_code == 2
    assert r.stdout == ""
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and message in err[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [bad]  # no temporary left behind


def test_no_overlap_missing_file_and_no_manipulation(tmp_path):
    late = tmp_path / "late.tum"
    hand = read_trajectory(EXAMPLE / "hand.tum").as_array()
    hand[:, 0] += 1000.0
    np.savetxt(late, hand)
    out = tmp_path / "out"
    for args, message in (
        ((late, EXAMPLE / "object.tum"), "no time overlap"),
        ((tmp_path / "nope.tum", EXAMPLE / "object.tum"), "cannot read file"),
    ):
        r = invoke("correct", *args, "-o", out)
        assert r.exit_code == 2, r.output
        assert len(r.stderr.strip().splitlines()) == 1
        assert message in r.stderr
        assert not out.exists()
    # a still object: nothing moves together with the hand
    still = tmp_path / "still.tum"
    obj = read_trajectory(EXAMPLE / "object.tum").as_array()
    obj[:, 1:4] = obj[0, 1:4]
    np.savetxt(still, obj)
    r = invoke("correct", EXAMPLE / "hand.tum", still, "-o", out)
    assert r.exit_code == 2 and "no manipulation found" in r.stderr
    assert not out.exists()


def test_failed_run_leaves_an_existing_output_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("previous")
    r = invoke("correct", tmp_path / "nope.tum", EXAMPLE / "object.tum", "-o", out)
    assert r.exit_code == 2
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    r = invoke("correct", EXAMPLE / "hand.tum", EXAMPLE / "object.tum", "-o", out)
    assert r.exit_code == 0
    assert "keep.txt" not in [p.name for p in out.iterdir()]


def test_bad_option_values(tmp_path):
    r = invoke(
        "correct",
        EXAMPLE / "hand.tum",
        EXAMPLE / "object.tum",
        "-o",
        tmp_path / "o",
        "--delta-p",
        "-1",
    )
    assert r.exit_code == 2 and "--delta-p must be positive" in r.stderr


def test_demo_and_simulate(tmp_path):
    r = invoke("demo", "-o", tmp_path / "demo")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "demo" / "correction.png").stat().st_size > 10_000
    assert "segment labels agree" in r.stdout
    # the bundled example goes on to learn the door and open it elsewhere
    for name in ("model.json", "learn.png", "door.stl", "generated/tcp.tum"):
        assert (tmp_path / "demo" / name).is_file(), name
    assert len(list((tmp_path / "demo" / "demonstrations").iterdir())) == 3
    assert "collision free True" in r.stdout and "off the true arc by" in r.stdout
    r = invoke("simulate", "cereal", "-o", tmp_path / "box", "--seed", "3", "--hand-gap", "1.0")
    assert r.exit_code == 0, r.output
    r = invoke("demo", "-o", tmp_path / "demo2", "--folder", tmp_path / "box")
    assert r.exit_code == 0, r.output
    r = invoke("simulate", "window", "-o", tmp_path / "w")
    assert r.exit_code == 2 and "unknown task" in r.stderr and not (tmp_path / "w").exists()


@pytest.mark.parametrize(
    "command",
    [
        [],
        ["correct"],
        ["demo"],
        ["simulate"],
        ["adapt-grasp"],
        ["sample-grasps"],
        ["learn"],
        ["generate"],
        ["demonstrate"],
        ["experiment"],
    ],
)
def test_help(command):
    r = runner.invoke(app, [*command, "--help"])
    assert r.exit_code == 0 and "Usage" in r.stdout


def test_demonstrate_writes_n_demonstrations_of_one_object(tmp_path):
    out = tmp_path / "demos"
    r = invoke("demonstrate", "--task", "drawer", "-n", 3, "--seed", 4, "-o", out)
    assert r.exit_code == 0, r.output
    folders = sorted(p for p in out.iterdir() if p.is_dir())
    assert [p.name for p in folders] == ["drawer00", "drawer01", "drawer02"]
    assert (out / "drawer.stl").is_file()
    # deterministic, and the same object in all: the truth of the object agrees at rest
    again = tmp_path / "again"
    invoke("demonstrate", "--task", "drawer", "-n", 3, "--seed", 4, "-o", again)
    assert (folders[1] / "hand.tum").read_bytes() == (again / "drawer01" / "hand.tum").read_bytes()
    starts = [read_trajectory(p / "truth_object.tum").positions[0] for p in folders]
    np.testing.assert_allclose(starts[0], starts[1], atol=1e-12)
    bad = invoke("demonstrate", "--task", "window", "-o", tmp_path / "w")
    assert bad.exit_code == 2 and not (tmp_path / "w").exists()
    # the hand is occluded for a second in the middle of each manipulation, as the experiments'
    for folder in folders:
        segments = (folder / "truth_segments.csv").read_text().splitlines()[1:]
        m0, m1 = (float(v) for v in segments[1].split(",")[1:])
        gaps = [line.split(",") for line in (folder / "truth_gaps.csv").read_text().splitlines()]
        assert any(
            g[0] == "hand"
            and m0 < float(g[1])
            and float(g[2]) < m1
            and abs(float(g[2]) - float(g[1]) - 1.0) < 1e-9
            for g in gaps[1:]
        )
    too_long = invoke("demonstrate", "--task", "door", "--hand-gap", 9, "-o", tmp_path / "g")
    assert too_long.exit_code == 2 and "--hand-gap 9 s does not fit seed 0" in too_long.output
    assert not (tmp_path / "g").exists()


def test_no_arguments_print_the_help_on_stdout_and_exit_2():
    r = runner.invoke(app, [], prog_name="demo2robot")
    assert r.exit_code == 2 and r.stderr == ""
    assert r.stdout.startswith("Usage: demo2robot [OPTIONS] COMMAND [ARGS]...")


def test_tab_completion_is_shown_installed_and_answered(tmp_path, monkeypatch):
    from demo2robot import clicompletion

    def completion(shell, *args):
        monkeypatch.setattr(clicompletion, "current_shell", lambda: shell)
        return runner.invoke(app, list(args), prog_name="demo2robot")

    r = completion("zsh", "--show-completion")
    assert r.exit_code == 0 and r.stdout.startswith("#compdef demo2robot"), r.output
    monkeypatch.setenv("HOME", str(tmp_path))
    for _ in range(2):  # installed again: the start-up file is not added to twice
        r = completion("bash", "--install-completion")
        assert r.exit_code == 0 and "bash completion installed" in r.stdout, r.output
    script = tmp_path / ".bash_completions" / "demo2robot.sh"
    assert "_DEMO2ROBOT_COMPLETE=bash_complete" in script.read_text()
    assert (tmp_path / ".bashrc").read_text() == f"source '{script}'\n"
    r = completion("tcsh", "--show-completion")
    assert r.exit_code == 1 and r.stderr == "Shell tcsh is not supported.\n"
    # what the installed script asks at a tab
    env = {
        "_DEMO2ROBOT_COMPLETE": "bash_complete",
        "COMP_WORDS": "demo2robot cor",
        "COMP_CWORD": "1",
    }
    r = runner.invoke(app, [], prog_name="demo2robot", env=env)
    assert r.stdout.split() == ["plain,correct"]
