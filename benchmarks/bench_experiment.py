"""Benchmark: the paper's experiments in MuJoCo (``demo2robot experiment``), timed per part.

What is measured
----------------
:func:`demo2robot.experiments.run_experiments` with its default options (five tasks, three
demonstrations each, ten executions per method, the sim-to-real gaps on, Table I, Fig. 7),
without the figures and the snapshots, so that the time is the science: simulating and
correcting the demonstrations, adapting the grasps, fitting the models and the physics. Wall
clock, one run, after an untimed warm-up (numba compiles or loads its kernels on first use).
Prints the time of each part of the work, the results' tables, and the target of issue 14
(PASS/FAIL): within 5 minutes on 2 cores.

Run
---
::

    python benchmarks/bench_experiment.py
    python benchmarks/bench_experiment.py --tasks door,slide --executions 2
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from machine import machine

from demo2robot.experiments import ExperimentOptions, report_markdown, run_experiments

TARGET_SECONDS = 300.0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default=",".join(ExperimentOptions().tasks))
    parser.add_argument("--executions", type=int, default=ExperimentOptions().executions)
    args = parser.parse_args(argv)
    options = ExperimentOptions(
        tasks=tuple(args.tasks.split(",")), executions=args.executions, snapshots=False
    )
    print("machine:", machine("numpy", "scipy", "mujoco"))
    warm = ExperimentOptions(tasks=("slide",), demonstrations=2, executions=1, snapshots=False)
    run_experiments(warm)
    parts: dict[str, float] = {}
    started: list[tuple[str, float]] = []  # the part under way and when it started

    def lap(what: str, _done: int) -> None:
        if what:
            now = time.perf_counter()
            if started:
                parts[started[0][0]] = now - started[0][1]
            started[:] = [(what, now)]

    t0 = time.perf_counter()
    results = run_experiments(options, progress=lap)
    total = time.perf_counter() - t0
    parts[started[0][0]] = time.perf_counter() - started[0][1]
    results["seconds"] = total
    print(report_markdown(results))
    print("time per part (the demonstrations of a task are simulated before its first part):")
    for what, seconds in parts.items():
        print(f"  {what:<28} {seconds:6.1f} s")
    verdict = "PASS" if total <= TARGET_SECONDS else "FAIL"
    print(f"target: [{verdict}] {total:.1f} s <= {TARGET_SECONDS:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
