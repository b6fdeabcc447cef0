"""Levenberg–Marquardt on SE(3) for the correction graph, in O(n) per iteration.

Unknowns are ordered frame by frame, block ``i = [dH_i, dO_i]`` (12 values), the grasps last.
Unary and ternary edges fill the diagonal blocks; binary edges couple block ``i`` to ``i + 1``,
and only hand to hand and object to object, so the frame part ``A`` of the normal equations is
banded with 17 sub-diagonals. The few grasp unknowns are eliminated by a Schur complement:

    [A  B] [x]   [a]
    [B' C] [g] = [c],   S = C - B' A^-1 B,  g = S^-1 (c - B' A^-1 a),  x = A^-1 (a - B g)

with ``A`` factored once per iteration by LAPACK's banded Cholesky (``scipy.linalg``).
Levenberg–Marquardt damping (Marquardt's scaling of the diagonal) is added to the whole system
before the elimination.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve, cho_solve_banded, cholesky_banded

from demo2robot.correct.problem import CorrectionProblem
from demo2robot.se3 import SE3, right_jacobian_inv

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: sub-diagonals of the frame block of the normal equations (see module docstring)
BANDWIDTH = 17
_BLOCK = 12


@dataclass(frozen=True)
class SolverOptions:
    """Options of the Levenberg–Marquardt solver.

    Attributes
    ----------
    max_iterations : int
        Upper bound on accepted plus rejected steps.
    relative_tolerance : float
        Stop when an accepted step lowers the cost by less than this fraction.
    absolute_tolerance : float
        Stop when the cost is below this.
    initial_lambda : float
        Initial damping (relative to the diagonal of the normal equations).
    lambda_factor : float
        Damping is divided by this after an accepted step and multiplied after a rejected one.
    min_diagonal : float
        Floor of the diagonal used for Marquardt's scaling.
    """

    max_iterations: int = 50
    relative_tolerance: float = 1e-10
    absolute_tolerance: float = 1e-12
    initial_lambda: float = 1e-9
    lambda_factor: float = 10.0
    min_diagonal: float = 1e-6


@dataclass(frozen=True)
class SolverSummary:
    """What the solver did.

    Attributes
    ----------
    iterations : int
        Steps tried (accepted and rejected).
    accepted : int
        Steps accepted.
    initial_cost, final_cost : float
        ``1/2 sum |L e|^2`` before and after.
    converged : bool
        A tolerance was met (rather than ``max_iterations``).
    seconds : float
        Wall time of the solve.
    costs : tuple of float
        Cost after each accepted step, starting with the initial one.
    """

    iterations: int
    accepted: int
    initial_cost: float
    final_cost: float
    converged: bool
    seconds: float
    costs: tuple[float, ...] = field(repr=False, default=())

    def __str__(self) -> str:
        state = "converged" if self.converged else "stopped at max_iterations"
        return (
            f"LM: {self.iterations} iterations ({self.accepted} accepted), cost "
            f"{self.initial_cost:.6g} -> {self.final_cost:.6g}, {state}, {self.seconds:.3f} s"
        )


@dataclass(frozen=True, eq=False)
class State:
    """Vertex values: hand and object poses (n each) and grasps (k)."""

    hand: SE3
    obj: SE3
    grasp: SE3


@dataclass(eq=False)
class _Linearization:
    cost: float
    D: FloatArray  # (n, 12, 12) diagonal blocks
    Lh: FloatArray  # (n-1, 6, 6) hand block (i+1, i)
    Lo: FloatArray  # (n-1, 6, 6) object block (i+1, i)
    B: FloatArray  # (m_g, 12, 6) frame-grasp blocks of the ternary edges
    C: FloatArray  # (k, 6, 6)
    bx: FloatArray  # (n, 12) gradient J^T r of the frames
    bg: FloatArray  # (k, 6)


def _wt(J: FloatArray) -> FloatArray:
    return np.swapaxes(J, -1, -2)


def _whitened(sqrt_info: FloatArray, E: SE3) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``r = L e``, ``L Jr^-1(e)`` and ``e`` for error poses ``E``."""
    e = E.log()
    r = np.einsum("mij,mj->mi", sqrt_info, e)
    return r, sqrt_info @ right_jacobian_inv(e), e


def _unary_cost(problem_edges, X: SE3) -> float:
    E = problem_edges.measurement.inv() @ X[problem_edges.index]
    r = np.einsum("mij,mj->mi", problem_edges.sqrt_info, E.log())
    return float(np.einsum("mi,mi->", r, r))


def evaluate_cost(problem: CorrectionProblem, state: State) -> float:
    """``1/2 sum |L e|^2`` over all edges."""
    total = 0.0
    for u, X in ((problem.hand_prior, state.hand), (problem.object_prior, state.obj)):
        if len(u.index):
            total += _unary_cost(u, X)
    for c, X in ((problem.hand_smooth, state.hand), (problem.object_smooth, state.obj)):
        if len(c.measurement):
            E = c.measurement.inv() @ (X[:-1].inv() @ X[1:])
            r = np.einsum("mij,mj->mi", c.sqrt_info, E.log())
            total += float(np.einsum("mi,mi->", r, r))
    g = problem.grasp_edges
    if len(g.index):
        E = state.grasp[g.segment].inv() @ (state.obj[g.index].inv() @ state.hand[g.index])
        r = np.einsum("mij,mj->mi", g.sqrt_info, E.log())
        total += float(np.einsum("mi,mi->", r, r))
    return 0.5 * total


def linearize(problem: CorrectionProblem, state: State) -> _Linearization:
    """Cost, normal-equation blocks and gradient at ``state``."""
    n, k = problem.n_frames, problem.n_grasps
    D = np.zeros((n, _BLOCK, _BLOCK))
    bx = np.zeros((n, _BLOCK))
    cost = 0.0
    H, O = state.hand, state.obj

    # unary edges
    for u, X, sl in ((problem.hand_prior, H, slice(0, 6)), (problem.object_prior, O, slice(6, 12))):
        if not len(u.index):
            continue
        r, J, _ = _whitened(u.sqrt_info, u.measurement.inv() @ X[u.index])
        JT = _wt(J)
        D[u.index, sl, sl] += JT @ J
        bx[u.index, sl] += np.einsum("mji,mj->mi", J, r)
        cost += float(np.einsum("mi,mi->", r, r))

    # binary edges along each chain
    L_blocks = []
    for c, X, sl in (
        (problem.hand_smooth, H, slice(0, 6)),
        (problem.object_smooth, O, slice(6, 12)),
    ):
        if n < 2:
            L_blocks.append(np.zeros((0, 6, 6)))
            continue
        Xi, Xj = X[:-1], X[1:]
        rel = Xi.inv() @ Xj
        r, Jj, _ = _whitened(c.sqrt_info, c.measurement.inv() @ rel)
        Ji = -Jj @ rel.inv().adjoint()
        JiT, JjT = _wt(Ji), _wt(Jj)
        D[:-1, sl, sl] += JiT @ Ji
        D[1:, sl, sl] += JjT @ Jj
        L_blocks.append(JjT @ Ji)
        bx[:-1, sl] += np.einsum("mij,mj->mi", JiT, r)
        bx[1:, sl] += np.einsum("mij,mj->mi", JjT, r)
        cost += float(np.einsum("mi,mi->", r, r))

    # ternary grasp edges
    g = problem.grasp_edges
    C = np.zeros((k, 6, 6))
    bg = np.zeros((k, 6))
    B = np.zeros((len(g.index), _BLOCK, 6))
    if len(g.index):
        Hi, Oi = H[g.index], O[g.index]
        rel = Oi.inv() @ Hi
        E = state.grasp[g.segment].inv() @ rel
        r, JH, _ = _whitened(g.sqrt_info, E)
        JO = -JH @ rel.inv().adjoint()
        JG = -JH @ E.inv().adjoint()
        J = np.concatenate([JH, JO], axis=2)  # (m, 6, 12)
        JT = _wt(J)
        D[g.index] += JT @ J
        bx[g.index] += np.einsum("mij,mj->mi", JT, r)
        B[:] = JT @ JG
        JGT = _wt(JG)
        CG = JGT @ JG
        rG = np.einsum("mij,mj->mi", JGT, r)
        for s in range(k):
            sel = g.segment == s
            C[s] = CG[sel].sum(axis=0)
            bg[s] = rG[sel].sum(axis=0)
        cost += float(np.einsum("mi,mi->", r, r))
    return _Linearization(0.5 * cost, D, L_blocks[0], L_blocks[1], B, C, bx, bg)


class _BandIndex:
    """Flat index maps from the (n, 12, 12) / (n-1, 6, 6) blocks into LAPACK's lower band."""

    def __init__(self, n: int):
        N = _BLOCK * n
        self.N = N
        rr, cc = np.tril_indices(_BLOCK)
        i = np.arange(n)[:, None]
        self.diag_src = (i * _BLOCK * _BLOCK + rr * _BLOCK + cc).ravel()
        self.diag_dst = ((rr - cc) * N + (i * _BLOCK + cc)).ravel()
        r6 = np.repeat(np.arange(6), 6)
        c6 = np.tile(np.arange(6), 6)
        j = np.arange(n - 1)[:, None]
        self.off_src = (j * 36 + r6 * 6 + c6).ravel()
        self.off_dst_h = ((_BLOCK + r6 - c6) * N + (j * _BLOCK + c6)).ravel()
        self.off_dst_o = ((_BLOCK + r6 - c6) * N + (j * _BLOCK + 6 + c6)).ravel()

    def assemble(self, lin: _Linearization, diag: FloatArray) -> FloatArray:
        flat = np.zeros((BANDWIDTH + 1) * self.N)
        flat[self.diag_dst] = lin.D.reshape(-1)[self.diag_src]
        if len(lin.Lh):
            flat[self.off_dst_h] = lin.Lh.reshape(-1)[self.off_src]
            flat[self.off_dst_o] = lin.Lo.reshape(-1)[self.off_src]
        ab = flat.reshape(BANDWIDTH + 1, self.N)
        ab[0] = diag
        return ab


def solve_normal_equations(
    problem: CorrectionProblem,
    lin: _Linearization,
    band: _BandIndex,
    lam: float,
    min_diagonal: float,
) -> tuple[FloatArray, FloatArray]:
    """Solve the damped normal equations ``(J'J + lam diag(J'J)) d = -J'r``.

    Returns
    -------
    dx : ndarray, shape (n, 12)
    dg : ndarray, shape (k, 6)

    Raises
    ------
    numpy.linalg.LinAlgError
        If the damped system is not positive definite.
    """
    n, k = problem.n_frames, problem.n_grasps
    d = np.einsum("nii->ni", lin.D).reshape(-1)
    ab = band.assemble(lin, d + lam * np.maximum(d, min_diagonal))
    cb = cholesky_banded(ab, lower=True, check_finite=False)
    rhs = -lin.bx.reshape(-1)
    if k == 0:
        return cho_solve_banded((cb, True), rhs, check_finite=False).reshape(n, _BLOCK), np.zeros(
            (0, 6)
        )
    g = problem.grasp_edges
    Bblocks = np.zeros((n, _BLOCK, 6 * k))
    for s in range(k):
        sel = g.segment == s
        Bblocks[g.index[sel], :, 6 * s : 6 * s + 6] = lin.B[sel]
    Bfull = Bblocks.reshape(band.N, 6 * k)
    Y = cho_solve_banded((cb, True), np.column_stack([rhs, Bfull]), check_finite=False)
    C = np.zeros((6 * k, 6 * k))
    for s in range(k):
        blk = lin.C[s]
        dC = np.diag(blk)
        C[6 * s : 6 * s + 6, 6 * s : 6 * s + 6] = blk + np.diag(lam * np.maximum(dC, min_diagonal))
    S = C - Bfull.T @ Y[:, 1:]
    rhs_g = -lin.bg.reshape(-1) - Bfull.T @ Y[:, 0]
    dg = cho_solve(cho_factor(S, check_finite=False), rhs_g, check_finite=False)
    dx = Y[:, 0] - Y[:, 1:] @ dg
    return dx.reshape(n, _BLOCK), dg.reshape(k, 6)


def retract(state: State, dx: FloatArray, dg: FloatArray) -> State:
    """``X . Exp(delta)`` for every vertex."""
    return State(
        state.hand @ SE3.exp(dx[:, :6]),
        state.obj @ SE3.exp(dx[:, 6:]),
        state.grasp @ SE3.exp(dg) if len(dg) else state.grasp,
    )


def solve(
    problem: CorrectionProblem, options: SolverOptions | None = None
) -> tuple[State, SolverSummary]:
    """Minimise the graph's cost by Levenberg–Marquardt, starting at its initial values.

    Parameters
    ----------
    problem : CorrectionProblem
    options : SolverOptions, optional

    Returns
    -------
    state : State
        The optimum.
    summary : SolverSummary
    """
    opt = options or SolverOptions()
    t0 = time.perf_counter()
    band = _BandIndex(problem.n_frames)
    state = State(problem.hand, problem.obj, problem.grasp)
    lin = linearize(problem, state)
    costs = [lin.cost]
    lam = opt.initial_lambda
    iterations = accepted = 0
    converged = lin.cost <= opt.absolute_tolerance
    while not converged and iterations < opt.max_iterations:
        iterations += 1
        try:
            dx, dg = solve_normal_equations(problem, lin, band, lam, opt.min_diagonal)
        except (LinAlgError, np.linalg.LinAlgError):
            lam *= opt.lambda_factor
            log.debug("LM: system not positive definite, lambda -> %.3g", lam)
            continue
        candidate = retract(state, dx, dg)
        new = linearize(problem, candidate)
        log.debug(
            "LM iteration %d: cost %.9g -> %.9g (lambda %.3g)", iterations, lin.cost, new.cost, lam
        )
        if new.cost <= lin.cost:
            decrease = lin.cost - new.cost
            state, lin = candidate, new
            accepted += 1
            costs.append(lin.cost)
            lam = max(lam / opt.lambda_factor, 1e-12)
            if decrease <= opt.relative_tolerance * costs[-2] or lin.cost <= opt.absolute_tolerance:
                converged = True
        else:
            if new.cost - lin.cost <= opt.relative_tolerance * lin.cost:
                converged = True  # a rounding-level increase: at the optimum to precision
                continue
            lam *= opt.lambda_factor
            if lam > 1e12:
                converged = True  # no further decrease possible: at the optimum to precision
    summary = SolverSummary(
        iterations=iterations,
        accepted=accepted,
        initial_cost=costs[0],
        final_cost=lin.cost,
        converged=converged,
        seconds=time.perf_counter() - t0,
        costs=tuple(costs),
    )
    log.info("%s", summary)
    return state, summary
