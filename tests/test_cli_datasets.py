"""``demo2robot import-dataset`` as a user runs it: a dataset copy in its documented layout
(HO-3D's, written by the importer's tests) into a batch root, added to by a second run;
bad input ends with one line, exit code 2 and nothing written."""

import json
import pickle

from click.testing import CliRunner
from test_dataset_ho3d import write_sequence

from demo2robot.cli import app
from demo2robot.io.tum import read_trajectory

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_two_runs_fill_one_root(tmp_path):
    first, second = tmp_path / "copy1", tmp_path / "copy2"
    write_sequence(first, "ABF10", seed=1, n=12)
    write_sequence(second, "MC1", seed=2, n=10)
    root = tmp_path / "root"
    r = invoke("import-dataset", "ho3d", first, "-o", root)
    assert r.exit_code == 0, r.output
    assert r.stdout.count("\n") == 1 and "1 demonstrations" in r.stdout
    r = invoke("import-dataset", "ho3d", second, "-o", root)
    assert r.exit_code == 0, r.output
    demos = sorted(p.parent.name for p in root.glob("*/*/source.json"))
    assert demos == ["ABF10_right", "MC1_right"]
    for folder in root.glob("*/*/"):
        source = json.loads((folder / "source.json").read_text())
        assert source["dataset"] == "ho3d" and source["hand"] == "right"
        assert len(read_trajectory(folder / "hand.tum")) == len(source["frames"])


def test_bad_input_exits_2_and_writes_nothing(tmp_path):
    copy = tmp_path / "copy"
    folder = write_sequence(copy, "ABF10", seed=1, n=6)["folder"]
    root = tmp_path / "root"
    for args, message in (
        (("hot4d", copy), "unknown dataset format 'hot4d'"),
        (("ho3d", tmp_path / "missing"), "no such file"),
    ):
        r = invoke("import-dataset", *args, "-o", root)
        assert r.exit_code == 2 and message in r.stderr, r.output
        assert r.stderr.count("\n") == 1 and not root.exists()
    # a sequence that gives MANO parameters and no 3D wrist joint needs the user's model
    for i in range(6):
        path = folder / "meta" / f"{i:04d}.pkl"
        record = pickle.loads(path.read_bytes())
        del record["handJoints3D"]
        path.write_bytes(pickle.dumps(record))
    r = invoke("import-dataset", "ho3d", copy, "-o", root)
    assert r.exit_code == 2 and "--mano-model FILE" in r.stderr, r.output
    assert r.stderr.count("\n") == 1 and not root.exists()
