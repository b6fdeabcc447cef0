"""The correction kernels compiled ahead of time: built into a cache once, imported without
numba afterwards, the same sums as numba's just-in-time kernels."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig

import numpy as np
import pytest

from demo2robot.correct import compiled, solver
from demo2robot.correct.solver import SolverOptions, solve

#: the C compiler Python was built with (numba.pycc links with it); where there is none, the
#: solver takes numba's just-in-time kernels (tested below) and the tests of the module skip
C_COMPILER = shutil.which((sysconfig.get_config_var("CC") or "cc").split()[0])
needs_compiler = pytest.mark.skipif(C_COMPILER is None, reason="no C compiler to build with")


def in_fresh_process(code, env):
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


LOAD = (
    "import json, sys\n"
    "from demo2robot.correct import compiled\n"
    "module = compiled.load()\n"
    "print(json.dumps([module.__file__, 'numba' in sys.modules]))\n"
)


@needs_compiler
def test_built_once_into_the_cache_then_imported_without_numba(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    path, _ = in_fresh_process(LOAD, env)  # builds: numba is imported for that
    assert os.path.dirname(path) == str(tmp_path / "demo2robot")
    # the build's temporary folder is gone, the module alone is left
    assert os.listdir(tmp_path / "demo2robot") == [os.path.basename(path)]
    again, numba_imported = in_fresh_process(LOAD, env)
    assert again == path and not numba_imported


def test_the_cache_key_follows_the_kernels_source(tmp_path, monkeypatch):
    key = compiled._key()
    assert compiled._key() == key
    for source in ("kernels.py", "arrays.py"):
        shutil.copy(compiled._HERE / source, tmp_path / source)
    monkeypatch.setattr(compiled, "_HERE", tmp_path)
    assert compiled._key() == key
    keys = {key}
    for source in ("kernels.py", "arrays.py"):
        with open(tmp_path / source, "a") as fh:
            fh.write("\n# changed\n")
        keys.add(compiled._key())
    assert len(keys) == 3


def test_a_failed_build_leaves_the_just_in_time_kernels(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled, "_loaded", {})

    def no_compiler(key, folder):
        raise OSError("no C compiler")

    monkeypatch.setattr(compiled, "_build", no_compiler)
    assert compiled.load() is None
    assert "could not be compiled ahead of time: no C compiler" in caplog.text
    assert solver.kernels_for("compiled", 3).__name__ == "demo2robot.correct.kernels"


def test_the_cli_says_the_build_at_its_default_verbosity(tmp_path, monkeypatch):
    """The build (5-15 s once) shows in a plain ``correct``'s output, not only under -v."""
    from click.testing import CliRunner

    from demo2robot.cli import app
    from demo2robot.example import example_folder

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setattr(solver, "COMPILED_FRAMES", 0)  # auto takes them for the example
    built = []

    def build(key, folder):
        built.append(key)
        raise OSError("no C compiler")  # a build's outcome is tested above

    monkeypatch.setattr(compiled, "_build", build)
    example = example_folder()
    args = ["correct", str(example / "hand.tum"), str(example / "object.tum")]
    r = CliRunner().invoke(app, [*args, "-o", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert built and "compiling the correction kernels" in r.stderr
    assert (tmp_path / "out" / "hand.tum").exists()  # corrected by the fallback


def test_no_writable_cache_leaves_the_just_in_time_kernels(tmp_path, monkeypatch, caplog):
    (tmp_path / "a file").write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "a file"))  # no folder can be made
    monkeypatch.setattr(compiled, "_loaded", {})
    assert compiled.load() is None
    assert "none of" in caplog.text and "is writable" in caplog.text


@needs_compiler
def test_the_compiled_kernels_let_go_of_the_interpreter_lock():
    """The solver's threads run them side by side: while one thread factors a long band, the
    interpreter goes on in another over most of the call (a kernel that held the lock let it
    run for one switch interval at most: 5 ms of a 30 ms call, measured)."""
    import threading
    import time

    module = compiled.load()
    band = np.full((400_000, 18), 0.01)
    band[:, 0] = 4.0
    window = []

    def factor():
        start = time.perf_counter()
        module.band_cholesky(band, 0.0, 0.0)
        window.extend([start, time.perf_counter()])

    worker = threading.Thread(target=factor)
    worker.start()
    stamps = []
    while worker.is_alive():
        stamps.append(time.perf_counter())
    worker.join()
    start, end = window
    inside = [t for t in stamps if start < t < end]
    ran = max(inside) - min(inside) if inside else 0.0
    assert band[-1, 0] > 0 and ran > 0.5 * (end - start), (ran, end - start)


@needs_compiler
@pytest.mark.parametrize("kernel", ["none", "huber"])
def test_the_compiled_kernels_give_the_sums_of_numbas(kernel):
    from test_solver import _long_problem

    from demo2robot.correct import RobustOptions, solve_robust

    problem = _long_problem(np.random.default_rng(5), n=300)
    states = []
    for kernels in ("compiled", "numba"):
        options = SolverOptions(kernels=kernels, threads=1)
        if kernel == "none":
            states.append(solve(problem, options)[0])
        else:
            states.append(solve_robust(problem, RobustOptions(kernel=kernel), options).state)
    for a, b in zip(states[0].__dict__.values(), states[1].__dict__.values(), strict=True):
        np.testing.assert_array_equal(a.rotation, b.rotation)
        np.testing.assert_array_equal(a.translation, b.translation)


def test_the_cache_is_beside_the_package_then_in_the_users_cache(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compiled.cache_dirs() == [compiled._HERE / "__pycache__", tmp_path / "demo2robot"]
    monkeypatch.delenv("XDG_CACHE_HOME")

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(compiled.Path, "home", staticmethod(no_home))
    assert compiled.cache_dirs() == [compiled._HERE / "__pycache__"]
