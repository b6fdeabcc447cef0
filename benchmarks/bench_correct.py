"""Benchmark: demo2robot's trajectory-correction solver against GTSAM on the same graph.

What is measured
----------------
:func:`make_problem` builds a realistic correction graph (paper §IV-C) of ``n`` frames at
60 Hz through :func:`demo2robot.correct.build_problem`: a hand reaches for a still object,
moves it along a smooth curve while holding it at a fixed grasp, and retreats; there are
``max(1, round(n / 1000))`` such reach/manipulate/retreat cycles, so one grasp vertex per
1000 frames. The hand tracker (5 mm / 3 deg noise) and the object tracker (2 mm / 1.5 deg)
are unsynchronised: the hand is observed on even frames, the object on odd ones, and both on
about 5 % of the frames. Each cycle has two ~1 s occlusion gaps: the object just before the
grasp and the hand in the middle of the manipulation. Unobserved frames are initialised by
lerp/slerp, the edge information comes from the defaults of
:class:`demo2robot.correct.CorrectOptions`, exactly as the library builds it.

The identical problem is converted to a :class:`gtsam.NonlinearFactorGraph` (unary edges as
``PriorFactorPose3``, binary as ``BetweenFactorPose3``, the ternary grasp edges as a
``CustomFactor`` with analytic Jacobians). Before any timing the initial costs of both are
compared (demo2robot's ``evaluate_cost`` against ``graph.error``); they must agree to 1e-9
relative. They do: GTSAM 4.3's Pose3 ``Local``/``retract`` (used by the prior and between
factors and by ``Values.retract``) is the full SE(3) ``Logmap``/``Expmap``, not a Cayley or
first-order chart, so it matches ``demo2robot.se3.SE3.log`` once the tangent order is permuted.

Three solvers are timed (wall clock, best of ``--repeat`` runs after an untimed warm-up on a
small problem, the solve only; graph construction is timed separately):

* demo2robot ``solve(problem)`` with the default options (banded Cholesky + Schur LM);
* GTSAM ``LevenbergMarquardtOptimizer`` (default parameters except a relative error tolerance
  of 1e-10), skipped above ``--skip-gtsam-lm-above`` frames: it takes minutes at 10 000
  frames, because every call of the Python ``CustomFactor`` receives a fresh copy of the
  optimizer's C++-owned ``Values`` (O(n) per call, O(n^2) per iteration). ``Values`` created in
  Python are passed by reference, hence the fast loop below;
* a Gauss–Newton loop driven from Python, ``graph.linearize(values).optimize()`` then
  ``values.retract(delta)``, until the cost decreases by less than 1e-10 relative
  (GTSAM's fastest path for this graph).

Targets (printed as PASS/FAIL): the same optimum (final costs within 1e-6 relative),
demo2robot at least 5x faster than GTSAM's fastest path at every size, the solve of 10 000
frames in at most 0.1 s (issue #15), and demo2robot's time growing at most 1.1x as fast as the
frame count (10x frames -> at most 11x time). demo2robot's solver uses one thread per usable
CPU (``SolverOptions.threads``); the figures are for the machine printed at the top.

The robust kernel (issues #6, #15) is timed on the same problem: ``solve_robust`` with the
default Huber kernel (one LM solve that reweights the observation edges after every accepted
step, until the weights settle) against the plain ``solve``; target: at most 1.6x its time.
The whole ``demo2robot correct`` process against a GTSAM script is ``bench_process.py``'s.

Run
---
::

    pip install -e '.[bench]'
    python benchmarks/bench_correct.py                 # n = 1000 and 10000, ~10-20 s
    python benchmarks/bench_correct.py --sizes 1000 --repeat 5
    python benchmarks/bench_correct.py --check         # exit 1 if a target fails

The exit status is 0 whatever the numbers (a measurement, not a test) unless ``--check`` is
given; 2 if gtsam is not installed, 3 if the two graphs disagree on the initial cost.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from machine import machine
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot.correct import (
    CorrectionProblem,
    CorrectOptions,
    State,
    build_problem,
    evaluate_cost,
    solve,
)
from demo2robot.correct.robust import RobustOptions, solve_robust
from demo2robot.correct.solver import Kernels, SolverOptions
from demo2robot.se3 import SE3, interpolate
from demo2robot.segment import MANIPULATION, REACH, RETREAT, Segmentation
from demo2robot.trajectory import Trajectory

try:
    import gtsam
except ImportError:  # pragma: no cover - depends on the environment
    gtsam = None  # type: ignore[assignment]

FloatArray = NDArray[np.float64]
T = TypeVar("T")

FPS = 60.0
FRAMES_PER_CYCLE = 1000
MIN_FRAMES = 300
#: (rho, phi) of demo2robot -> (rotation, translation) of GTSAM's Pose3 tangent
GTSAM_ORDER = np.array([3, 4, 5, 0, 1, 2])
GN_RELATIVE_TOLERANCE = 1e-10
GN_MAX_ITERATIONS = 100
COST_CHECK_TOLERANCE = 1e-9
TARGET_SAME_OPTIMUM = 1e-6
TARGET_SPEEDUP = 5.0
TARGET_SCALING = 1.1  # time ratio allowed per frame ratio: 10x frames -> 11x time
TARGET_ROBUST = 1.6  # the Huber kernel's solve against the plain one
TARGET_SECONDS = (10_000, 0.1)  # the plain solve of this many frames, at most this long


# --------------------------------------------------------------------------------------------
# the problem
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Benchmark:
    """A correction problem with the ground truth it was simulated from."""

    problem: CorrectionProblem
    true_hand: SE3
    true_obj: SE3
    n_segments: int
    hand_observed: int
    obj_observed: int


def _min_jerk(s: FloatArray) -> FloatArray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _profile(count: int, hold_before: int, hold_after: int) -> FloatArray:
    """A min-jerk parameter 0 -> 1 over ``count`` frames, still for the given frames."""
    moving = max(count - 1 - hold_before - hold_after, 1)
    return _min_jerk((np.arange(count) - hold_before) / moving)


def _geodesic(r0: Rotation, r1: Rotation, s: FloatArray) -> Rotation:
    return r0 * Rotation.from_rotvec(s[:, None] * (r0.inv() * r1).as_rotvec()[None])


def _rest_poses(k: int, rng: np.random.Generator) -> list[tuple[FloatArray, Rotation]]:
    """Where the object rests between manipulations: on a table, ~0.15-0.4 m apart."""
    out: list[tuple[FloatArray, Rotation]] = []
    p, yaw = np.array([0.5, 0.0, 0.02]), 0.0
    for _ in range(k + 1):
        out.append((p, Rotation.from_euler("z", yaw)))
        while True:
            q = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.3, 0.3), 0.02])
            if 0.15 <= np.linalg.norm(q - p) <= 0.4:
                break
        p, yaw = q, yaw + rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 1.2)
    return out


def _ground_truth(
    n: int, k: int, rng: np.random.Generator
) -> tuple[SE3, SE3, NDArray[np.str_], list[slice]]:
    """Hand and object poses and labels of ``k`` reach/manipulate/retreat cycles."""
    hand_p, obj_p = np.zeros((n, 3)), np.zeros((n, 3))
    hand_r, obj_r = np.zeros((n, 3, 3)), np.zeros((n, 3, 3))
    labels = np.full(n, RETREAT, dtype="<U12")
    home_p, home_r = np.array([0.25, -0.35, 0.35]), Rotation.from_euler("xz", [2.5, 0.3])
    rests = _rest_poses(k, rng)
    manipulations = []
    bounds = np.linspace(0, n, k + 1).round().astype(int)
    for c in range(k):
        a, b = int(bounds[c]), int(bounds[c + 1])
        m = b - a
        r1, r2 = a + round(0.35 * m), a + round(0.70 * m)
        (p0, R0), (p1, R1) = rests[c], rests[c + 1]
        # grasp T_object_hand: from above, with a per-segment yaw and offset
        g_r = Rotation.from_euler("xz", [np.pi, rng.uniform(-0.5, 0.5)])
        g_p = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.09])

        # object: still, moved along a lifted arc with a tilt, still
        mc = r2 - r1
        hold = round(0.1 * mc)
        s = _profile(mc, hold, hold)
        bump = np.sin(np.pi * s)
        obj_p[a:r1], obj_r[a:r1] = p0, R0.as_matrix()
        obj_p[r1:r2] = p0 + s[:, None] * (p1 - p0) + 0.12 * bump[:, None] * [0.0, 0.0, 1.0]
        moved = _geodesic(R0, R1, s) * Rotation.from_euler("x", 0.35 * bump[:, None])
        obj_r[r1:r2] = moved.as_matrix()
        obj_p[r2:b], obj_r[r2:b] = p1, R1.as_matrix()

        # hand: holds the object at the fixed grasp during the manipulation
        hand_r[r1:r2] = (moved * g_r).as_matrix()
        hand_p[r1:r2] = obj_p[r1:r2] + moved.apply(g_p)
        for lo, hi, start, end, before, after in (
            (a, r1, (home_p, home_r), (p0 + R0.apply(g_p), R0 * g_r), 0.1, 0.0),
            (r2, b, (p1 + R1.apply(g_p), R1 * g_r), (home_p, home_r), 0.0, 0.1),
        ):
            s = _profile(hi - lo, round(before * (hi - lo)), round(after * (hi - lo)))
            arch = 0.08 * np.sin(np.pi * s)[:, None] * [0.0, 0.0, 1.0]
            hand_p[lo:hi] = start[0] + s[:, None] * (end[0] - start[0]) + arch
            hand_r[lo:hi] = _geodesic(start[1], end[1], s).as_matrix()
        labels[a:r1], labels[r1:r2] = REACH, MANIPULATION
        manipulations.append(slice(r1, r2))
    return SE3(hand_r, hand_p), SE3(obj_r, obj_p), labels, manipulations


def _observe(
    t: FloatArray,
    truth: SE3,
    observed: NDArray[np.bool_],
    sigma_position: float,
    sigma_rotation: float,
    rng: np.random.Generator,
) -> Trajectory:
    """Noisy observations where ``observed``, lerp/slerp between them elsewhere."""
    n = len(t)
    noise = Rotation.from_rotvec(rng.normal(scale=sigma_rotation, size=(n, 3)))
    rot = (Rotation.from_matrix(truth.rotation) * noise).as_matrix()
    pos = truth.translation + rng.normal(scale=sigma_position, size=(n, 3))
    idx = np.flatnonzero(observed)
    seen = SE3(rot[idx], pos[idx])
    filled = interpolate(t[idx], seen, np.clip(t, t[idx[0]], t[idx[-1]]))
    rot_all, pos_all = filled.rotation.copy(), filled.translation.copy()
    rot_all[idx], pos_all[idx] = seen.rotation, seen.translation
    return Trajectory.from_poses(t, SE3(rot_all, pos_all), observed)


def make_problem(
    n: int, seed: int, options: CorrectOptions | None = None, segments: int | None = None
) -> Benchmark:
    """The correction graph of a simulated ``n``-frame demonstration (see module docstring).

    ``segments`` fixes the number of reach/manipulate/retreat cycles; by default there is one
    per ``FRAMES_PER_CYCLE`` frames.
    """
    opt = options or CorrectOptions()
    rng = np.random.default_rng([seed, n])
    k = segments if segments is not None else max(1, round(n / FRAMES_PER_CYCLE))
    true_hand, true_obj, labels, manipulations = _ground_truth(n, k, rng)
    t = np.arange(n) / FPS

    frame = np.arange(n)
    both = rng.random(n) < 0.05
    hand_seen = (frame % 2 == 0) | both
    obj_seen = (frame % 2 == 1) | both
    gap = round(FPS)  # ~1 s occlusions
    for s in manipulations:
        mid = (s.start + s.stop) // 2
        hand_seen[mid - gap // 2 : mid + gap // 2] = False  # hand hidden while manipulating
        lo = max(s.start - gap - 10, 1)
        obj_seen[lo : s.start - 10] = False  # object hidden behind the approaching hand

    hand = _observe(t, true_hand, hand_seen, opt.hand_sigma_position, opt.hand_sigma_rotation, rng)
    obj = _observe(t, true_obj, obj_seen, opt.object_sigma_position, opt.object_sigma_rotation, rng)
    zeros = np.zeros((n, 3))
    segmentation = Segmentation(t, labels, zeros, zeros.copy(), np.zeros(n))
    problem = build_problem(hand, obj, segmentation, opt)
    return Benchmark(problem, true_hand, true_obj, k, int(hand_seen.sum()), int(obj_seen.sum()))


def n_edges(problem: CorrectionProblem) -> tuple[int, int, int]:
    """Numbers of unary, binary and ternary edges."""
    unary = len(problem.hand_prior.index) + len(problem.object_prior.index)
    binary = len(problem.hand_smooth.measurement) + len(problem.object_smooth.measurement)
    return unary, binary, len(problem.grasp_edges.index)


# --------------------------------------------------------------------------------------------
# the same problem in GTSAM
# --------------------------------------------------------------------------------------------
def _keys(problem: CorrectionProblem) -> tuple[list[int], list[int], list[int]]:
    return (
        [gtsam.symbol("h", i) for i in range(problem.n_frames)],
        [gtsam.symbol("o", i) for i in range(problem.n_frames)],
        [gtsam.symbol("g", s) for s in range(problem.n_grasps)],
    )


def _pose(T: SE3, i: int) -> Any:
    return gtsam.Pose3(gtsam.Rot3(T.rotation[i]), T.translation[i])


class _NoiseModels:
    """``SqrtInformation`` models in GTSAM's tangent order, shared between equal matrices.

    Rows are permuted with the columns: ``|P L P^T e| = |L P^T e|``, so the cost is the same,
    and a diagonal ``L`` stays diagonal (GTSAM then uses its cheaper ``Diagonal`` model).
    """

    def __init__(self) -> None:
        self._cache: dict[bytes, Any] = {}

    def __call__(self, sqrt_info: FloatArray) -> Any:
        key = sqrt_info.tobytes()
        model = self._cache.get(key)
        if model is None:
            L = np.ascontiguousarray(sqrt_info[GTSAM_ORDER][:, GTSAM_ORDER])
            model = gtsam.noiseModel.Gaussian.SqrtInformation(L)
            self._cache[key] = model
        return model


def _grasp_error(h_key: int, o_key: int, g_key: int) -> Callable[..., FloatArray]:
    """Error function of a ternary edge, ``e = Log(G^-1 O^-1 H)``, for ``gtsam.CustomFactor``.

    With ``R = O.between(H) = O^-1 H`` and ``E = G.between(R)``, GTSAM's ``between`` gives
    ``dR/dO = -Ad(H^-1 O)``, ``dE/dG = -Ad(E^-1)`` and identity Jacobians for its second
    argument, and ``Logmap`` gives ``Jr^-1(e)``: ``de/dH = Jr^-1``, ``de/dO = Jr^-1 dR/dO``,
    ``de/dG = Jr^-1 dE/dG``.
    """

    def error(this: Any, values: Any, jacobians: list[FloatArray] | None) -> FloatArray:
        H = values.atPose3(h_key)
        O = values.atPose3(o_key)
        G = values.atPose3(g_key)
        if jacobians is None:
            return gtsam.Pose3.Logmap(G.between(O.between(H)))
        dR_dO = np.zeros((6, 6), order="F")
        dE_dG = np.zeros((6, 6), order="F")
        dlog = np.zeros((6, 6), order="F")
        E = G.between(O.between(H, dR_dO), dE_dG)
        e = gtsam.Pose3.Logmap(E, dlog)
        jacobians[0] = dlog
        jacobians[1] = dlog @ dR_dO
        jacobians[2] = dlog @ dE_dG
        return e

    return error


def to_gtsam(problem: CorrectionProblem) -> tuple[Any, Any]:
    """The identical graph and initial values as ``gtsam.NonlinearFactorGraph`` / ``Values``."""
    hk, ok, gk = _keys(problem)
    noise = _NoiseModels()
    graph = gtsam.NonlinearFactorGraph()
    for u, keys in ((problem.hand_prior, hk), (problem.object_prior, ok)):
        for m, i in enumerate(u.index):
            graph.add(
                gtsam.PriorFactorPose3(keys[i], _pose(u.measurement, m), noise(u.sqrt_info[m]))
            )
    for c, keys in ((problem.hand_smooth, hk), (problem.object_smooth, ok)):
        for i in range(len(c.measurement)):
            graph.add(
                gtsam.BetweenFactorPose3(
                    keys[i], keys[i + 1], _pose(c.measurement, i), noise(c.sqrt_info[i])
                )
            )
    g = problem.grasp_edges
    for m, (i, s) in enumerate(zip(g.index, g.segment, strict=True)):
        graph.add(
            gtsam.CustomFactor(
                noise(g.sqrt_info[m]), [hk[i], ok[i], gk[s]], _grasp_error(hk[i], ok[i], gk[s])
            )
        )
    values = gtsam.Values()
    for i in range(problem.n_frames):
        values.insert(hk[i], _pose(problem.hand, i))
        values.insert(ok[i], _pose(problem.obj, i))
    for s in range(problem.n_grasps):
        values.insert(gk[s], _pose(problem.grasp, s))
    return graph, values


# --------------------------------------------------------------------------------------------
# solvers
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One solver on one problem: the best wall time of the repeats."""

    solver: str
    iterations: int
    initial_cost: float
    final_cost: float
    seconds: float
    note: str = ""


def _best_of(repeat: int, fn: Callable[[], T]) -> tuple[T, float]:
    """The result of the last of ``repeat`` calls and the shortest wall time."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def run_robust(problem: CorrectionProblem, repeat: int, kernels: Kernels) -> tuple[Run, int]:
    """``solve_robust`` with the default (Huber) kernel; the run and its reweighting rounds."""
    options = SolverOptions(kernels=kernels)
    fit, seconds = _best_of(repeat, lambda: solve_robust(problem, RobustOptions(), options))
    s = fit.summary
    run = Run("demo2robot LM + Huber (IRLS)", s.iterations, s.initial_cost, s.final_cost, seconds)
    return run, fit.rounds


def run_demo2robot(problem: CorrectionProblem, repeat: int, kernels: Kernels) -> tuple[Run, State]:
    options = SolverOptions(kernels=kernels)
    (state, summary), seconds = _best_of(repeat, lambda: solve(problem, options))
    note = "" if summary.converged else "not converged"
    run = Run(
        "demo2robot LM", summary.iterations, summary.initial_cost, summary.final_cost, seconds, note
    )
    return run, state


def run_gtsam_lm(graph: Any, values: Any, repeat: int) -> Run:
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(GN_RELATIVE_TOLERANCE)

    def once() -> tuple[int, Any]:
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        result = optimizer.optimize()
        return optimizer.iterations(), result

    (iters, result), seconds = _best_of(repeat, once)
    c0, c1 = graph.error(values), graph.error(result)
    return Run("GTSAM LevenbergMarquardt", iters, c0, c1, seconds)


def run_gtsam_gauss_newton(graph: Any, values: Any, repeat: int) -> Run:
    def once() -> tuple[int, float, float, str]:
        current = values
        cost = initial = graph.error(current)
        iters = 0
        note = "not converged"
        while iters < GN_MAX_ITERATIONS:
            iters += 1
            delta = graph.linearize(current).optimize()
            candidate = current.retract(delta)
            new = graph.error(candidate)
            decrease = cost - new
            if new <= cost:
                current, cost = candidate, new
            if decrease < GN_RELATIVE_TOLERANCE * cost:
                note = ""
                break
        return iters, initial, cost, note

    (iters, c0, c1, note), seconds = _best_of(repeat, once)
    return Run("GTSAM Gauss-Newton (Python loop)", iters, c0, c1, seconds, note)


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------
@dataclass
class SizeResult:
    """Everything measured at one problem size; ``runs[0]`` is demo2robot's."""

    n: int
    bench: Benchmark
    build_seconds: float
    gtsam_seconds: float
    repeat: int
    initial_costs: tuple[float, float]
    runs: list[Run]
    skipped_lm: bool
    rms: dict[str, tuple[float, float]]
    robust: Run | None = None
    robust_rounds: int = 0

    @property
    def demo2robot(self) -> Run:
        return self.runs[0]

    @property
    def gtsam_runs(self) -> list[Run]:
        return self.runs[1:]

    @property
    def gtsam_fastest(self) -> Run:
        return min(self.gtsam_runs, key=lambda r: r.seconds)

    @property
    def speedup(self) -> float:
        return self.gtsam_fastest.seconds / self.demo2robot.seconds

    @property
    def cost_difference(self) -> float:
        """Largest ``|c_d2r - c_gtsam| / c_gtsam`` over the GTSAM solvers that ran."""
        c = self.demo2robot.final_cost
        return max(abs(c - r.final_cost) / r.final_cost for r in self.gtsam_runs)


def _position_rms(a: SE3, b: SE3) -> float:
    return float(np.sqrt(np.mean(np.sum((a.translation - b.translation) ** 2, axis=1))))


def warm_up(kernels: Kernels) -> None:
    """An untimed solve of a small problem by each library (lazy imports, first-call costs;
    numba's kernels loaded, where they are the ones measured)."""
    problem = make_problem(MIN_FRAMES, 0).problem
    solve(problem, SolverOptions(kernels=kernels))
    graph, values = to_gtsam(problem)
    graph.linearize(values).optimize()


def measure(
    n: int,
    seed: int,
    repeat: int,
    skip_lm_above: int,
    segments: int | None = None,
    kernels: Kernels = "compiled",
) -> SizeResult:
    print(f"\n== n = {n} frames (seed {seed}, best of {repeat}) ==", flush=True)
    t0 = time.perf_counter()
    bench = make_problem(n, seed, segments=segments)
    build = time.perf_counter() - t0
    problem = bench.problem
    t0 = time.perf_counter()
    graph, values = to_gtsam(problem)
    to_g = time.perf_counter() - t0
    print(f"construction: demo2robot problem {build:.3f} s, GTSAM graph + values {to_g:.3f} s")

    initial = State(problem.hand, problem.obj, problem.grasp)
    c_d2r, c_gtsam = evaluate_cost(problem, initial), graph.error(values)
    rel = abs(c_d2r - c_gtsam) / abs(c_gtsam)
    print(
        f"initial cost: demo2robot {c_d2r:.12g}, GTSAM {c_gtsam:.12g}, "
        f"relative difference {rel:.2e} (must be <= {COST_CHECK_TOLERANCE:g})"
    )
    if not rel <= COST_CHECK_TOLERANCE:
        print("ERROR: the two graphs differ; timings would be meaningless", file=sys.stderr)
        sys.exit(3)

    runs: list[Run] = []
    print("solving: demo2robot ...", flush=True)
    d2r, state = run_demo2robot(problem, repeat, kernels)
    runs.append(d2r)
    print("solving: demo2robot with the Huber kernel ...", flush=True)
    robust, rounds = run_robust(problem, repeat, kernels)
    print("solving: GTSAM Gauss-Newton ...", flush=True)
    runs.append(run_gtsam_gauss_newton(graph, values, repeat))
    skipped = n > skip_lm_above
    if skipped:
        print(f"GTSAM LevenbergMarquardt SKIPPED (n = {n} > --skip-gtsam-lm-above {skip_lm_above})")
    else:
        print("solving: GTSAM LevenbergMarquardt ...", flush=True)
        runs.append(run_gtsam_lm(graph, values, repeat))
    rms = {
        "hand": (
            _position_rms(problem.hand, bench.true_hand),
            _position_rms(state.hand, bench.true_hand),
        ),
        "object": (
            _position_rms(problem.obj, bench.true_obj),
            _position_rms(state.obj, bench.true_obj),
        ),
    }
    return SizeResult(
        n, bench, build, to_g, repeat, (c_d2r, c_gtsam), runs, skipped, rms, robust, rounds
    )


def report(results: Sequence[SizeResult]) -> bool:
    """Print the tables and the targets; True if every target passed."""
    print("\n" + "=" * 100)
    print("machine:", machine("numpy", "scipy", "gtsam"))
    print("\nproblems")
    head = (
        f"{'n':>7} {'segments':>8} {'hand obs':>8} {'obj obs':>8} {'unary':>7} {'binary':>7} "
        f"{'ternary':>7} {'edges':>7} {'vertices':>8} {'build s':>8} {'gtsam s':>8}"
    )
    print(head)
    for r in results:
        p = r.bench.problem
        u, b, t = n_edges(p)
        print(
            f"{r.n:>7} {p.n_grasps:>8} {r.bench.hand_observed:>8} {r.bench.obj_observed:>8} "
            f"{u:>7} {b:>7} {t:>7} {u + b + t:>7} {2 * p.n_frames + p.n_grasps:>8} "
            f"{r.build_seconds:>8.3f} {r.gtsam_seconds:>8.3f}"
        )
    print("\nsolves (wall time of the solve only, best of the repeats)")
    print(
        f"{'n':>7}  {'solver':<34} {'iters':>5} {'initial cost':>17} {'final cost':>19} "
        f"{'time s':>9} {'x d2r':>7}"
    )
    for r in results:
        for run in r.runs:
            ratio = run.seconds / r.demo2robot.seconds
            note = f"  ({run.note})" if run.note else ""
            print(
                f"{r.n:>7}  {run.solver:<34} {run.iterations:>5} {run.initial_cost:>17.10f} "
                f"{run.final_cost:>19.12f} {run.seconds:>9.4f} {ratio:>7.2f}{note}"
            )
        if r.skipped_lm:
            print(f"{r.n:>7}  {'GTSAM LevenbergMarquardt':<34} skipped (--skip-gtsam-lm-above)")
    print("\nposition RMS error against the simulated truth (initial -> demo2robot optimum)")
    for r in results:
        parts = [f"{k} {a * 1e3:.2f} -> {b * 1e3:.2f} mm" for k, (a, b) in r.rms.items()]
        print(f"{r.n:>7}  " + ", ".join(parts))

    print("\nsummary")
    print(
        f"{'n':>7} {'d2r s':>9} {'GTSAM fastest':<34} {'s':>9} {'GTSAM/d2r':>10} "
        f"{'|c_d2r-c_g|/c_g':>16}"
    )
    for r in results:
        f = r.gtsam_fastest
        print(
            f"{r.n:>7} {r.demo2robot.seconds:>9.4f} {f.solver:<34} {f.seconds:>9.4f} "
            f"{r.speedup:>10.2f} {r.cost_difference:>16.2e}"
        )
    scaling = None
    if len(results) > 1:
        small, large = min(results, key=lambda r: r.n), max(results, key=lambda r: r.n)
        frames = large.n / small.n
        scaling = (large.demo2robot.seconds / small.demo2robot.seconds, frames)
        ratio = scaling[0]
        print(f"demo2robot t({large.n})/t({small.n}) = {ratio:.2f} for {frames:.3g}x the frames")

    print("\nrobust kernel (Huber on the unary edges) against plain least squares")
    for r in results:
        if r.robust is not None:
            print(
                f"{r.n:>7}  {r.robust.seconds:.4f} s ({r.robust.iterations} iterations, "
                f"{r.robust_rounds} reweighting rounds) vs {r.demo2robot.seconds:.4f} s "
                f"({r.demo2robot.iterations}): {r.robust.seconds / r.demo2robot.seconds:.2f}x"
            )

    print("\ntargets")
    ok = True

    def verdict(passed: bool, text: str) -> None:
        nonlocal ok
        ok &= passed
        print(f"  [{'PASS' if passed else 'FAIL'}] {text}")

    worst = max(r.cost_difference for r in results)
    verdict(
        worst <= TARGET_SAME_OPTIMUM,
        f"same optimum: max |c_d2r - c_gtsam| / c_gtsam = {worst:.2e} <= {TARGET_SAME_OPTIMUM:g}",
    )
    at = [r for r in results if r.n == TARGET_SECONDS[0]]
    if at:
        verdict(
            at[0].demo2robot.seconds <= TARGET_SECONDS[1],
            f"the plain solve of {at[0].n} frames: {at[0].demo2robot.seconds:.4f} s "
            f"<= {TARGET_SECONDS[1]:g} s",
        )
    else:
        print(f"  [N/A ] the solve of {TARGET_SECONDS[0]} frames: not among --sizes")
    speed = ", ".join(f"n={r.n}: {r.speedup:.2f}x" for r in results)
    verdict(
        all(r.speedup >= TARGET_SPEEDUP for r in results),
        f"demo2robot >= {TARGET_SPEEDUP:g}x faster than GTSAM's fastest path: {speed}",
    )
    robust = [r for r in results if r.robust is not None]
    if robust:
        ratios = ", ".join(
            f"n={r.n}: {r.robust.seconds / r.demo2robot.seconds:.2f}x"  # type: ignore[union-attr]
            for r in robust
        )
        verdict(
            all(r.robust.seconds <= TARGET_ROBUST * r.demo2robot.seconds for r in robust),  # type: ignore[union-attr]
            f"robust kernel at most {TARGET_ROBUST:g}x the plain solve: {ratios}",
        )
    if scaling is None:
        print("  [N/A ] scaling: needs two sizes")
    else:
        limit = TARGET_SCALING * scaling[1]
        verdict(
            scaling[0] <= limit,
            f"scaling: {scaling[1]:.3g}x frames -> {scaling[0]:.2f}x time <= {limit:.3g}x",
        )
    return ok


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000], metavar="N")
    parser.add_argument(
        "--repeat",
        type=int,
        default=None,
        help="timed runs per solver, best kept (default: 5 up to 2000 frames, else 3)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--skip-gtsam-lm-above",
        type=int,
        default=2000,
        metavar="N",
        help="skip GTSAM's LevenbergMarquardtOptimizer above N frames (slow: ~minutes at 10k)",
    )
    parser.add_argument(
        "--segments",
        type=int,
        default=None,
        metavar="K",
        help=f"manipulation segments per problem (default: one per {FRAMES_PER_CYCLE} frames)",
    )
    parser.add_argument(
        "--kernels",
        choices=["compiled", "numba", "numpy", "auto"],
        default="compiled",
        help="the solver's kernels (SolverOptions.kernels), loaded before the clock: numba's "
        "compiled ahead of time (the default: what demo2robot correct takes from "
        "COMPILED_FRAMES frames on), numba's just in time, numpy's, or auto (numpy's below "
        "COMPILED_FRAMES; bench_kernels.py)",
    )
    parser.add_argument("--check", action="store_true", help="exit 1 if a target fails")
    args = parser.parse_args(argv)
    if gtsam is None:
        print("gtsam is not installed: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    if any(n < MIN_FRAMES for n in args.sizes):
        parser.error(f"sizes must be >= {MIN_FRAMES} frames (one reach/manipulate/retreat cycle)")
    print(f"demo2robot's kernels: {args.kernels}")
    warm_up(args.kernels)
    results = []
    for n in args.sizes:
        repeat = args.repeat if args.repeat is not None else (5 if n <= 2000 else 3)
        results.append(
            measure(
                n, args.seed, max(repeat, 1), args.skip_gtsam_lm_above, args.segments, args.kernels
            )
        )
    ok = report(results)
    return 1 if args.check and not ok else 0


if __name__ == "__main__":
    sys.exit(main())
