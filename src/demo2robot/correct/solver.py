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
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.lapack import dpbtrf, dtbtrs

from demo2robot.correct.problem import CorrectionProblem
from demo2robot.se3 import SE3, _cross, ad, hat, right_jacobian_inv_transpose_apply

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
        Linear systems solved (steps accepted, rejected, and the last one whose predicted
        decrease was below the tolerance).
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
    """Cost, normal-equation blocks and gradient at one state.

    Frame ``i``'s 12 x 12 diagonal block is ``[[DH, DOH^T], [DOH, DO]]``; ``LH[i]`` and
    ``LO[i]`` are the hand and object blocks of rows ``i + 1``, columns ``i``.
    """

    cost: float
    DH: FloatArray  # (n, 6, 6)
    DO: FloatArray  # (n, 6, 6)
    DOH: FloatArray  # (n, 6, 6) object rows, hand columns
    LH: FloatArray  # (n-1, 6, 6)
    LO: FloatArray  # (n-1, 6, 6)
    B: FloatArray  # (m_g, 12, 6) frame-grasp blocks of the ternary edges
    C: FloatArray  # (k, 6, 6)
    bx: FloatArray  # (n, 12) gradient J^T r of the frames
    bg: FloatArray  # (k, 6)


def _t(J: FloatArray) -> FloatArray:
    return np.swapaxes(J, -1, -2)


def _residuals(sqrt_info: FloatArray, E: SE3) -> tuple[FloatArray, FloatArray]:
    """Error vectors ``e = Log(E)`` and whitened residuals ``r = L e``, each (m, 6)."""
    e = E.log()
    return e, np.einsum("mij,mj->mi", sqrt_info, e)


def _edge_terms(sqrt_info: FloatArray, E: SE3) -> tuple[float, FloatArray, FloatArray]:
    """Squared norm, Jacobian for the normal matrix and exact gradient of edges with error E.

    The gradient ``Jr^-T(e) L^T r`` with respect to a right perturbation of ``E`` is exact, so
    the solver converges to the true optimum. The normal matrix uses ``L (I + ad(e)/2)``, the
    inverse Jacobian to first order: its error is O(|e|^2), of the order that Gauss–Newton
    neglects anyway, and it costs a fifth of the exact one.
    """
    e, r = _residuals(sqrt_info, E)
    J = sqrt_info + 0.5 * (sqrt_info @ ad(e))
    g = right_jacobian_inv_transpose_apply(e, np.einsum("mji,mj->mi", sqrt_info, r))
    return float(np.einsum("mi,mi->", r, r)), J, g


def _times_adjoint_inv(J: FloatArray, T: SE3) -> FloatArray:
    """``J @ Ad(T^-1)`` for (m, 6, 6) ``J``: ``[J1 R^T, J2 R^T - J1 R^T hat(t)]``."""
    Rt = _t(T.rotation)
    X = J[:, :, :3] @ Rt
    return np.concatenate([X, J[:, :, 3:] @ Rt - X @ hat(T.translation)], axis=2)


def _adjoint_inv_transpose_apply(T: SE3, u: FloatArray) -> FloatArray:
    """``Ad(T^-1)^T u`` for each row: ``[R u1, R u2 + t x (R u1)]``."""
    Ru1 = np.einsum("mij,mj->mi", T.rotation, u[:, :3])
    Ru2 = np.einsum("mij,mj->mi", T.rotation, u[:, 3:])
    return np.concatenate([Ru1, Ru2 + _cross(T.translation, Ru1)], axis=1)


def evaluate_cost(problem: CorrectionProblem, state: State) -> float:
    """``1/2 sum |L e|^2`` over all edges."""
    total = 0.0
    for u, X in ((problem.hand_prior, state.hand), (problem.object_prior, state.obj)):
        if len(u.index):
            _, r = _residuals(u.sqrt_info, u.measurement.inv() @ X[u.index])
            total += float(np.einsum("mi,mi->", r, r))
    for c, X in ((problem.hand_smooth, state.hand), (problem.object_smooth, state.obj)):
        if len(c.measurement):
            _, r = _residuals(c.sqrt_info, c.measurement.inv() @ (X[:-1].inv() @ X[1:]))
            total += float(np.einsum("mi,mi->", r, r))
    g = problem.grasp_edges
    if len(g.index):
        E = state.grasp[g.segment].inv() @ (state.obj[g.index].inv() @ state.hand[g.index])
        _, r = _residuals(g.sqrt_info, E)
        total += float(np.einsum("mi,mi->", r, r))
    return 0.5 * total


def linearize(problem: CorrectionProblem, state: State) -> _Linearization:
    """Cost, normal-equation blocks and gradient at ``state``."""
    n, k = problem.n_frames, problem.n_grasps
    DH, DO, DOH = np.zeros((n, 6, 6)), np.zeros((n, 6, 6)), np.zeros((n, 6, 6))
    bH, bO = np.zeros((n, 6)), np.zeros((n, 6))
    cost = 0.0
    H, O = state.hand, state.obj

    # unary edges (eq. 1): d e / d X = Jr^-1(e)
    for u, X, D, b in ((problem.hand_prior, H, DH, bH), (problem.object_prior, O, DO, bO)):
        if len(u.index):
            c, J, g = _edge_terms(u.sqrt_info, u.measurement.inv() @ X[u.index])
            D[u.index] += _t(J) @ J
            b[u.index] += g
            cost += c

    # binary edges (eq. 2) between consecutive poses: X_j: Jr^-1(e), X_i: -Jr^-1(e) Ad(X_j^-1 X_i)
    Ls = []
    chains = ((problem.hand_smooth, H, DH, bH), (problem.object_smooth, O, DO, bO))
    for ch, X, D, b in chains:
        if n < 2:
            Ls.append(np.zeros((0, 6, 6)))
            continue
        rel = X[:-1].inv() @ X[1:]
        c, Jj, g = _edge_terms(ch.sqrt_info, ch.measurement.inv() @ rel)
        Ji = -_times_adjoint_inv(Jj, rel)
        JjT = _t(Jj)
        D[:-1] += _t(Ji) @ Ji
        D[1:] += JjT @ Jj
        Ls.append(JjT @ Ji)
        b[1:] += g
        b[:-1] -= _adjoint_inv_transpose_apply(rel, g)
        cost += c

    # ternary edges (eq. 3): H: Jr^-1(e), O: -Jr^-1(e) Ad(H^-1 O), G: -Jr^-1(e) Ad(E^-1)
    ge = problem.grasp_edges
    C = np.zeros((k, 6, 6))
    bg = np.zeros((k, 6))
    B = np.zeros((len(ge.index), 12, 6))
    if len(ge.index):
        idx = ge.index
        rel = O[idx].inv() @ H[idx]
        E = state.grasp[ge.segment].inv() @ rel
        c, JH, g = _edge_terms(ge.sqrt_info, E)
        JO = -_times_adjoint_inv(JH, rel)
        JG = -_times_adjoint_inv(JH, E)
        JHT, JOT = _t(JH), _t(JO)
        DH[idx] += JHT @ JH
        DO[idx] += JOT @ JO
        DOH[idx] += JOT @ JH
        B[:, :6] = JHT @ JG
        B[:, 6:] = JOT @ JG
        bH[idx] += g
        bO[idx] -= _adjoint_inv_transpose_apply(rel, g)
        CG = _t(JG) @ JG
        gG = -_adjoint_inv_transpose_apply(E, g)
        for s in range(k):
            sel = ge.segment == s
            C[s] = CG[sel].sum(axis=0)
            bg[s] = gG[sel].sum(axis=0)
        cost += c
    return _Linearization(
        0.5 * cost, DH, DO, DOH, Ls[0], Ls[1], B, C, np.concatenate([bH, bO], axis=1), bg
    )


class _BandIndex:
    """Flat index maps from the 6 x 6 blocks into LAPACK's lower band storage.

    The band is kept in Fortran order, ``ab[d, j] = A[j + d, j]`` at flat position
    ``d + (BANDWIDTH + 1) * j``, so that LAPACK uses it without a copy.
    """

    def __init__(self, n: int):
        self.N = _BLOCK * n
        ld = BANDWIDTH + 1
        r6, c6 = np.repeat(np.arange(6), 6), np.tile(np.arange(6), 6)
        low = r6 >= c6
        i = np.arange(n)[:, None]
        src_low = (i * 36 + r6[low] * 6 + c6[low]).ravel()
        src_all = (i * 36 + r6 * 6 + c6).ravel()

        def dst(row0: int, col0: int, rr: np.ndarray, cc: np.ndarray, blocks: np.ndarray):
            rows = blocks * _BLOCK + row0 + rr
            cols = i[: len(blocks)] * _BLOCK + col0 + cc
            return ((rows - cols) + ld * cols).ravel()

        self.src_low, self.src_all = src_low, src_all
        self.dst_h = dst(0, 0, r6[low], c6[low], i)
        self.dst_o = dst(6, 6, r6[low], c6[low], i)
        self.dst_oh = dst(6, 0, r6, c6, i)
        j = i[:-1]
        self.src_off = src_all[: 36 * (n - 1)]
        self.dst_lh = dst(0, 0, r6, c6, j + 1)
        self.dst_lo = dst(6, 6, r6, c6, j + 1)

    def assemble(self, lin: _Linearization, diagonal: FloatArray) -> FloatArray:
        """The band of the frame block, with ``diagonal`` (N,) on its main diagonal."""
        flat = np.zeros((BANDWIDTH + 1) * self.N)
        flat[self.dst_h] = lin.DH.reshape(-1)[self.src_low]
        flat[self.dst_o] = lin.DO.reshape(-1)[self.src_low]
        flat[self.dst_oh] = lin.DOH.reshape(-1)[self.src_all]
        if len(lin.LH):
            flat[self.dst_lh] = lin.LH.reshape(-1)[self.src_off]
            flat[self.dst_lo] = lin.LO.reshape(-1)[self.src_off]
        ab = flat.reshape((BANDWIDTH + 1, self.N), order="F")
        ab[0] = diagonal
        return ab


def _frame_diagonal(lin: _Linearization) -> FloatArray:
    dh = np.einsum("nii->ni", lin.DH)
    do = np.einsum("nii->ni", lin.DO)
    return np.concatenate([dh, do], axis=1).reshape(-1)


def _tbtrs(cb: FloatArray, rhs: FloatArray, trans: str) -> FloatArray:
    x, info = dtbtrs(cb, rhs, uplo="L", trans=trans)
    if info != 0:
        raise np.linalg.LinAlgError(f"banded triangular solve failed (info {info})")
    return np.asarray(x)


def solve_normal_equations(
    problem: CorrectionProblem,
    lin: _Linearization,
    band: _BandIndex,
    lam: float,
    min_diagonal: float,
) -> tuple[FloatArray, FloatArray]:
    """Solve the damped normal equations ``(J'J + lam diag(J'J)) d = -J'r``.

    With ``A = L L'`` (banded Cholesky) and ``W = L^-1 B``: ``S = C - W'W``,
    ``g = S^-1 (c - W' w)`` with ``w = L^-1 a``, and ``x = L^-T (w - W g)``. ``B``'s columns of
    grasp ``s`` are zero above the segment's first frame, so ``W``'s are too, and the forward
    substitution for them starts there.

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
    N = band.N
    d = _frame_diagonal(lin)
    ab = band.assemble(lin, d + lam * np.maximum(d, min_diagonal))
    cb, info = dpbtrf(ab, lower=1, overwrite_ab=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"normal equations not positive definite (info {info})")
    w = _tbtrs(cb, -lin.bx.reshape(N, 1), "N")[:, 0]
    if k == 0:
        return _tbtrs(cb, w[:, None], "T")[:, 0].reshape(n, _BLOCK), np.zeros((0, 6))
    ge = problem.grasp_edges
    starts, W = [], []
    for s in range(k):
        sel = ge.segment == s
        first = int(ge.index[sel].min())
        rows = np.zeros((n - first, _BLOCK, 6))
        rows[ge.index[sel] - first] = lin.B[sel]
        r0 = first * _BLOCK
        W.append(_tbtrs(cb[:, r0:], np.asfortranarray(rows.reshape(-1, 6)), "N"))
        starts.append(r0)
    S = np.zeros((6 * k, 6 * k))
    rhs_g = -lin.bg.reshape(-1)
    for s in range(k):
        blk = lin.C[s]
        S[6 * s : 6 * s + 6, 6 * s : 6 * s + 6] = blk + np.diag(
            lam * np.maximum(np.diag(blk), min_diagonal)
        )
        rhs_g[6 * s : 6 * s + 6] -= W[s].T @ w[starts[s] :]
        for t in range(s + 1):
            r0 = max(starts[s], starts[t])
            Sst = W[s][r0 - starts[s] :].T @ W[t][r0 - starts[t] :]
            S[6 * s : 6 * s + 6, 6 * t : 6 * t + 6] -= Sst
            if t != s:
                S[6 * t : 6 * t + 6, 6 * s : 6 * s + 6] -= Sst.T
    dg = cho_solve(cho_factor(S, check_finite=False), rhs_g, check_finite=False)
    v = w.copy()
    for s in range(k):
        v[starts[s] :] -= W[s] @ dg[6 * s : 6 * s + 6]
    dx = _tbtrs(cb, v[:, None], "T")[:, 0]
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
        # the Gauss-Newton model's decrease, -g'd/2 (exact for lambda -> 0): once it is below
        # the tolerance, the step is not worth evaluating
        predicted = -0.5 * (float(lin.bx.ravel() @ dx.ravel()) + float(lin.bg.ravel() @ dg.ravel()))
        if predicted <= opt.relative_tolerance * lin.cost:
            converged = True
            break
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
