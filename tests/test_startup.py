"""What a command imports: `correct` and `--help` leave out the libraries only other commands
need (issue 15's start-up), checked in a fresh interpreter."""

import json
import subprocess
import sys

from test_compiled import needs_compiler

#: the heavy libraries that the correction never needs; among them the parts of scipy that
#: demo2robot used to import (each brings scipy._lib._util, with numpy.f2py and numpy.testing:
#: a quarter of a second). The solver's first factor loads scipy.linalg's LAPACK module
#: without its package (demo2robot.correct.arrays._lapack)
HEAVY = (
    "scipy.linalg",
    "scipy.spatial",
    "scipy.optimize",
    "scipy.sparse",
    "scipy.special",
    "mujoco",
    "trimesh",
    "matplotlib",
    "rosbags",
    "gmr",
    "scipy.stats",
    "scipy.signal",
    "fcl",
    "mink",
)


def imported_by(code: str, watched: tuple[str, ...] = HEAVY) -> set[str]:
    """The modules of ``watched`` that a fresh interpreter has loaded after running ``code``."""
    listed = f"print(json.dumps([m for m in {watched!r} if m in sys.modules]))"
    probe = f"{code}\nimport json, sys\n{listed}"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    ).stdout
    return set(json.loads(out.strip().splitlines()[-1]))


def test_the_correction_imports_nothing_heavy():
    code = "from demo2robot.pipeline import correct_files, write_outputs"
    assert imported_by(code) == set()


def test_the_cli_imports_not_even_numpy_before_a_command_runs():
    watched = (*HEAVY, "numpy", "numba", "typer", "pydantic", "rich")
    assert imported_by("from demo2robot.cli import app", watched) == set()


def test_the_probe_sees_a_heavy_import():
    # the check can fail: learning a motion model does need gmr
    assert "gmr" in imported_by("import demo2robot.motion")


def test_the_solver_imports_scipy_linalg_where_its_lapack_module_does_not_load_alone():
    factor = (
        "import numpy as np\nfrom demo2robot.correct import arrays\n{}"
        "band = np.array([[4.0, 2.0], [3.0, 0.0]])\n"
        "assert arrays.band_cholesky(band) == 0 and abs(band[1, 0] - 2 ** 0.5) < 1e-15\n"
    )
    assert imported_by(factor.format(""), ("scipy.linalg",)) == set()
    unloadable = "arrays._flapack_alone = lambda: None\n"
    assert imported_by(factor.format(unloadable), ("scipy.linalg",)) == {"scipy.linalg"}


#: Python source after which the compiled kernels cannot be built: numba's just-in-time serve
UNBUILT = "from demo2robot import compiled\ncompiled.load = lambda kernels, build=True: None\n"


def run_correct(out, kernels="auto"):
    """Python source that runs ``demo2robot correct`` on the bundled example into ``out`` and
    fails unless it exits 0, with the solver's kernels: ``auto`` (numpy's, for this length),
    ``compiled`` (ahead of time, whatever the length) or ``numba`` (just in time: those the
    solver falls back to where the compiled ones cannot be built)."""
    from demo2robot.example import example_folder

    demo = example_folder()
    forced = {
        "auto": "",
        "compiled": "from demo2robot.correct import solver\nsolver.COMPILED_FRAMES = 0\n",
        "numba": f"{UNBUILT}from demo2robot.correct import solver\nsolver.COMPILED_FRAMES = 0\n",
    }[kernels]
    return (
        f"import sys\n{forced}from demo2robot.cli import main\n"
        f"sys.argv = ['demo2robot', 'correct', {str(demo / 'hand.tum')!r}, "
        f"{str(demo / 'object.tum')!r}, '-o', {str(out)!r}]\n"
        "try:\n    main()\nexcept SystemExit as stop:\n    assert not stop.code, stop.code\n"
    )


def test_a_whole_correct_command_imports_nothing_heavy(tmp_path):
    assert imported_by(run_correct(tmp_path / "out")) == set()
    assert (tmp_path / "out").is_dir()


@needs_compiler
def test_no_correction_imports_numba_once_its_kernels_are_compiled(tmp_path):
    """The bundled example (a few hundred stamps) is corrected by the numpy kernels, a long
    demonstration by the compiled ones; neither imports numba (a second of start-up) once they
    are built. The probe sees numba where the just-in-time kernels serve."""
    watched = ("numba", "llvmlite")
    assert imported_by(run_correct(tmp_path / "numpy"), watched) == set()
    imported_by(run_correct(tmp_path / "build", "compiled"), watched)  # builds them if need be
    assert imported_by(run_correct(tmp_path / "compiled", "compiled"), watched) == set()
    assert "numba" in imported_by(run_correct(tmp_path / "numba", "numba"), watched)


#: Python source that evaluates grasp adaption's objective at a few hundred poses about a box
EVALUATE_GRASPS = (
    "import numpy as np, trimesh\n"
    "from scipy.spatial.transform import Rotation\n"
    "from demo2robot.grasp import GraspOptions, evaluate, load_gripper, object_from_mesh\n"
    "from demo2robot.se3 import SE3\n"
    "box = object_from_mesh(trimesh.creation.box([0.2, 0.06, 0.25]))\n"
    "p = np.random.default_rng(0).uniform(-0.1, 0.1, (300, 3))\n"
    "q = Rotation.random(300, random_state=0).as_quat()\n"
    "ev = evaluate(p, q, box, load_gripper('pr2'), SE3.from_pos_quat(p, q), GraspOptions())\n"
    "assert ev.in_gripper.any()\n"
)


@needs_compiler
def test_no_grasp_evaluation_imports_numba_once_its_kernels_are_compiled():
    """The grasp search's kernels are compiled ahead of time too: once built, evaluating the
    objective imports no numba. The probe sees numba where the just-in-time kernels serve."""
    watched = ("numba", "llvmlite")
    imported_by(EVALUATE_GRASPS, watched)  # builds them if need be
    assert imported_by(EVALUATE_GRASPS, watched) == set()
    assert "numba" in imported_by(UNBUILT + EVALUATE_GRASPS, watched)


def numba_cache_counts(out):
    """(cache hits, cache misses) of demo2robot's numba kernels in a fresh process that runs
    ``demo2robot correct`` on the bundled example with numba's kernels; a miss is a
    compilation."""
    count = (
        "import json\n"
        "from numba.core.registry import CPUDispatcher\n"
        "hits = misses = 0\n"
        "for module in [m for n, m in list(sys.modules.items()) if n.startswith('demo2robot')]:\n"
        "    for kernel in vars(module).values():\n"
        "        if isinstance(kernel, CPUDispatcher):\n"
        "            hits += sum(kernel.stats.cache_hits.values())\n"
        "            misses += sum(kernel.stats.cache_misses.values())\n"
        "print(json.dumps([hits, misses]))"
    )
    stdout = subprocess.run(
        [sys.executable, "-c", run_correct(out, "numba") + count],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return tuple(json.loads(stdout.strip().splitlines()[-1]))


def test_a_second_process_loads_the_numba_kernels_without_compiling(tmp_path):
    numba_cache_counts(tmp_path / "first")  # compiles what the cache lacks, and stores it
    hits, misses = numba_cache_counts(tmp_path / "second")
    assert hits > 0 and misses == 0
