"""``demo2robot batch``: every task's demonstrations corrected, its grasp adapted, each
demonstration retargeted and the model fit, on local processes or a Dask cluster; failures
alone, resuming, and the outputs the same as the single commands'."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from demo2robot.batch import BatchOptions, correct_unit, find_tasks, read_task_file, run_batch
from demo2robot.cli import app
from demo2robot.io.outputs import read_robot_trajectory
from demo2robot.io.tum import read_corrected, read_trajectory
from demo2robot.se3 import SE3

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def files(folder):
    """Every file under ``folder`` but the resume records: relative path → bytes."""
    folder = Path(folder)
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and ".batch" not in p.parts
    }


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Two tasks: bowl (two simulated demonstrations and one whose hand file is broken) and
    slide (two, with a task.toml setting correct's options)."""
    base = tmp_path_factory.mktemp("batch")
    root = base / "root"
    for task, seed in (("bowl", 0), ("slide", 5)):
        r = invoke("demonstrate", "--task", task, "-n", 2, "--seed", seed, "-o", root / task)
        assert r.exit_code == 0, r.output
        (root / task / f"{task}.stl").rename(root / task / "object.stl")
    broken = root / "bowl" / "bowl02"
    shutil.copytree(root / "bowl" / "bowl00", broken)
    lines = (broken / "hand.tum").read_text().splitlines()
    lines[5] = "1.0 2.0 nan"
    (broken / "hand.tum").write_text("\n".join(lines) + "\n")
    (root / "slide" / "task.toml").write_text(
        'gripper = "pr2"\n[options]\ndelta-p = 0.003\nhand-sigma = [0.006, 3.5]\n'
        'kernel = "cauchy"\n'
    )
    return root


@pytest.fixture(scope="module")
def local(root, tmp_path_factory):
    """The batch run on two local processes, with its command's result."""
    out = tmp_path_factory.mktemp("local") / "out"
    r = invoke("--reproducible", "batch", root, "-o", out, "--workers", 2)
    return out, r


def test_a_bad_demonstration_fails_alone(local):
    out, r = local
    assert r.exit_code == 1, r.output
    failed = [line for line in r.stderr.splitlines() if "failed" in line]
    assert len(failed) == 1 and "bowl/bowl02" in failed[0] and "hand.tum:6" in failed[0]
    manifest = json.loads((out / "manifest.json").read_text())
    status = {(d["task"], d["name"]): d["status"] for d in manifest["demonstrations"]}
    assert status == {
        ("bowl", "bowl00"): "ok",
        ("bowl", "bowl01"): "ok",
        ("bowl", "bowl02"): "failed",
        ("slide", "slide00"): "ok",
        ("slide", "slide01"): "ok",
    }
    bad = next(d for d in manifest["demonstrations"] if d["status"] == "failed")
    assert "expected 8 columns" in bad["error"] and not (out / "bowl" / "bowl02").exists()
    assert [t["status"] for t in manifest["tasks"]] == ["ok", "ok"]
    assert manifest["tasks"][0]["demonstrations"] == ["bowl00", "bowl01"]
    # --reproducible: every wall time 0
    for record in manifest["demonstrations"] + manifest["tasks"]:
        assert all(v == 0.0 for v in record.get("seconds", {}).values())
    assert "4 of 5 demonstrations done, 2 tasks" in r.stdout


def test_the_corrections_are_those_of_demo2robot_correct(root, local, tmp_path):
    out, _ = local
    for task, options in (("bowl", []), ("slide", ["--delta-p", 0.003, "--hand-sigma", 0.006])):
        if options:
            options = [*options, 3.5, "--kernel", "cauchy"]
        for demo in (f"{task}00", f"{task}01"):
            single = tmp_path / task / demo
            raw = root / task / demo
            r = invoke("correct", raw / "hand.tum", raw / "object.tum", "-o", single, *options)
            assert r.exit_code == 0, r.output
            ours = {k: v for k, v in files(out / task / demo).items() if "/" not in k}
            assert ours == files(single)


def test_each_robot_trajectory_holds_the_task_grasp_in_manipulation(local):
    """Recomputed from the files: in manipulation the TCP is the corrected object's pose
    times the task's grasp (eq. 11) and the gripper is closed; open elsewhere."""
    out, _ = local
    for task in ("bowl", "slide"):
        record = json.loads((out / task / "grasp.json").read_text())
        grasp = SE3.from_pos_quat(record["position"], record["quaternion_xyzw"])
        assert (out / task / "model.json").is_file()
        for demo in (f"{task}00", f"{task}01"):
            tcp, labels, closed = read_robot_trajectory(out / task / demo / "robot")
            _, obj, corrected_labels = read_corrected(out / task / demo)
            assert labels == corrected_labels
            manipulation = np.array(labels) == "manipulation"
            np.testing.assert_array_equal(closed, manipulation)
            held = obj.poses[np.flatnonzero(manipulation)] @ grasp
            np.testing.assert_allclose(tcp.positions[manipulation], held.translation, atol=2e-6)


def test_a_rerun_skips_what_is_done_and_redoes_what_changed(root, local, tmp_path):
    out, _ = local
    copy_root, copy_out = tmp_path / "root", tmp_path / "out"
    shutil.copytree(root, copy_root)
    shutil.copytree(out, copy_out)
    before = files(copy_out)
    stamps = {p: p.stat().st_mtime_ns for p in copy_out.rglob("*.tum")}
    r = invoke("--reproducible", "batch", copy_root, "-o", copy_out, "--workers", 1)
    assert r.exit_code == 1
    after = files(copy_out)
    # the same, but for the broken file's path in the manifest's error
    moved = after.pop("manifest.json").replace(bytes(copy_root), bytes(root))
    assert moved == before.pop("manifest.json") and after == before
    assert {p: p.stat().st_mtime_ns for p in copy_out.rglob("*.tum")} == stamps
    # one demonstration's file changes: it and its task are redone, nothing else
    hand = copy_root / "slide" / "slide01" / "hand.tum"
    lines = hand.read_text().splitlines()
    hand.write_text("\n".join(lines[:-3]) + "\n")  # the last three samples gone
    r = invoke("--reproducible", "batch", copy_root, "-o", copy_out, "--workers", 1)
    assert r.exit_code == 1
    changed = {
        str(p.relative_to(copy_out))
        for p, t in stamps.items()
        if not p.exists() or p.stat().st_mtime_ns != t
    }
    assert changed and all(c.startswith("slide/") for c in changed)
    assert any(c.startswith("slide/slide01/") for c in changed)
    assert "slide/slide00/hand.tum" not in changed  # corrected again? no: only retargeted
    assert any(c.startswith("slide/slide00/robot/") for c in changed)


def test_a_run_killed_midway_keeps_what_was_finished(root, tmp_path):
    """One demonstration finished before the run was killed (its unit's outputs and its
    record in place, a half-written folder of another left over): the next run does not
    correct it again."""
    out = tmp_path / "out"
    (task,) = [t for t in find_tasks(root) if t.name == "slide"]
    demo = task.demonstrations[0]
    first = correct_unit(
        demo,
        task.settings,
        out / "slide" / demo.name,
        out / ".batch" / "slide" / f"{demo.name}.json",
    )
    assert first["status"] == "ok"
    (out / "slide" / ".slide01.leftover").mkdir()
    stamp = (out / "slide" / demo.name / "hand.tum").stat().st_mtime_ns
    result = run_batch(root, out, BatchOptions(workers=1, reproducible=True))
    assert (out / "slide" / demo.name / "hand.tum").stat().st_mtime_ns == stamp
    statuses = {d["name"]: d["status"] for d in result.manifest["demonstrations"]}
    assert statuses["slide00"] == statuses["slide01"] == "ok"


def test_a_dask_cluster_gives_the_same_outputs(root, local, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _ = local
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        r = invoke(
            "--reproducible",
            "batch",
            root,
            "-o",
            tmp_path / "dask",
            "--scheduler",
            cluster.scheduler_address,
        )
    assert r.exit_code == 1, r.output
    assert files(tmp_path / "dask") == files(out)


def test_the_lerobot_dataset_of_a_batch(root, local, tmp_path):
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    out, _ = local
    dataset = tmp_path / "lerobot"
    r = invoke("--reproducible", "batch", root, "-o", out, "--lerobot", dataset, "--fps", 20)
    assert r.exit_code == 1
    episodes = pq.read_table(dataset / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    assert episodes.num_rows == 4
    data = pq.read_table(dataset / "data" / "chunk-000" / "file-000.parquet").to_pydict()
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert info["fps"] == 20 and info["total_episodes"] == 4
    # the first frame of each episode: the TCP where the robot trajectory starts
    starts = [i for i, f in enumerate(data["frame_index"]) if f == 0]
    names = [("bowl", "bowl00"), ("bowl", "bowl01"), ("slide", "slide00"), ("slide", "slide01")]
    for i, (task, demo) in zip(starts, names, strict=True):
        tcp, _, _ = read_robot_trajectory(out / task / demo / "robot")
        state = np.array(data["observation.state"][i])
        np.testing.assert_allclose(state[:3], tcp.positions[0], atol=1e-6)
        obj = read_trajectory(out / task / demo / "object.tum")
        pose = np.array(data["observation.object_pose"][i])
        np.testing.assert_allclose(pose[:3], obj.positions[0], atol=1e-6)


def test_task_files(tmp_path):
    path = tmp_path / "task.toml"
    path.write_text('gripper = "panda"\n[options]\nobject-sigma = [0.003, 2]\n')
    settings = read_task_file(path)
    assert settings.gripper == "panda" and settings.object_sigma == (0.003, 2.0)
    assert settings.pipeline().correct.object_sigma_position == 0.003


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("gripper = [1]\n", "gripper must be"),
        ("colour = 1\n", "unknown key 'colour'"),
        ("[options]\nspeed = 1\n", "unknown option 'speed'"),
        ("[options]\ndelta-p = -1\n", "delta-p must be positive"),
        ("[options]\nhand-sigma = 0.01\n", "hand-sigma must be two numbers"),
        ("[options]\nkernel = 'tukey'\n", "kernel"),
        ("[options\n", "not TOML"),
    ],
)
def test_bad_task_files_exit_2_before_any_work(root, tmp_path, text, message):
    bad_root = tmp_path / "root"
    shutil.copytree(root / "slide", bad_root / "slide")
    (bad_root / "slide" / "task.toml").write_text(text)
    r = invoke("batch", bad_root, "-o", tmp_path / "out")
    assert r.exit_code == 2, r.output
    assert "task.toml" in r.stderr and message in r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "out").exists()


def test_bad_arguments_exit_2(root, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    for args, message in (
        ((tmp_path / "nothing",), "not a folder"),
        ((empty,), "no task found"),
        ((root, "--workers", 0), "--workers"),
        ((root, "--fps", 0), "--fps"),
    ):
        r = invoke("batch", *args, "-o", tmp_path / "out")
        assert r.exit_code == 2 and message in r.stderr, (args, r.output)
        assert not (tmp_path / "out").exists()
    pytest.importorskip("distributed")
    r = invoke("batch", root, "-o", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9")
    assert r.exit_code == 2 and "Dask scheduler" in r.stderr
    assert not (tmp_path / "out").exists()
