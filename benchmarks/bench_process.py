"""Benchmark: the whole processes a user waits for, from the command line.

What is measured
----------------
Every figure is the wall clock of a whole process (interpreter start, imports, reading,
work, writing), started as a subprocess the way a user types it. ``demo2robot`` is the
console script of this interpreter's environment (no shell or pyenv shim in between).

* **The race.** A long demonstration (``--frames``, about 10 000 merged stamps: two ~30 Hz
  tracker streams on their own jittered clocks, noise, marker wobble, quaternion sign flips,
  one random occlusion gap per stream and cycle) is written as raw ``hand.tum`` /
  ``object.tum``. Its truth is ``bench_correct``'s: one reach/manipulate/retreat cycle per
  ~1000 frames (16.7 s); :func:`demo2robot.sim.tracker.observe` samples it as the trackers
  would. Then ``demo2robot correct HAND OBJECT -o OUT`` (its defaults: Huber kernel and
  outlier screening) and ``python benchmarks/gtsam_correct.py HAND OBJECT -o OUT`` (the
  paper's plain correction in GTSAM, a Gauss–Newton loop over its C++ factors and a Python
  ``CustomFactor``) run alternately, ``--repeat`` times each after one untimed run of each.
  Target: demo2robot's median at most 1/4 of GTSAM's (stretch: 1/6).

  Before any timing, both must have built the same graph: ``demo2robot correct --kernel none``
  (plain least squares, like the script) and the script must report the same initial cost
  (1e-9 relative) and write the same stamps, with positions within 1e-6 m and rotations
  within 1e-5 rad (1 µm at the 0.1 m per radian the smoothness edges weigh rotation with);
  otherwise the benchmark stops with exit status 3.
* ``demo2robot --help``: median of ``--repeat``; target 0.3 s.
* **The imports** of ``correct``: ``python -X importtime -m demo2robot correct`` on the same
  demonstration; the sum of the cumulative times of the top-level imports (everything the
  process imported, the interpreter's own start-up and the imports made lazily while it
  runs included), the median of ``--repeat`` runs; target 0.5 s. Also that run's eight
  largest top-level imports and its wall time.
* **Peak memory**: ``ru_maxrss`` (``os.wait4``) of ``demo2robot correct`` on a demonstration
  ten times as long (``10 * --frames`` stamps, written the same way); target 1 GiB. Skipped
  with ``--skip-memory``.
* ``demo2robot learn`` on five 10 s door demonstrations (as ``bench_learn.py`` makes them,
  the mesh written as an STL file): median of 3 after an untimed run; target 5 s. For
  comparison (no target) also with ``OPENBLAS_NUM_THREADS=1``: OpenBLAS's thread pool can
  slow gmr's many small triangular solves many times over on a busy 2-core machine.

The machine line and the load average come first (the machine is shared: the timings are
only as good as its quiet). The processes run with ``PYTHONDONTWRITEBYTECODE`` unset, whatever
this process has: a user's Python keeps the compiled modules of an editable install in
``__pycache__`` after its first run, and a sandbox that sets the variable would have every run
compile demo2robot's own modules from source again (the untimed first runs write them).

Run
---
::

    pip install -e '.[bench]'                  # gtsam, for the race
    python benchmarks/bench_process.py         # a few minutes
    python benchmarks/bench_process.py --skip-memory --repeat 3
    python benchmarks/bench_process.py --check # exit 1 if a target fails

Exit status 0 whatever the numbers unless ``--check`` is given (then 1 if a target fails);
2 if gtsam is not installed or a command fails; 3 if the two programs disagree on the graph.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bench_correct import _ground_truth
from machine import machine
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot.io import write_tum
from demo2robot.se3 import interpolate
from demo2robot.sim import TrackerOptions, write_demonstrations
from demo2robot.sim.knowledge import given_mesh
from demo2robot.sim.tracker import Generators, observe

GTSAM_SCRIPT = Path(__file__).with_name("gtsam_correct.py")

TRUTH_HZ = 120.0
FRAMES_PER_CYCLE = 1000  # merged stamps per reach/manipulate/retreat cycle
MEMORY_FACTOR = 10

TARGET_RACE = 1.0 / 4.0
STRETCH_RACE = 1.0 / 6.0
TARGET_HELP_S = 0.3
TARGET_IMPORTS_S = 0.5
TARGET_RSS_KIB = 1024 * 1024
TARGET_LEARN_S = 5.0
LEARN_REPEAT = 3
SINGLE_THREADED = {"OPENBLAS_NUM_THREADS": "1"}

SAME_COST = 1e-9  # relative
SAME_POSITION_M = 1e-6
SAME_ROTATION_RAD = 1e-5


class CommandFailed(Exception):
    """A command of the benchmark exited with a non-zero status."""


# --------------------------------------------------------------------------------------------
# processes
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Process:
    """A finished child process: wall time, peak resident memory and its output."""

    seconds: float
    max_rss_kib: int
    stdout: str
    stderr: str


def run(command: Sequence[str | Path], env: Mapping[str, str] | None = None) -> Process:
    """Run ``command`` to its end; wall clock and ``ru_maxrss`` (KiB on Linux) of the child.
    ``env`` is added to this process's environment (less ``PYTHONDONTWRITEBYTECODE``: see
    the module docstring).

    Raises
    ------
    CommandFailed
        If it exits with a non-zero status.
    """
    argv = [str(a) for a in command]
    environ = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        child = subprocess.Popen(argv, stdout=out, stderr=err, env={**environ, **(env or {})})
        _, status, usage = os.wait4(child.pid, 0)
        seconds = time.perf_counter() - t0
        child.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(), err.read().decode()
    if child.returncode != 0:
        tail = "\n".join(stderr.strip().splitlines()[-5:])
        raise CommandFailed(f"{' '.join(argv)} exited with {child.returncode}:\n{tail}")
    return Process(seconds, usage.ru_maxrss, stdout, stderr)


def demo2robot_command() -> list[str | Path]:
    """The ``demo2robot`` console script of this environment (``python -m`` if missing)."""
    script = Path(sysconfig.get_path("scripts")) / "demo2robot"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "demo2robot"]


def median_seconds(runs: Sequence[Process]) -> float:
    return statistics.median(r.seconds for r in runs)


def times(runs: Sequence[Process]) -> str:
    return " ".join(f"{r.seconds:.2f}" for r in runs)


# --------------------------------------------------------------------------------------------
# the long demonstration
# --------------------------------------------------------------------------------------------
def write_long_demonstration(folder: Path, frames: int, seed: int = 0) -> int:
    """Raw ``hand.tum`` and ``object.tum`` of about ``frames`` merged stamps (see the module
    docstring); returns the number of merged stamps inside the common span."""
    opts = TrackerOptions()
    cycles = max(1, round(frames / FRAMES_PER_CYCLE))
    mean_gap = 0.5 * (opts.min_gap_s + opts.max_gap_s)
    # two streams at rate_hz; each cycle's two gaps take about one mean gap of merged stamps
    duration = frames / (2.0 * opts.rate_hz) + cycles * mean_gap
    n_truth = int(duration * TRUTH_HZ) + 1
    hand, obj, _, _ = _ground_truth(n_truth, cycles, np.random.default_rng([seed, frames]))
    t = np.arange(n_truth) / TRUTH_HZ
    seen = observe(
        lambda tau: interpolate(t, hand, tau),
        lambda tau: interpolate(t, obj, tau),
        float(t[-1]),
        TrackerOptions(random_gaps=cycles),
        Generators(*np.random.default_rng([seed, frames, 1]).spawn(len(Generators._fields))),
    )
    folder.mkdir(parents=True, exist_ok=True)
    write_tum(folder / "hand.tum", seen.hand)
    write_tum(folder / "object.tum", seen.object)
    th, to = seen.hand.timestamps, seen.object.timestamps
    stamps = np.union1d(th, to)
    lo, hi = max(th[0], to[0]), min(th[-1], to[-1])
    return int(np.count_nonzero((stamps >= lo) & (stamps <= hi)))


# --------------------------------------------------------------------------------------------
# the same graph?
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Agreement:
    """How far two corrections of the same demonstration differ."""

    same_stamps: bool
    position_m: dict[str, float]
    rotation_rad: dict[str, float]
    costs: tuple[tuple[float, float], tuple[float, float]]  # (initial, final) d2r, GTSAM

    @property
    def initial_cost_difference(self) -> float:
        (c_d2r, _), (c_gtsam, _) = self.costs
        return abs(c_d2r - c_gtsam) / abs(c_gtsam)

    @property
    def agrees(self) -> bool:
        return (
            self.same_stamps
            and self.initial_cost_difference <= SAME_COST
            and max(self.position_m.values()) <= SAME_POSITION_M
            and max(self.rotation_rad.values()) <= SAME_ROTATION_RAD
        )


def _read_tum(path: Path) -> NDArray[np.float64]:
    return np.loadtxt(path, comments="#", ndmin=2)


def compare(d2r_out: Path, gtsam_out: Path, gtsam_stdout: str) -> Agreement:
    """Compare ``hand.tum``/``object.tum`` of both outputs and their costs."""
    same = True
    position: dict[str, float] = {}
    rotation: dict[str, float] = {}
    for name in ("hand", "object"):
        a, b = _read_tum(d2r_out / f"{name}.tum"), _read_tum(gtsam_out / f"{name}.tum")
        if a.shape != b.shape or not np.array_equal(a[:, 0], b[:, 0]):
            same = False
            position[name] = rotation[name] = float("inf")
            continue
        position[name] = float(np.abs(a[:, 1:4] - b[:, 1:4]).max())
        relative = Rotation.from_quat(a[:, 4:]).inv() * Rotation.from_quat(b[:, 4:])
        rotation[name] = float(relative.magnitude().max())
    solver = json.loads((d2r_out / "grasp.json").read_text())["solver"]
    found = re.search(r"cost (\S+) -> (\S+);", gtsam_stdout)
    if found is None:
        raise CommandFailed(f"no cost in the output of {GTSAM_SCRIPT.name}: {gtsam_stdout!r}")
    gtsam_costs = (float(found.group(1)), float(found.group(2)))
    return Agreement(
        same,
        position,
        rotation,
        ((float(solver["initial_cost"]), float(solver["final_cost"])), gtsam_costs),
    )


# --------------------------------------------------------------------------------------------
# the figures
# --------------------------------------------------------------------------------------------
class Verdicts:
    """PASS/FAIL lines, printed as they come and once more at the end."""

    def __init__(self) -> None:
        self.lines: list[tuple[bool, str]] = []

    def __call__(self, passed: bool, text: str) -> None:
        self.lines.append((passed, text))
        print(f"  [{'PASS' if passed else 'FAIL'}] {text}", flush=True)

    @property
    def ok(self) -> bool:
        return all(p for p, _ in self.lines)


def race(demo: Path, work: Path, repeat: int, verdict: Verdicts) -> None:
    d2r = demo2robot_command()
    hand, obj = demo / "hand.tum", demo / "object.tum"
    gtsam_cmd: list[str | Path] = [sys.executable, GTSAM_SCRIPT, hand, obj, "-o", work / "gtsam"]
    d2r_cmd: list[str | Path] = [*d2r, "correct", hand, obj, "-o", work / "demo2robot"]

    print("\nthe race: checking that both build the same graph ...", flush=True)
    plain = run([*d2r, "correct", hand, obj, "-o", work / "plain", "--kernel", "none"])
    reference = run(gtsam_cmd)
    print(f"  demo2robot --kernel none: {plain.stdout.strip()}")
    print(f"  gtsam_correct.py:         {reference.stdout.strip()}")
    agreement = compare(work / "plain", work / "gtsam", reference.stdout)
    (c0, c1), (g0, g1) = agreement.costs
    print(
        f"  initial cost: demo2robot {c0:.12g}, GTSAM {g0:.12g} "
        f"(relative difference {agreement.initial_cost_difference:.1e}, at most {SAME_COST:g})"
    )
    print(
        f"  final cost:   demo2robot {c1:.12g}, GTSAM {g1:.12g} "
        f"(relative difference {abs(c1 - g1) / abs(g1):.1e})"
    )
    print(f"  same stamps: {agreement.same_stamps}")
    for name in ("hand", "object"):
        print(
            f"  {name:<6} largest difference: position {agreement.position_m[name]:.2e} m "
            f"(at most {SAME_POSITION_M:g}), rotation {agreement.rotation_rad[name]:.2e} rad "
            f"(at most {SAME_ROTATION_RAD:g})"
        )
    if not agreement.agrees:
        print(
            "ERROR: demo2robot correct --kernel none and gtsam_correct.py disagree on the "
            "graph (stamps, initial cost or optimum); the race would be meaningless",
            file=sys.stderr,
        )
        raise SystemExit(3)

    print(f"the race: untimed runs, then {repeat} alternating runs each ...", flush=True)
    run(d2r_cmd)
    d2r_runs: list[Process] = []
    gtsam_runs: list[Process] = []
    for _ in range(repeat):
        d2r_runs.append(run(d2r_cmd))
        gtsam_runs.append(run(gtsam_cmd))
    print(f"  demo2robot correct (Huber, screening): {d2r_runs[-1].stdout.strip()}")
    print(f"  demo2robot correct: median {median_seconds(d2r_runs):.3f} s ({times(d2r_runs)})")
    print(f"  gtsam_correct.py:   median {median_seconds(gtsam_runs):.3f} s ({times(gtsam_runs)})")
    ratio = median_seconds(d2r_runs) / median_seconds(gtsam_runs)
    print(f"  demo2robot / GTSAM = {ratio:.3f} (GTSAM / demo2robot = {1 / ratio:.2f}x)")
    verdict(ratio <= TARGET_RACE, f"race: demo2robot/GTSAM {ratio:.3f} <= 1/4")
    verdict(ratio <= STRETCH_RACE, f"race (stretch): demo2robot/GTSAM {ratio:.3f} <= 1/6")


def help_time(repeat: int, verdict: Verdicts) -> None:
    command: list[str | Path] = [*demo2robot_command(), "--help"]
    run(command)
    runs = [run(command) for _ in range(repeat)]
    seconds = median_seconds(runs)
    print(f"\ndemo2robot --help: median {seconds:.3f} s ({times(runs)})")
    verdict(seconds <= TARGET_HELP_S, f"--help {seconds:.3f} s <= {TARGET_HELP_S:g} s")


_IMPORT_LINE = re.compile(r"^import time:\s+(\d+) \|\s+(\d+) \| ( *)(\S.*)$")


def top_level_imports(stderr: str) -> list[tuple[str, float]]:
    """``(module, cumulative seconds)`` of each top-level import in ``-X importtime`` output."""
    out = []
    for line in stderr.splitlines():
        found = _IMPORT_LINE.match(line)
        if found is not None and not found.group(3):
            out.append((found.group(4), int(found.group(2)) * 1e-6))
    return out


def import_time(demo: Path, work: Path, repeat: int, verdict: Verdicts) -> None:
    command: list[str | Path] = [sys.executable, "-X", "importtime", "-m", "demo2robot", "correct"]
    command += [demo / "hand.tum", demo / "object.tum", "-o", work / "imports"]
    runs = []
    for _ in range(repeat):
        process = run(command)
        imports = top_level_imports(process.stderr)
        runs.append((sum(s for _, s in imports), process, imports))
    runs.sort(key=lambda r: r[0])
    total, process, imports = runs[len(runs) // 2]
    print(
        f"\nimports of `python -X importtime -m demo2robot correct` (the median of {repeat} "
        f"runs: {' '.join(f'{r[0]:.2f}' for r in runs)} s): {len(imports)} top-level, "
        f"{total:.3f} s in all; that process took {process.seconds:.3f} s"
    )
    for name, seconds in sorted(imports, key=lambda x: -x[1])[:8]:
        print(f"  {seconds:7.3f} s  {name}")
    verdict(total <= TARGET_IMPORTS_S, f"imports {total:.3f} s <= {TARGET_IMPORTS_S:g} s")


def peak_memory(frames: int, work: Path, verdict: Verdicts) -> None:
    demo = work / "long"
    print(f"\npeak memory: writing a demonstration of ~{frames} stamps ...", flush=True)
    stamps = write_long_demonstration(demo, frames, seed=1)
    command: list[str | Path] = [*demo2robot_command(), "correct", demo / "hand.tum"]
    command += [demo / "object.tum"]
    process = run([*command, "-o", work / "long_out"])
    mib = process.max_rss_kib / 1024
    print(f"  {process.stdout.strip()}")
    print(f"  demo2robot correct, {stamps} stamps: peak RSS {mib:.0f} MiB, {process.seconds:.2f} s")
    verdict(
        process.max_rss_kib <= TARGET_RSS_KIB,
        f"peak RSS at {stamps} stamps {mib:.0f} MiB <= {TARGET_RSS_KIB // 1024} MiB",
    )


def learn_time(work: Path, verdict: Verdicts) -> None:
    geometry, folders = write_demonstrations("door", work / "learn", range(5), duration=10.0)
    mesh = work / "door.stl"
    given_mesh(geometry).export(mesh)
    command: list[str | Path] = [*demo2robot_command(), "learn", *folders, "--mesh", mesh]
    command += ["-o", work / "model.json"]
    run(command)
    runs = [run(command) for _ in range(LEARN_REPEAT)]
    seconds = median_seconds(runs)
    print(f"\ndemo2robot learn, five 10 s door demonstrations: median {seconds:.3f} s")
    print(f"  runs: {times(runs)} s")
    print(f"  {runs[-1].stdout.strip()}")
    verdict(seconds <= TARGET_LEARN_S, f"learn {seconds:.3f} s <= {TARGET_LEARN_S:g} s")
    # for comparison: OpenBLAS's threads on a shared 2-core machine (gmr's triangular solves)
    single = [run(command, env=SINGLE_THREADED) for _ in range(LEARN_REPEAT)]
    print(
        f"  for comparison, with OPENBLAS_NUM_THREADS=1: median {median_seconds(single):.3f} s "
        f"({times(single)} s); {single[-1].stdout.strip().split('; ', 2)[-1]}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per figure")
    parser.add_argument("--frames", type=int, default=10000, help="merged stamps of the race")
    parser.add_argument("--skip-memory", action="store_true", help="skip the 10x long run")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target fails")
    args = parser.parse_args(argv)
    if importlib.util.find_spec("gtsam") is None:
        print("gtsam is not installed: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    print("machine:", machine("numpy", "scipy", "numba", "gtsam"), flush=True)
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    clock = time.perf_counter()
    verdict = Verdicts()
    with tempfile.TemporaryDirectory(prefix="bench_process.") as tmp:
        work = Path(tmp)
        demo = work / "demo"
        stamps = write_long_demonstration(demo, args.frames)
        print(f"demonstration: {stamps} merged stamps ({demo})")
        try:
            race(demo, work, max(args.repeat, 1), verdict)
            help_time(max(args.repeat, 1), verdict)
            import_time(demo, work, max(args.repeat, 1), verdict)
            if args.skip_memory:
                print("\npeak memory: skipped (--skip-memory)")
            else:
                peak_memory(MEMORY_FACTOR * args.frames, work, verdict)
            learn_time(work, verdict)
        except CommandFailed as exc:
            print(f"ERROR: {exc}", file=sys.stderr)
            return 2
    print("\ntargets")
    for passed, text in verdict.lines:
        print(f"  [{'PASS' if passed else 'FAIL'}] {text}")
    load = "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    print(f"\nthe benchmark took {time.perf_counter() - clock:.0f} s; load average now {load}")
    return 1 if args.check and not verdict.ok else 0


if __name__ == "__main__":
    sys.exit(main())
