"""Benchmark: ``learn`` on five simulated demonstrations of 10 s each, per stage and in total.

What is measured
----------------
Five demonstrations of one task (the simulated door by default: one door, five seeds, each
demonstration scaled to 10 s, written as raw tracker files) go through
:func:`demo2robot.pipeline.learn` with the door's mesh and the PR2 gripper: correction of each
demonstration, grasp adaption on all of them, retargeting, and the per-segment GMM/GMR fit.
Times are wall clock, best of ``--repeat`` runs after one untimed warm-up (numba compiles or
loads its kernels on first use); reading the files counts as part of ``correct``. Target
(PASS/FAIL): at most 3 s in total.

Run
---
::

    python benchmarks/bench_learn.py
    python benchmarks/bench_learn.py --task drawer --repeat 5
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence

from machine import machine

from demo2robot.grasp import object_from_mesh
from demo2robot.pipeline import learn
from demo2robot.sim import TASKS, write_demonstrations
from demo2robot.sim.knowledge import given_mesh

TARGET_SECONDS = 3.0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="door", choices=list(TASKS))
    parser.add_argument("--demos", type=int, default=5)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    print("machine:", machine("numpy", "scipy", "gmr"))
    with tempfile.TemporaryDirectory() as tmp:
        geometry, folders = write_demonstrations(
            args.task, tmp, range(args.demos), duration=args.duration
        )
        mesh = given_mesh(geometry)
        learn(folders[:1] * 2, object_from_mesh(mesh), "pr2")  # warm-up
        best: dict[str, float] | None = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            model = object_from_mesh(mesh)
            t_mesh = time.perf_counter() - t0
            learned = learn(folders, model, "pr2")
            stages = {"mesh": t_mesh, **learned.seconds}
            stages["total"] = sum(stages.values())
            if best is None or stages["total"] < best["total"]:
                best = stages
    assert best is not None
    print(
        f"{args.demos} {args.task} demonstrations of {args.duration:.0f} s, "
        f"{len(mesh.faces)} mesh triangles, best of {args.repeat}:"
    )
    for name, seconds in best.items():
        print(f"  {name:<9} {seconds:7.3f} s")
    segments = ", ".join(
        f"{s.label} {s.duration:.2f} s ({len(s.priors)} Gaussians)" for s in learned.model.segments
    )
    print(f"  model: {segments}")
    verdict = "PASS" if best["total"] <= TARGET_SECONDS else "FAIL"
    print(f"\ntarget: [{verdict}] total {best['total']:.3f} s <= {TARGET_SECONDS:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
