"""The experiments: one short run (`experiment --quick`) end to end, and resuming."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from demo2robot import experiments
from demo2robot.cli import app
from demo2robot.experiments import ExperimentOptions, perception_errors, run_experiments


def test_quick_experiment_writes_the_report(tmp_path):
    out = tmp_path / "report"
    r = CliRunner().invoke(app, ["experiment", "--quick", "-o", str(out)])
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    for key in ("tasks", "adapted", "unadapted", "cross_grasp", "execution_error_mm", "seconds"):
        assert key in results
    assert results["tasks"] == ["cereal", "slide"]
    for task in results["tasks"]:
        assert results["adapted"][task]["trials"] == 1
        assert set(results["cross_grasp"][task]) == {*results["tasks"], "average"}
    # Fig. 7 is for the tasks a mechanism constrains
    assert set(results["execution_error_mm"]) == {"slide"}
    for method in ("corrected", "interpolated"):
        error = results["execution_error_mm"]["slide"][method]
        assert 0 <= error["mean"] <= error["max"]
        assert len(error["curve"]) == ExperimentOptions().curve_points
    readme = (out / "README.md").read_text()
    assert "Table I" in readme
    for name in ("fig2_slide.png", "fig4_cereal.png", "fig6_cereal.png", "fig7.png"):
        assert (out / name).stat().st_size > 1000
        assert f"]({name})" in readme
    # the snapshots are there, or the report says why not
    assert (out / "fig5_slide.png").exists() or "Snapshots of the executions" in readme
    # the progress folder is gone once the report is complete
    assert not (tmp_path / ".report.progress").exists()


def test_an_interrupted_run_resumes_from_its_finished_parts(tmp_path, monkeypatch):
    options = ExperimentOptions(tasks=("slide",), demonstrations=2, executions=1)
    work = tmp_path / "progress"
    first = run_experiments(options, work=work)
    saved = sorted(p.name for p in work.glob("*.json"))
    units = ["adapted", "grasp-average", "grasp-slide", "interpolated", "unadapted"]
    assert saved == [f"slide-{unit}.json" for unit in units]
    # lose one part, as a run stopped before it finished would; nothing else is redone
    (work / "slide-unadapted.json").unlink()
    calls = []
    real_learn = experiments.learn

    def counting_learn(*args, **kwargs):
        calls.append(kwargs)
        return real_learn(*args, **kwargs)

    monkeypatch.setattr(experiments, "learn", counting_learn)
    second = run_experiments(options, work=work)
    assert calls == [{"corrected": False, "adapted": False}]
    assert second == first


def test_a_progress_folder_of_other_options_is_emptied(tmp_path):
    store = experiments.Checkpoint(tmp_path / "progress", "key-a")
    store.put("door-adapted", {"trials": []})
    assert experiments.Checkpoint(tmp_path / "progress", "key-a").get("door-adapted") == {
        "trials": []
    }
    assert experiments.Checkpoint(tmp_path / "progress", "key-b").get("door-adapted") is None
    assert ExperimentOptions(seed=1).key() != ExperimentOptions().key()
    assert ExperimentOptions(snapshots=True).key() == ExperimentOptions().key()


def test_perception_errors_are_the_trackers_noise_averaged_over_a_second():
    options = ExperimentOptions(executions=200)
    errors = perception_errors(options)
    # 1.5 mm per axis over 30 frames: about 0.27 mm per axis
    spread = errors.translation.std(axis=0)
    assert np.all((0.2e-3 < spread) & (spread < 0.35e-3))
    np.testing.assert_array_equal(perception_errors(options).translation, errors.translation)


@pytest.mark.parametrize("bad", [{"tasks": ("window",)}, {"tasks": ()}, {"executions": 0}])
def test_bad_experiment_options(bad):
    with pytest.raises(ValueError):
        ExperimentOptions(**bad)


def test_unknown_task_on_the_command_line_exits_2(tmp_path):
    r = CliRunner().invoke(app, ["experiment", "--tasks", "door,window", "-o", str(tmp_path / "r")])
    assert r.exit_code == 2 and "window" in r.output
    assert not (tmp_path / "r").exists()
