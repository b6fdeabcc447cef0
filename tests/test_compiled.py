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

from demo2robot import compiled
from demo2robot.correct import solver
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
    "from demo2robot import compiled\n"
    "module = compiled.load(compiled.CORRECTION)\n"
    "print(json.dumps([module.__file__, 'numba' in sys.modules]))\n"
)


@needs_compiler
def test_built_once_into_the_cache_then_imported_without_numba(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    path, _ = in_fresh_process(LOAD, env)  # builds: numba is imported for that
    assert os.path.dirname(path) == str(tmp_path / "demo2robot")
    # the build's temporary folder is gone, the module alone is left (and the builders' lock)
    left = os.listdir(tmp_path / "demo2robot")
    assert [f for f in left if not f.endswith(".lock")] == [os.path.basename(path)]
    again, numba_imported = in_fresh_process(LOAD, env)
    assert again == path and not numba_imported


@needs_compiler
@pytest.mark.skipif(sys.platform == "win32", reason="no build lock without flock")
def test_processes_that_need_a_module_at_once_build_it_once(tmp_path):
    """A cluster's first units start together: one builds the module, the other waits for it
    and imports it (each building it would cost each the whole build)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    code = (
        "import json, logging\nlogging.basicConfig(level=logging.INFO)\n"
        "from demo2robot import compiled\n"
        "print(json.dumps(compiled.load(compiled.GRASP).__file__))\n"
    )
    started = [
        subprocess.Popen(
            [sys.executable, "-c", code],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    ended = [process.communicate() for process in started]
    assert [process.returncode for process in started] == [0, 0], ended
    assert len({json.loads(out.strip().splitlines()[-1]) for out, _ in ended}) == 1
    said = "".join(err for _, err in ended)
    assert said.count("compiling the grasp kernels") == 1, said
    assert "waiting for another process to compile the grasp kernels" in said, said


@pytest.mark.parametrize("kernels", [compiled.CORRECTION, compiled.GRASP], ids=lambda k: k.name)
def test_the_cache_key_follows_the_kernels_source(kernels, tmp_path, monkeypatch):
    key = compiled._key(kernels)
    assert compiled._key(kernels) == key
    for source in kernels.sources:
        (tmp_path / source).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(compiled._ROOT / source, tmp_path / source)
    monkeypatch.setattr(compiled, "_ROOT", tmp_path)
    assert compiled._key(kernels) == key
    keys = {key}
    for source in kernels.sources:
        with open(tmp_path / source, "a") as fh:
            fh.write("\n# changed\n")
        keys.add(compiled._key(kernels))
    assert len(keys) == 1 + len(kernels.sources)


def test_each_set_has_its_own_module():
    keys = {compiled._key(k) for k in (compiled.CORRECTION, compiled.GRASP)}
    names = {compiled._file_name(k, "0") for k in (compiled.CORRECTION, compiled.GRASP)}
    assert len(keys) == len(names) == 2


def test_a_failed_build_leaves_the_just_in_time_kernels(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled, "_loaded", {})

    def no_compiler(kernels, key, folder):
        raise OSError("no C compiler")

    monkeypatch.setattr(compiled, "_build", no_compiler)
    assert compiled.load(compiled.CORRECTION) is None
    assert "could not be compiled ahead of time: no C compiler" in caplog.text
    assert solver.kernels_for("compiled", 3).__name__ == "demo2robot.correct.kernels"


def test_the_cli_says_the_build_at_its_default_verbosity(tmp_path, monkeypatch):
    """The build (10-20 s once) shows in a plain ``correct``'s output, not only under -v."""
    from click.testing import CliRunner

    from demo2robot.cli import app
    from demo2robot.example import example_folder

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setattr(solver, "COMPILED_FRAMES", 0)  # auto takes them for the example
    built = []

    def build(kernels, key, folder):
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
    assert compiled.load(compiled.CORRECTION) is None
    assert "none of" in caplog.text and "is writable" in caplog.text


def _long_factor():
    """A call of the correction's compiled banded factor that takes tens of milliseconds."""
    module = compiled.load(compiled.CORRECTION)
    band = np.full((400_000, 18), 0.01)
    band[:, 0] = 4.0

    def factor():
        module.band_cholesky(band, 0.0, 0.0)
        assert band[-1, 0] > 0

    return factor


def _long_grasp_batch():
    """A call of the grasp's compiled pose terms that takes tens of milliseconds, with the
    arguments ``evaluate`` gives it for 20 000 poses."""
    from types import SimpleNamespace

    from demo2robot import threads
    from demo2robot.grasp import evaluate, quality

    module = compiled.load(compiled.GRASP)
    calls = []
    recorder = SimpleNamespace(pose_terms=lambda *args: calls.append(args))
    with pytest.MonkeyPatch.context() as patch, threads.limited(1):
        patch.setattr(quality, "pose_kernels", lambda: recorder)
        evaluate(*_grasp_batch(n=20_000))
    ((*args, lo, hi),) = calls

    def terms():
        module.pose_terms(*args, lo, hi)
        assert hi == 20_000 and np.isfinite(args[-1][:, 0]).all()

    return terms


@needs_compiler
@pytest.mark.parametrize("make", [_long_factor, _long_grasp_batch], ids=["correction", "grasp"])
def test_the_compiled_kernels_let_go_of_the_interpreter_lock(make):
    """Their callers run them on threads side by side: while one thread runs a long call, the
    interpreter goes on in another over most of the call (a kernel that held the lock let it
    run for one switch interval at most: 5 ms of a 30 ms call, measured)."""
    import threading
    import time

    call = make()
    window = []

    def run():
        start = time.perf_counter()
        call()
        window.extend([start, time.perf_counter()])

    worker = threading.Thread(target=run)
    worker.start()
    stamps = []
    while worker.is_alive():
        stamps.append(time.perf_counter())
    worker.join()
    start, end = window
    inside = [t for t in stamps if start < t < end]
    ran = max(inside) - min(inside) if inside else 0.0
    assert ran > 0.5 * (end - start), (ran, end - start)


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
    assert compiled.cache_dirs() == [compiled._ROOT / "__pycache__", tmp_path / "demo2robot"]
    monkeypatch.delenv("XDG_CACHE_HOME")

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(compiled.Path, "home", staticmethod(no_home))
    assert compiled.cache_dirs() == [compiled._ROOT / "__pycache__"]


def _grasp_batch(n=400, seed=3):
    """``evaluate``'s arguments for ``n`` poses scattered about a 20 x 6 x 25 cm box, many of
    them holding it, some in it, some clear of it."""
    import trimesh
    from scipy.spatial.transform import Rotation

    from demo2robot.grasp import GraspOptions, load_gripper, object_from_mesh
    from demo2robot.se3 import SE3

    rng = np.random.default_rng(seed)
    model = object_from_mesh(trimesh.creation.box([0.20, 0.06, 0.25]))
    position = rng.uniform(-0.15, 0.15, size=(n, 3))
    quat = Rotation.random(n, random_state=seed).as_quat()
    demonstrated = SE3.from_pos_quat(position[:5], quat[:5])
    return position, quat, model, load_gripper("pr2"), demonstrated, GraspOptions()


def _evaluation_arrays(evaluation):
    return {k: np.asarray(v) for k, v in evaluation.__dict__.items()}


@needs_compiler
def test_the_compiled_grasp_kernels_give_the_terms_of_numbas(monkeypatch):
    from demo2robot.grasp import evaluate, kernels, quality

    batch = _grasp_batch()
    found = []
    for module in (compiled.load(compiled.GRASP), kernels):
        monkeypatch.setattr(quality, "pose_kernels", lambda module=module: module)
        found.append(_evaluation_arrays(evaluate(*batch)))
    assert found[0]["in_gripper"].any() and not found[0]["in_gripper"].all()  # both kinds
    for name, value in found[0].items():
        np.testing.assert_array_equal(value, found[1][name], err_msg=name)


def test_a_batch_on_threads_gives_the_terms_of_one_thread(monkeypatch):
    """The poses are cut into parts on threads: every pose's terms are those one thread gives
    (a part left out or computed twice shows: the rows start uninitialised)."""
    from demo2robot import threads
    from demo2robot.grasp import evaluate

    batch = _grasp_batch(n=203)
    with threads.limited(1):
        alone = _evaluation_arrays(evaluate(*batch))
    monkeypatch.setattr(threads, "available", lambda: 5)  # more parts than this machine's CPUs
    shared = _evaluation_arrays(evaluate(*batch))
    for name, value in alone.items():
        np.testing.assert_array_equal(value, shared[name], err_msg=name)


def test_threads_are_limited_inside_and_restored_after():
    from demo2robot import threads

    everything = threads.available()
    with threads.limited(3):
        assert threads.available() == min(3, everything)
        with threads.limited(1):
            assert threads.available() == 1
        with threads.limited(1000):  # an inner limit never raises the outer one
            assert threads.available() == min(3, everything)
    assert threads.available() == everything == threads.usable_cpus()
    with pytest.raises(ValueError, match="at least 1"), threads.limited(0):
        pass
