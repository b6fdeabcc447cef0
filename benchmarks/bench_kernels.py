"""Benchmark: which of the correction solver's kernels a process should take, by length.

What is measured
----------------
The solver has two sets of kernels with the same answers (to rounding): numpy's and LAPACK's
(:mod:`demo2robot.correct.arrays`), ready as soon as numpy and scipy.linalg are imported, and
numba's compiled ones (:mod:`demo2robot.correct.kernels`), faster per iteration but loaded
from numba's cache at a cost in every new process (numba's import and its first dispatch).
``SolverOptions(kernels="auto")`` takes the compiled ones from ``JIT_FRAMES`` frames on; this
benchmark measures where that should be.

* **Start-up**: in ``--repeat`` fresh interpreters each, the wall time of
  ``compile_kernels()`` (numba's import, its dispatcher, the kernels from its cache; an
  untimed run first fills the cache) and, for the other side, of importing
  ``scipy.linalg`` (LAPACK, which the numpy kernels import on their first factor). Medians.
* **Solves**: for each ``--sizes`` frame count, the problem of ``bench_correct.py`` solved as
  ``demo2robot correct`` does by default (``solve_robust`` with the Huber kernel), with each
  set of kernels in this process after a warm-up; the best of ``--repeat``.
* **Break-even**: a set of kernels costs its start-up plus its solve; numba's pays from the
  first size where its total is below numpy's. Target (PASS/FAIL): the solver's
  ``JIT_FRAMES`` lies between the last size where numpy's total is lower and the first size
  from which numba's is (the bracket the measured sizes give).

Run
---
::

    python benchmarks/bench_kernels.py                   # about a minute
    python benchmarks/bench_kernels.py --sizes 1000 5000 20000 --repeat 3
    python benchmarks/bench_kernels.py --check           # exit 1 if the target fails

Exit status 0 whatever the numbers unless ``--check`` is given (then 1 if the target fails).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence

from bench_correct import make_problem
from machine import machine

from demo2robot.correct import RobustOptions, solve_robust
from demo2robot.correct.solver import JIT_FRAMES, Kernels, SolverOptions, compile_kernels

PROBES = {
    "numba kernels (import + load)": (
        "import time; t0 = time.perf_counter()\n"
        "from demo2robot.correct.solver import compile_kernels; compile_kernels()\n"
        "print(time.perf_counter() - t0)"
    ),
    "scipy.linalg (LAPACK)": (
        "import numpy, time; t0 = time.perf_counter()\n"
        "import scipy.linalg\n"
        "print(time.perf_counter() - t0)"
    ),
}


def start_up(repeat: int) -> dict[str, float]:
    """Median seconds of each probe in fresh interpreters (after one untimed run)."""
    out = {}
    for name, code in PROBES.items():
        runs = []
        for i in range(repeat + 1):
            done = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, check=True
            )
            if i:
                runs.append(float(done.stdout.strip().splitlines()[-1]))
        out[name] = statistics.median(runs)
        print(f"  {name}: median {out[name]:.3f} s ({' '.join(f'{t:.2f}' for t in runs)})")
    return out


def solve_seconds(n: int, kernels: Kernels, repeat: int) -> float:
    """Best wall time of ``solve_robust`` (Huber) on the ``n``-frame problem."""
    problem = make_problem(n, 0).problem
    options = SolverOptions(kernels=kernels)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        solve_robust(problem, RobustOptions(), options)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=[500, 2000, 5000, 10000, 14000, 20000], metavar="N"
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--check", action="store_true", help="exit 1 if the target fails")
    args = parser.parse_args(argv)
    print("machine:", machine("numpy", "scipy", "numba"))
    print("start-up in a fresh process:")
    loads = start_up(args.repeat)
    numba_load = loads["numba kernels (import + load)"]
    numpy_load = loads["scipy.linalg (LAPACK)"]
    compile_kernels()
    solve_robust(make_problem(300, 1).problem, RobustOptions(), SolverOptions(kernels="numpy"))
    print("\nsolves (solve_robust, Huber; best of the repeats) and totals with the start-up")
    print(f"{'frames':>7} {'numpy s':>9} {'numba s':>9} {'numpy+load':>11} {'numba+load':>11}")
    cheaper = {}
    for n in sorted(args.sizes):
        t_numpy = solve_seconds(n, "numpy", args.repeat)
        t_numba = solve_seconds(n, "numba", args.repeat)
        total_numpy, total_numba = t_numpy + numpy_load, t_numba + numba_load
        cheaper[n] = "numba" if total_numba < total_numpy else "numpy"
        print(
            f"{n:>7} {t_numpy:>9.4f} {t_numba:>9.4f} {total_numpy:>11.3f} {total_numba:>11.3f}"
            f"  {cheaper[n]} cheaper ({t_numpy / t_numba:.2f}x per solve)"
        )
    numpy_sizes = [n for n, c in cheaper.items() if c == "numpy"]
    numba_sizes = [n for n, c in cheaper.items() if c == "numba"]
    lo = max(numpy_sizes, default=0)
    hi = min([n for n in numba_sizes if n > lo], default=None)
    bracket = f"({lo}, {hi if hi is not None else 'beyond the sizes'}]"
    passed = JIT_FRAMES > lo and (hi is None or JIT_FRAMES <= hi)
    print("\ntargets")
    print(
        f"  [{'PASS' if passed else 'FAIL'}] JIT_FRAMES = {JIT_FRAMES} lies in the measured "
        f"break-even bracket {bracket}"
    )
    return 1 if args.check and not passed else 0


if __name__ == "__main__":
    sys.exit(main())
