"""Robust kernels on the observation (unary) edges, by iteratively reweighted least squares.

The paper's least squares lets one bad tracker frame pull a whole stretch of trajectory. Here
each unary edge's whitened residual norm ``r = |L e|`` (in units of the tracker's accuracy, the
edge's own sigma) sets a weight that scales the edge's information, re-evaluated after every
accepted step of the same O(n) Levenberg–Marquardt solve (as GTSAM's robust noise models are
at every linearisation), until the weights settle:

* ``huber``: ``w = 1`` for ``r <= c``, ``c / r`` beyond (a bounded pull);
* ``cauchy``: ``w = 1 / (1 + (r / c)^2)`` (a pull that fades with the distance);
* ``none``: ``w = 1``, the paper's plain least squares.

An edge whose residual is beyond ``gross`` is a gross outlier: weight 0, so that it does not
pull at all, and it is reported. The fixed point is that of the M-estimator with those
weights.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from demo2robot.correct.problem import CorrectionProblem, UnaryEdges
from demo2robot.correct.solver import SolverOptions, SolverSummary, State, kernels_for, solve
from demo2robot.se3 import SE3

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: the robust kernels
KERNELS = ("huber", "cauchy", "none")


@dataclass(frozen=True)
class RobustOptions:
    """The kernel on the unary edges.

    Attributes
    ----------
    kernel : {"huber", "cauchy", "none"}
    width : float
        ``c``, in units of the tracker's accuracy (the whitened residual norm of a 6-D edge):
        3.5 is about the 95 % quantile of an edge that fits its sigma.
    gross : float
        Whitened residual norm beyond which an edge is a gross outlier and is dropped.
    tolerance : float
        The weights count as settled when none changes by more than this.
    """

    kernel: str = "huber"
    width: float = 3.5
    gross: float = 12.0
    tolerance: float = 1e-2

    def __post_init__(self) -> None:
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {', '.join(KERNELS)}, got {self.kernel!r}")
        if not (0 < self.width < self.gross) or self.tolerance <= 0:
            raise ValueError("need 0 < width < gross and tolerance > 0")


def whitened_norms(sqrt_info: FloatArray, errors: FloatArray) -> FloatArray:
    """``|L e|`` of each edge's square-root information ``L`` (m, 6, 6) and error ``e`` (m, 6)."""
    if not len(errors):
        return np.zeros(0)
    return np.asarray(np.linalg.norm(np.einsum("kij,kj->ki", sqrt_info, errors), axis=1))


def residual_norms(edges: UnaryEdges, poses: SE3) -> FloatArray:
    """Whitened residual norm ``|L Log(Z^-1 X)|`` of every unary edge at ``poses``, (m,)."""
    if not len(edges.index):
        return np.zeros(0)
    return whitened_norms(edges.sqrt_info, (edges.measurement.inv() @ poses[edges.index]).log())


def weights(r: FloatArray, options: RobustOptions) -> FloatArray:
    """The kernel's weight of each residual norm (0 for gross outliers), shape of ``r``."""
    c = options.width
    if options.kernel == "huber":
        w = np.minimum(1.0, c / np.maximum(r, 1e-300))
    elif options.kernel == "cauchy":
        w = 1.0 / (1.0 + (r / c) ** 2)
    else:
        w = np.ones_like(r)
    return np.where(r > options.gross, 0.0, w) if options.kernel != "none" else w


@dataclass(frozen=True, eq=False)
class RobustResult:
    """The optimum and what the kernel did.

    Attributes
    ----------
    state : State
    summary : SolverSummary
        The initial cost is the plain one; the final cost is that of the final weights.
    rounds : int
        How often the weights changed during the solve.
    hand_outliers, object_outliers : ndarray of bool, shape (m,)
        Per unary edge of the hand and of the object: dropped as a gross outlier.
    hand_weights, object_weights : ndarray, shape (m,)
        The final weights.
    """

    state: State
    summary: SolverSummary
    rounds: int
    hand_outliers: BoolArray
    object_outliers: BoolArray
    hand_weights: FloatArray
    object_weights: FloatArray


def _scaled(edges: UnaryEdges, w: FloatArray) -> UnaryEdges:
    return dataclasses.replace(edges, sqrt_info=edges.sqrt_info * np.sqrt(w)[:, None, None])


def solve_robust(
    problem: CorrectionProblem,
    options: RobustOptions | None = None,
    solver: SolverOptions | None = None,
) -> RobustResult:
    """Minimise the graph with the robust kernel on its unary edges (see the module)."""
    opt = options or RobustOptions()
    # numba's kernels, where they are taken, loaded before the clock: the summary times the solve
    kernels_for((solver or SolverOptions()).kernels, problem.n_frames)
    t0 = time.perf_counter()
    n_hand = len(problem.hand_prior.index)
    current = np.ones(n_hand + len(problem.object_prior.index))
    changes = [0]

    def reweight(errors: FloatArray) -> FloatArray | None:
        new = np.concatenate(
            [
                weights(whitened_norms(problem.hand_prior.sqrt_info, errors[:n_hand]), opt),
                weights(whitened_norms(problem.object_prior.sqrt_info, errors[n_hand:]), opt),
            ]
        )
        if np.abs(new - current).max(initial=0.0) <= opt.tolerance:
            return None
        current[:] = new
        changes[0] += 1
        return current

    state, summary = solve(problem, solver, None if opt.kernel == "none" else reweight)
    w_h, w_o = current[:n_hand], current[n_hand:]
    summary = dataclasses.replace(summary, seconds=time.perf_counter() - t0)
    gross = opt.kernel != "none"
    return RobustResult(
        state,
        summary,
        changes[0],
        (w_h == 0.0) if gross else np.zeros(len(w_h), bool),
        (w_o == 0.0) if gross else np.zeros(len(w_o), bool),
        w_h,
        w_o,
    )
