"""The experiments: one short run (`experiment --quick`) end to end, and resuming."""

import json
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from click.testing import CliRunner
from test_view import dh_link7, nodes, recording, same_rotation_wxyz, self_contained, updates

from demo2robot import experiments
from demo2robot.cli import app
from demo2robot.experiments import ExperimentOptions, run_experiments
from demo2robot.grasp import load_gripper
from demo2robot.se3 import SE3
from demo2robot.sim.knowledge import perception_errors
from demo2robot.sim.physics import FAILURES
from demo2robot.sim.render import rendering_available


def test_quick_experiment_writes_the_report(tmp_path):
    out = tmp_path / "report"
    r = CliRunner().invoke(app, ["experiment", "--quick", "-o", str(out)])
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    for key in ("tasks", "adapted", "unadapted", "cross_grasp", "execution_error_mm", "seconds"):
        assert key in results
    assert isinstance(results["robot"], str) and results["robot"]
    # the gaps are on by default, each a number named with its unit
    gaps = results["sim_to_real"]
    assert gaps and all(isinstance(v, float) and v > 0 for v in gaps.values())
    assert all(name.rsplit("_", 1)[1] in ("deg", "mm", "pct") for name in gaps)
    assert results["tasks"] == ["bowl", "slide"]
    for method in ("adapted", "unadapted"):
        for task in results["tasks"]:
            record, runs = results[method][task], results["trials"][task][method]
            check_record(record, runs)
    for task in results["tasks"]:
        assert set(results["cross_grasp"][task]) == {*results["tasks"], "average"}
    # Fig. 7 is for the tasks a mechanism constrains, over the executions that held on
    assert set(results["execution_error_mm"]) == {"slide"}
    for method, name in (("corrected", "adapted"), ("interpolated", "interpolated")):
        error = results["execution_error_mm"]["slide"][method]
        runs = results["trials"]["slide"][name]
        kept = [t for t in runs if t["grasped"] and t["held"] and not t["collided"]]
        assert error["executions"] == len(kept)
        if error["executions"]:
            assert 0 <= error["mean"] <= error["max"]
            assert len(error["curve"]) == ExperimentOptions().curve_points
    readme = (out / "README.md").read_text()
    assert "Table I" in readme and "Where this differs from the paper" in readme
    for name in ("fig2_slide.png", "fig4_bowl.png", "fig6_bowl.png", "fig7.png"):
        assert (out / name).stat().st_size > 1000
        assert f"]({name})" in readme
    # a 3D view per task, linked with what it shows (decoded in the test below)
    for task in results["tasks"]:
        page = out / f"view_{task}.html"
        assert page.stat().st_size > 100_000 and self_contained(page.read_text())
        (line,) = [x for x in readme.splitlines() if f"](view_{task}.html)" in x]
        assert "offline" in line and "adapted" in line and "unadapted" in line
    # the snapshots are there where this machine renders (of the approach's first execution
    # in the arm's reach), else the report says why
    if rendering_available()[0]:
        for task in results["tasks"]:
            if any(t["failure"] != "unreachable" for t in results["trials"][task]["adapted"]):
                assert (out / f"fig5_{task}.png").stat().st_size > 1000
            else:
                assert f"No snapshots of {task}" in readme
    else:
        assert not (out / "fig5_slide.png").exists() and "were skipped" in readme
    # the progress folder is gone once the report is complete
    assert not (tmp_path / ".report.progress").exists()


def test_on_the_arm_every_execution_is_placed_in_its_base_frame_and_counted(tmp_path):
    options = ExperimentOptions(tasks=("bowl",), demonstrations=2, executions=2)
    work = tmp_path / "progress"
    results = run_experiments(options, work=work)
    check_view(work, results)
    assert results["robot"] == "panda"
    for method in ("adapted", "unadapted"):
        runs = results["trials"]["bowl"][method]
        check_record(results[method]["bowl"], runs)
        for t in runs:
            # the object's start in the arm's base frame, within the arm's reach of its
            # shoulder (0.333 m up), in front of it
            p = np.asarray(t["placement"][:3])
            assert np.linalg.norm(p - [0.0, 0.0, 0.333]) < 1.2 and p[0] > 0.0
            if t["failure"] == "unreachable":
                assert not t["grasped"] and not t["collided"]


def check_view(work, results):
    """view_bowl.html: the demonstration and an execution of each method side by side; the
    arm's link 7 where Franka's DH table puts it at the executed joints that the unit saved,
    the fingers opening and closing, the carried object moving."""
    _, messages = recording((work / "view_bowl.html").read_text())
    found = nodes(messages)
    for name in ("/demonstration/hand", "/demonstration/object/mesh", "/demonstration/caption"):
        assert name in found, name
    for method in ("adapted", "unadapted"):
        group = f"/{method}"
        for part in ("arm_link7", "finger_left", "object", "world", "tcp_path", "caption"):
            assert f"{group}/{part}" in found, (group, part)
        caption = next(
            m["props"]["text"] for _, m in messages if m.get("name") == f"{group}/caption"
        )
        assert caption.startswith(method) and "executed joint states" in caption
        # the execution shown is the first in the arm's reach: its outcome is in the caption
        runs = results["trials"]["bowl"][method]
        i = next(k for k, t in enumerate(runs) if t["failure"] != "unreachable")
        assert f"execution {i + 1}, " in caption
        assert ("success" in caption) == runs[i]["success"]
        with np.load(work / f"view_bowl_{method}.npz") as part:
            xml, times, qpos = str(part["xml"]), part["times"], part["qpos"]
        model = mujoco.MjModel.from_xml_string(xml)
        address = [model.joint(f"arm_joint{k}").qposadr[0] for k in range(1, 8)]
        link0 = model.body("arm_link0")  # the base, fixed in the world
        base = SE3.from_pos_quat(link0.pos, np.roll(link0.quat, -1)).as_matrix()[0]
        positions = updates(messages, f"{group}/arm_link7", "SetPositionMessage")
        turns = updates(messages, f"{group}/arm_link7", "SetOrientationMessage")
        assert len(positions) == len(turns) > 20
        for (t, p), (_, w) in zip(positions, turns, strict=True):
            row = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
            T = base @ dh_link7(qpos[row, address])
            np.testing.assert_allclose(p, T[:3, 3], atol=1e-5)
            assert same_rotation_wxyz(w, SE3.from_matrix(T).quat_xyzw[0])
        # the fingers open and close: their distance varies by most of the opening
        left = dict(
            (round(t, 6), p)
            for t, p in updates(messages, f"{group}/finger_left", "SetPositionMessage")
        )
        right = dict(
            (round(t, 6), p)
            for t, p in updates(messages, f"{group}/finger_right", "SetPositionMessage")
        )
        gaps = [np.linalg.norm(left[t] - right[t]) for t in left.keys() & right.keys()]
        assert max(gaps) - min(gaps) > 0.5 * load_gripper("pr2").max_opening
        if runs[i]["grasped"]:  # the bowl moved with the gripper
            moved = [p for _, p in updates(messages, f"{group}/object", "SetPositionMessage")]
            assert np.linalg.norm(moved[-1] - moved[0]) > 0.05


def check_record(record, runs):
    """A method's record on a task against its executions, recounted here."""
    n, k = len(runs), sum(t["success"] for t in runs)
    assert record["n"] == record["trials"] == n and record["successes"] == k
    low, high = record["wilson95"]
    assert 0.0 <= low <= k / n <= high <= 1.0 and high - low > 0.2  # wide for few trials
    failures = [t["failure"] for t in runs if t["failure"] is not None]
    assert record["failures"] == {f: failures.count(f) for f in set(failures)}
    for t in runs:
        assert (t["failure"] is None) == t["success"]
        assert t["failure"] in (None, *FAILURES)
        if t["failure"] == "no_grasp":
            assert not t["grasped"]
        if t["failure"] == "collision":
            assert t["collided"]
        if t["collided"]:  # what hit what: the robot's geom first
            assert t["collision"][0].startswith(("gripper_", "arm_"))
        assert len(t["placement"]) == 7
        assert np.linalg.norm(t["placement"][3:]) == pytest.approx(1.0, abs=1e-5)


def test_an_interrupted_run_resumes_from_its_finished_parts(tmp_path, monkeypatch):
    options = ExperimentOptions(tasks=("slide",), demonstrations=2, executions=1)
    work = tmp_path / "progress"
    first = run_experiments(options, work=work)
    saved = sorted(p.name for p in work.glob("*.json"))
    units = ["adapted", "grasp-average", "grasp-slide", "interpolated", "unadapted"]
    assert saved == [f"slide-{unit}.json" for unit in units]
    assert (work / "view_slide.html").exists()
    # lose one part, as a run stopped before it finished would, and the view: nothing else
    # is redone, the view is written again from the parts the units saved
    (work / "slide-unadapted.json").unlink()
    (work / "view_slide.html").unlink()
    calls = []
    real_learn = experiments.learn

    def counting_learn(*args, **kwargs):
        calls.append(kwargs)
        return real_learn(*args, **kwargs)

    monkeypatch.setattr(experiments, "learn", counting_learn)
    second = run_experiments(options, work=work)
    assert calls == [{"corrected": False, "adapted": False, "grasp": None, "hand_at": "flange"}]
    assert (work / "view_slide.html").stat().st_size > 100_000
    # the same results; the time is the work of every part, the resumed ones' included
    seconds = first.pop("seconds"), second.pop("seconds")
    assert second == first
    assert seconds[1] > 0.5 * seconds[0]


def test_a_progress_folder_of_other_options_is_emptied(tmp_path):
    store = experiments.Checkpoint(tmp_path / "progress", "key-a")
    store.put("door-adapted", {"trials": []})
    assert experiments.Checkpoint(tmp_path / "progress", "key-a").get("door-adapted") == {
        "trials": []
    }
    assert experiments.Checkpoint(tmp_path / "progress", "key-b").get("door-adapted") is None
    # a unit cut short while being written reads as not done
    (tmp_path / "progress" / "door-unadapted.json").write_text('{"trials": [')
    assert experiments.Checkpoint(tmp_path / "progress", "key-b").get("door-unadapted") is None
    pr2, panda = load_gripper("pr2"), load_gripper("panda")
    key = ExperimentOptions().key(pr2)
    assert ExperimentOptions(seed=1).key(pr2) != key
    assert ExperimentOptions().key(panda) != key
    assert ExperimentOptions(snapshots=True).key(pr2) == key


def test_perception_errors_are_the_trackers_noise_averaged_over_a_second():
    options = ExperimentOptions(executions=200)
    errors = perception_errors(options.executions, options.look_frames, options.seed)
    # 1.5 mm per axis over 30 frames: about 0.27 mm per axis
    spread = errors.translation.std(axis=0)
    assert np.all((0.2e-3 < spread) & (spread < 0.35e-3))
    again = perception_errors(options.executions, options.look_frames, options.seed)
    np.testing.assert_array_equal(again.translation, errors.translation)


@pytest.mark.parametrize(
    "bad",
    [{"tasks": ("window",)}, {"tasks": ()}, {"tasks": ("door", "door")}, {"executions": 0}],
)
def test_bad_experiment_options(bad):
    with pytest.raises(ValueError):
        ExperimentOptions(**bad)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tasks", "door,window"], "window"),
        (["--tasks", "door,door"], "each once"),
        (["-o", "{tmp}/file.txt"], "not a directory"),
        (["-o", "."], "current folder"),
    ],
)
def test_bad_experiment_arguments_exit_2_before_any_work(tmp_path, monkeypatch, args, message):
    (tmp_path / "file.txt").write_text("a file\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(experiments, "learn", lambda *a, **k: pytest.fail("work was started"))
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "-o" not in argv:
        argv += ["-o", str(tmp_path / "r")]
    r = CliRunner().invoke(app, ["experiment", *argv])
    assert r.exit_code == 2 and message in r.output, r.output
    assert not (tmp_path / "r").exists()
    assert (tmp_path / "file.txt").read_text() == "a file\n"


def test_failure_causes_split_what_the_executions_measured():
    def trial(failure, grasped=False, held=False, collision=None):
        return {"failure": failure, "grasped": grasped, "held": held, "collision": collision}

    runs = [
        trial(None, True, True),
        trial("unreachable"),
        trial("not_done", grasped=True, held=False),  # the handle slipped out
        trial("not_done", grasped=True, held=True),  # held on, the door opened too little
        trial("collision", collision=["arm_link6", "table"]),
        trial("collision", collision=["gripper_palm", "door_panel"]),
        trial("collision", collision=["arm_link6", "table"]),
    ]
    text = experiments.failure_causes(runs)
    assert text == (
        "1 unreachable (the IK found no joint path); "
        "1 not_done, lost from the fingers before the release; "
        "1 not_done, held but moved too little or not placed; "
        "3 collision, most often arm_link6 on table (2)"
    )
    assert experiments.failure_causes(runs[:1]) == ""


def test_the_first_placement_is_the_scene_as_demonstrated_the_others_move_it():
    options = ExperimentOptions(executions=5)
    about = np.array([0.6, -0.1, 0.2])
    where = experiments.placements(options, about)
    np.testing.assert_array_equal(where[0].as_matrix(), np.eye(4)[None])
    for p in where[1:]:  # turned about the vertical through ``about``, shifted in the floor
        moved = p.act(about)[0] - about
        assert np.abs(moved[:2]).max() <= options.shift + 1e-12 and abs(moved[2]) < 1e-12
        assert not np.allclose(p.as_matrix(), np.eye(4))


def test_a_method_out_of_the_arms_reach_is_viewed_with_the_arm_at_rest(tmp_path):
    """A method none of whose executions the arm could plan: its group in the task's view
    is the first execution's scene with the arm at its rest posture (link 7 where Franka's DH
    table puts it at ``Robot.rest``), the object where it stands, and the planned TCP path."""
    from test_physics import GRIPPER, planned

    from demo2robot.sim.physics import build_scene

    g, robot, plan = planned("bowl")
    scene = build_scene(g, robot, GRIPPER, robot.rest)
    motion = SimpleNamespace(tcp=plan.tcp, labels=["reach"] * len(plan.tcp))
    part = tmp_path / "part.npz"
    trial = SimpleNamespace(failure="unreachable")
    experiments._save_view_part(part, "unadapted", (0, motion, scene, None), [trial])
    _, messages = recording(experiments.view_page("bowl", {"unadapted": part}))
    found = nodes(messages)
    for name in ("arm_link7", "object", "world", "tcp_path"):
        assert f"/unadapted/{name}" in found, name
    caption = next(m["props"]["text"] for _, m in messages if m.get("name") == "/unadapted/caption")
    assert "out of the arm's reach" in caption and "at rest" in caption
    link0 = mujoco.MjModel.from_xml_string(scene.xml).body("arm_link0")
    base = SE3.from_pos_quat(link0.pos, np.roll(link0.quat, -1)).as_matrix()[0]
    T = base @ dh_link7(robot.rest)
    ((_, p),) = updates(messages, "/unadapted/arm_link7", "SetPositionMessage")
    np.testing.assert_allclose(p, T[:3, 3], atol=1e-5)
    ((_, q),) = updates(messages, "/unadapted/object", "SetPositionMessage")
    np.testing.assert_allclose(q, g.pose_at([0.0]).translation[0], atol=1e-6)
