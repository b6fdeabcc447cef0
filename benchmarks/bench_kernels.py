"""Benchmark: which of the correction solver's kernels a process should take, by length.

What is measured
----------------
The solver has three sets of kernels: numpy's and LAPACK's (:mod:`demo2robot.correct.arrays`),
ready once numpy and scipy's LAPACK module are loaded, and numba's (:mod:`demo2robot.correct.
kernels`), faster per iteration, either compiled ahead of time into an extension module
(:data:`demo2robot.compiled.CORRECTION`: built once per machine, then imported without numba)
or just in time (numba's cache, loaded in every new process); both release the interpreter lock
and run on the solver's threads. The two numba ones give the same sums,
numpy's differ from theirs by rounding. ``SolverOptions(kernels="auto")`` takes the compiled
ones from ``COMPILED_FRAMES`` frames on; this benchmark measures where that should be.

* **Start-up**: in ``--repeat`` fresh interpreters each, the wall time of loading each set
  (an untimed run first builds the compiled module or fills numba's cache), numpy and the
  module already imported, as in the solver's process: numba's import and ``compile_kernels()``;
  ``compiled.load(CORRECTION)`` (the cache key and the module's import); scipy's LAPACK module.
  Medians. Also the one-off build of the compiled module, in a fresh process into an empty
  cache.
* **Solves**: for each ``--sizes`` frame count, the problem of ``bench_correct.py`` solved as
  ``demo2robot correct`` does by default (``solve_robust`` with the Huber kernel), with each
  set of kernels in this process after a warm-up; the best of ``--repeat``.
* **The threshold**: the compiled kernels' first use on a machine waits for their build, so a
  chain should take them where they shorten a process by more than ``--worth`` (0.1 s: the
  build is repaid within about 70 such corrections). Target (PASS/FAIL): ``COMPILED_FRAMES``
  lies between the last size where numpy's total (start-up and solve) is not ``--worth`` above
  the compiled kernels' and the first size from which it is.

Run
---
::

    python benchmarks/bench_kernels.py                   # about a minute
    python benchmarks/bench_kernels.py --sizes 1000 2000 5000 --repeat 3
    python benchmarks/bench_kernels.py --check           # exit 1 if the target fails

Exit status 0 whatever the numbers unless ``--check`` is given (then 1 if the target fails).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence

from bench_correct import make_problem
from machine import machine

from demo2robot.correct import RobustOptions, solve_robust
from demo2robot.correct.solver import COMPILED_FRAMES, Kernels, SolverOptions

#: each probe imports numpy and its module before the clock starts, as the solver's process has
PROBES = {
    "numba, just in time (import + load)": (
        "import time\nimport numpy\nfrom demo2robot.correct.solver import compile_kernels\n"
        "t0 = time.perf_counter()\ncompile_kernels()\n"
        "print(time.perf_counter() - t0)"
    ),
    "numba, compiled ahead of time (import)": (
        "import time\nimport numpy\nfrom demo2robot import compiled\nt0 = time.perf_counter()\n"
        "assert compiled.load(compiled.CORRECTION) is not None\n"
        "print(time.perf_counter() - t0)"
    ),
    "LAPACK (scipy's module)": (
        "import time\nimport numpy\nfrom demo2robot.correct import arrays\n"
        "t0 = time.perf_counter()\n"
        "arrays._lapack()\n"
        "print(time.perf_counter() - t0)"
    ),
}
KERNELS: dict[Kernels, str] = {
    "numpy": "LAPACK (scipy's module)",
    "compiled": "numba, compiled ahead of time (import)",
    "numba": "numba, just in time (import + load)",
}


def build_seconds() -> float:
    """Wall time of building the compiled module into an empty cache, in a fresh process (the
    compiled kernels' start-up probe, which builds them there)."""
    with tempfile.TemporaryDirectory() as cache:
        done = subprocess.run(
            [sys.executable, "-c", PROBES[KERNELS["compiled"]]],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "NUMBA_CACHE_DIR": cache},
        )
    return float(done.stdout.strip().splitlines()[-1])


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
        "--sizes", type=int, nargs="+", default=[300, 1000, 2000, 5000, 10000, 30000], metavar="N"
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--worth", type=float, default=0.1, help="seconds (default 0.1)")
    parser.add_argument("--check", action="store_true", help="exit 1 if the target fails")
    args = parser.parse_args(argv)
    print("machine:", machine("numpy", "scipy", "numba"))
    print(f"the compiled module's build, once, into an empty cache: {build_seconds():.1f} s")
    print("start-up in a fresh process:")
    loads = start_up(args.repeat)
    warm = make_problem(300, 1).problem
    for kernels in KERNELS:
        solve_robust(warm, RobustOptions(), SolverOptions(kernels=kernels))
    print("\nsolves (solve_robust, Huber; best of the repeats) and totals with the start-up")
    print(
        f"{'frames':>7} {'numpy s':>9} {'compiled s':>11} {'numba s':>9}   {'numpy+load':>11} "
        f"{'compiled+load':>14} {'numba+load':>11}"
    )
    worth = {}
    for n in sorted(args.sizes):
        solves = {k: solve_seconds(n, k, args.repeat) for k in KERNELS}
        totals = {k: solves[k] + loads[KERNELS[k]] for k in KERNELS}
        saved = totals["numpy"] - totals["compiled"]
        worth[n] = saved > args.worth
        print(
            f"{n:>7} {solves['numpy']:>9.4f} {solves['compiled']:>11.4f} {solves['numba']:>9.4f}"
            f"   {totals['numpy']:>11.3f} {totals['compiled']:>14.3f} {totals['numba']:>11.3f}"
            f"  compiled saves {saved:.3f} s ({solves['numpy'] / solves['compiled']:.2f}x per"
            f" solve; numba just in time {totals['numba'] - totals['compiled']:+.3f} s)"
        )
    lo = max([n for n, w in worth.items() if not w], default=0)
    hi = min([n for n, w in worth.items() if w and n > lo], default=None)
    bracket = f"({lo}, {hi if hi is not None else 'beyond the sizes'}]"
    passed = COMPILED_FRAMES > lo and (hi is None or COMPILED_FRAMES <= hi)
    print("\ntargets")
    print(
        f"  [{'PASS' if passed else 'FAIL'}] COMPILED_FRAMES = {COMPILED_FRAMES} lies where the "
        f"compiled kernels start to save more than {args.worth} s a process: {bracket}"
    )
    return 1 if args.check and not passed else 0


if __name__ == "__main__":
    sys.exit(main())
