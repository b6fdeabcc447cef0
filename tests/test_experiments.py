"""One short experiment (`experiment --quick`) end to end: the report has the contract's keys."""

import json

from typer.testing import CliRunner

from demo2robot.cli import app


def test_quick_experiment_writes_the_report(tmp_path):
    out = tmp_path / "report"
    r = CliRunner().invoke(app, ["experiment", "--quick", "-o", str(out)])
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    for key in ("tasks", "adapted", "unadapted", "cross_grasp", "execution_error_mm", "seconds"):
        assert key in results
    for task in results["tasks"]:
        assert results["adapted"][task]["trials"] == 1
        assert set(results["cross_grasp"][task]) == {*results["tasks"], "average"}
        for method in ("corrected", "interpolated"):
            error = results["execution_error_mm"][task][method]
            assert 0 <= error["mean"] <= error["max"]
    assert "Table I" in (out / "README.md").read_text()
