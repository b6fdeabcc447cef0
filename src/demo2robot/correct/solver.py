"""Levenberg–Marquardt on SE(3) for the correction graph, in O(n) per iteration.

Unknowns are ordered frame by frame, block ``i = [dH_i, dO_i]`` (12 values), the grasps last.
Unary and ternary edges fill the diagonal blocks; binary edges couple block ``i`` to ``i + 1``,
and only hand to hand and object to object, so the frame part ``A`` of the normal equations is
banded with 17 sub-diagonals. The few grasp unknowns are eliminated by a Schur complement:

    [A  B] [x]   [a]
    [B' C] [g] = [c],   S = C - B' A^-1 B,  g = S^-1 (c - B' A^-1 a),  x = A^-1 (a - B g)

with ``A`` factored by LAPACK's banded Cholesky (``scipy.linalg.lapack.dpbtrf``). Grasp ``s``
couples only to its segment's frames, so its columns of ``L^-1 B`` are zero above the segment
and decay below it: they are followed only as far as they are non-zero.

Levenberg–Marquardt damping (Marquardt's scaling of the diagonal) is added to the whole system
before the elimination. The gradient is exact; the normal matrix uses the first-order inverse
Jacobian, and after ``SolverOptions.fresh_steps`` accepted steps its factor is reused while the
steps keep their promise. Neither changes the optimum, only the way to it.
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
from demo2robot.se3 import SE3, ad, cross3, hat, right_jacobian_inv_transpose_apply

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
    fresh_steps : int
        The normal matrix is built and factored anew for the first ``fresh_steps`` accepted
        steps; after that its factor is reused while the steps decrease the cost by at least
        half the predicted amount (the gradient is always exact).
    """

    max_iterations: int = 50
    relative_tolerance: float = 1e-10
    absolute_tolerance: float = 1e-12
    initial_lambda: float = 1e-9
    lambda_factor: float = 10.0
    min_diagonal: float = 1e-6
    fresh_steps: int = 2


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


@dataclass(frozen=True, eq=False)
class _Edges:
    """All edges of a problem, concatenated, ready for evaluation.

    Vertices are numbered ``0 .. n-1`` for the hand poses and ``n .. 2n-1`` for the object
    poses; grasps separately. The binary edges join every vertex to the next, ``2n - 1`` of
    them, so that they are evaluated on slices: the one from the last hand pose to the first
    object pose has zero information. All edges' square-root information is stacked in the
    order unary (``mu``), binary (``2n - 1``), ternary (``mg``).
    """

    n: int
    k: int
    u_index: NDArray[np.intp]  # (mu,) vertex of each unary edge
    u_inv: SE3  # Z^-1
    b_inv: SE3  # (2n - 1) Z^-1
    g_frame: NDArray[np.intp]  # (mg,) frame of each ternary edge
    g_segment: NDArray[np.intp]
    g_first: tuple[int, ...]  # first frame of each grasp's edges
    sqrt_info: FloatArray  # (mu + 2n - 1 + mg, 6, 6)
    #: the diagonals of ``sqrt_info`` (m, 6) when all of them are diagonal, else None: then
    #: whitening is a product of arrays rather than of matrices
    sqrt_diag: FloatArray | None

    @property
    def sections(self) -> tuple[slice, slice, slice]:
        mu, mb = len(self.u_index), 2 * self.n - 1
        return slice(0, mu), slice(mu, mu + mb), slice(mu + mb, mu + mb + len(self.g_frame))


def _prepare(problem: CorrectionProblem) -> _Edges:
    n, k = problem.n_frames, problem.n_grasps
    hp, op = problem.hand_prior, problem.object_prior
    hs, os_ = problem.hand_smooth, problem.object_smooth
    ge = problem.grasp_edges
    first = tuple(int(ge.index[ge.segment == s].min()) for s in range(k))
    L = np.concatenate(
        [hp.sqrt_info, op.sqrt_info, hs.sqrt_info, np.zeros((1, 6, 6)), os_.sqrt_info, ge.sqrt_info]
    )
    diag = np.einsum("mii->mi", L)
    off_diagonal = L.copy()
    off_diagonal[:, np.arange(6), np.arange(6)] = 0.0
    return _Edges(
        n=n,
        k=k,
        u_index=np.concatenate([hp.index, n + op.index]).astype(np.intp),
        u_inv=SE3.concatenate([hp.measurement, op.measurement]).inv(),
        b_inv=SE3.concatenate([hs.measurement, SE3.identity(1), os_.measurement]).inv(),
        g_frame=ge.index.astype(np.intp),
        g_segment=ge.segment.astype(np.intp),
        g_first=first,
        sqrt_info=L,
        sqrt_diag=None if np.any(off_diagonal) else np.ascontiguousarray(diag),
    )


def _whiten(edges: _Edges, e: FloatArray) -> FloatArray:
    """``L e`` per edge."""
    if edges.sqrt_diag is not None:
        return edges.sqrt_diag * e
    return np.einsum("mij,mj->mi", edges.sqrt_info, e)


def _whiten_t(edges: _Edges, r: FloatArray) -> FloatArray:
    """``L' r`` per edge."""
    if edges.sqrt_diag is not None:
        return edges.sqrt_diag * r
    return np.einsum("mji,mj->mi", edges.sqrt_info, r)


@dataclass(eq=False)
class _Residuals:
    """Errors of every edge at one state, and the relative poses their Jacobians need."""

    cost: float
    e: FloatArray  # (m, 6)
    r: FloatArray  # (m, 6) whitened
    #: X_i^-1 X_{i+1} of the binary edges, then O^-1 H and G^-1 O^-1 H of the ternary ones:
    #: the T of the Jacobians -Jr^-1(e) Ad(T^-1) of X_i, O and G
    others: SE3


def _evaluate(edges: _Edges, X: SE3, G: SE3) -> _Residuals:
    n = edges.n
    Eu = edges.u_inv @ X[edges.u_index]
    rel_b = X[:-1].inv() @ X[1:]
    Eb = edges.b_inv @ rel_b
    f = edges.g_frame
    rel_g = X[n + f].inv() @ X[f]
    Eg = G[edges.g_segment].inv() @ rel_g
    e = SE3.concatenate([Eu, Eb, Eg]).log()
    r = _whiten(edges, e)
    others = SE3.concatenate([rel_b, rel_g, Eg])
    return _Residuals(0.5 * float(np.einsum("mi,mi->", r, r)), e, r, others)


@dataclass(eq=False)
class _Linearization:
    """Cost, normal-equation blocks and gradient at one state.

    ``big[i]`` (29 x 12) holds the columns of frame ``i`` of the frame block ``A``: rows 0-11
    the diagonal block, rows 12-23 the block of frame ``i + 1`` below it, rows 24-28 zero
    padding, so that LAPACK's band is a strided view of it (see :func:`_band`).
    """

    cost: float
    big: FloatArray  # (n, 29, 12)
    B: FloatArray  # (mg, 12, 6) frame-grasp blocks of the ternary edges
    C: FloatArray  # (k, 6, 6)
    gx: FloatArray  # (2n, 6) gradient J^T r of the hand (first n) and object poses
    bg: FloatArray  # (k, 6)

    @property
    def bx(self) -> FloatArray:
        """Gradient of the frames, (n, 12): ``[hand, object]`` per frame."""
        return _per_frame(self.gx)


def _t(J: FloatArray) -> FloatArray:
    """Transposes of a stack of matrices, contiguous: numpy's matmul on a transposed view is
    several times slower than a copy followed by the product."""
    return np.ascontiguousarray(np.swapaxes(J, -1, -2))


def _times_adjoint_inv(J: FloatArray, T: SE3) -> FloatArray:
    """``J @ Ad(T^-1)`` for (m, 6, 6) ``J``: ``[J1 R^T, J2 R^T - J1 R^T hat(t)]``."""
    Rt = _t(T.rotation)
    X = J[:, :, :3] @ Rt
    return np.concatenate([X, J[:, :, 3:] @ Rt - X @ hat(T.translation)], axis=2)


def _adjoint_inv_transpose_apply(T: SE3, u: FloatArray) -> FloatArray:
    """``Ad(T^-1)^T u`` for each row: ``[R u1, R u2 + t x (R u1)]``."""
    Ru1 = np.einsum("mij,mj->mi", T.rotation, u[:, :3])
    Ru2 = np.einsum("mij,mj->mi", T.rotation, u[:, 3:])
    t_x_Ru1 = cross3(np.ascontiguousarray(T.translation.T), np.ascontiguousarray(Ru1.T)).T
    return np.concatenate([Ru1, Ru2 + t_x_Ru1], axis=1)


def _vertices(state: State) -> SE3:
    return SE3.concatenate([state.hand, state.obj])


def evaluate_cost(problem: CorrectionProblem, state: State) -> float:
    """``1/2 sum |L e|^2`` over all edges."""
    return _evaluate(_prepare(problem), _vertices(state), state.grasp).cost


def _per_frame(v: FloatArray) -> FloatArray:
    """Vertex rows (2n, 6), hands then objects, as frame rows (n, 12) ``[hand, object]``."""
    n = len(v) // 2
    return np.concatenate([v[:n], v[n:]], axis=1)


def _per_vertex(x: FloatArray) -> FloatArray:
    """Frame rows (n, 12) as vertex rows (2n, 6): the inverse of :func:`_per_frame`."""
    return np.concatenate([x[:, :6], x[:, 6:]])


def _gradient(edges: _Edges, res: _Residuals) -> tuple[FloatArray, FloatArray]:
    """The exact gradient ``J^T r`` of the vertices (2n, 6) and of the grasps (k, 6).

    Every edge's error ``e`` has the derivative ``Jr^-1(e)`` with respect to a right
    perturbation of its error pose; the vertices' derivatives follow by the adjoint:

    * unary (eq. 1), ``Log(Z^-1 X)``: ``Jr^-1(e)``;
    * binary (eq. 2), ``Log(Z^-1 X_i^-1 X_j)``: ``X_j``: ``Jr^-1(e)``,
      ``X_i``: ``-Jr^-1(e) Ad(X_j^-1 X_i)``;
    * ternary (eq. 3), ``Log(G^-1 O^-1 H)``: ``H``: ``Jr^-1(e)``, ``O``:
      ``-Jr^-1(e) Ad(H^-1 O)``, ``G``: ``-Jr^-1(e) Ad(E^-1)``.
    """
    n, k = edges.n, edges.k
    su, sb, sg = edges.sections
    mb, mg = 2 * n - 1, len(edges.g_frame)
    grad = right_jacobian_inv_transpose_apply(res.e, _whiten_t(edges, res.r))
    gg = grad[sg]
    other_g = -_adjoint_inv_transpose_apply(res.others, np.concatenate([grad[sb], gg, gg]))
    gx = np.zeros((2 * n, 6))
    gx[edges.u_index] += grad[su]
    gx[1:] += grad[sb]
    gx[:-1] += other_g[:mb]
    bg = np.zeros((k, 6))
    if mg:
        f = edges.g_frame
        gx[f] += gg
        gx[n + f] += other_g[mb : mb + mg]
        gG = other_g[mb + mg :]
        for s in range(k):
            bg[s] = gG[edges.g_segment == s].sum(axis=0)
    return gx, bg


def _linearize(edges: _Edges, res: _Residuals) -> _Linearization:
    """Normal-equation blocks and gradient from the residuals of :func:`_evaluate`.

    The gradient is exact (:func:`_gradient`), so the solver converges to the true optimum.
    The normal matrix uses ``L (I + ad(e)/2)``, the inverse Jacobian ``Jr^-1(e)`` to first
    order: its error is O(|e|^2), of the order that Gauss–Newton neglects anyway, and it costs
    a fifth of the exact one.
    """
    n, k = edges.n, edges.k
    su, sb, sg = edges.sections
    mb, mg = 2 * n - 1, len(edges.g_frame)
    A = ad(res.e)
    gx, bg = _gradient(edges, res)
    if edges.sqrt_diag is not None:  # L (I + A/2) with L diagonal; A's diagonal is zero
        d = edges.sqrt_diag
        J = A * (0.5 * d)[:, :, None]
        J[:, np.arange(6), np.arange(6)] = d
    else:
        J = edges.sqrt_info + 0.5 * (edges.sqrt_info @ A)
    Jg = J[sg]
    other = -_times_adjoint_inv(np.concatenate([J[sb], Jg, Jg]), res.others)
    Ji, JO, JG = other[:mb], other[mb : mb + mg], other[mb + mg :]

    Dv = np.zeros((2 * n, 6, 6))  # diagonal 6x6 block of every vertex
    big = np.zeros((n, 29, 12))
    Ju = J[su]
    Dv[edges.u_index] += _t(Ju) @ Ju
    # binary: X_i = vertex i, X_j = vertex i + 1
    Jj = J[sb]
    JjT = _t(Jj)
    Dv[:-1] += _t(Ji) @ Ji
    Dv[1:] += JjT @ Jj
    off = JjT @ Ji  # block (j, i)
    big[:-1, 12:18, 0:6] = off[: n - 1]
    big[:-1, 18:24, 6:12] = off[n:]
    C = np.zeros((k, 6, 6))
    B = np.zeros((mg, 12, 6))
    if mg:
        f = edges.g_frame
        JHT, JOT = _t(Jg), _t(JO)
        Dv[f] += JHT @ Jg
        Dv[n + f] += JOT @ JO
        big[f, 6:12, 0:6] = JOT @ Jg
        B[:, :6] = JHT @ JG
        B[:, 6:] = JOT @ JG
        CG = _t(JG) @ JG
        for s in range(k):
            C[s] = CG[edges.g_segment == s].sum(axis=0)
    big[:, 0:6, 0:6] = Dv[:n]
    big[:, 6:12, 6:12] = Dv[n:]
    return _Linearization(res.cost, big, B, C, gx, bg)


def linearize(problem: CorrectionProblem, state: State) -> _Linearization:
    """Cost, normal-equation blocks and gradient at ``state``."""
    edges = _prepare(problem)
    return _linearize(edges, _evaluate(edges, _vertices(state), state.grasp))


def _band(lin: _Linearization) -> FloatArray:
    """LAPACK's lower band of ``A``, (18, 12 n), Fortran order: ``ab[d, j] = A[j + d, j]``.

    Element ``(d, 12 i + c)`` is ``big[i, c + d, c]``: a strided view, copied once.
    """
    big = lin.big
    n = big.shape[0]
    st = big.strides
    view = np.lib.stride_tricks.as_strided(
        big, shape=(n, 12, BANDWIDTH + 1), strides=(st[0], st[1] + st[2], st[1]), writeable=False
    )
    return np.ascontiguousarray(view).reshape(n * 12, BANDWIDTH + 1).T


def _tbtrs(cb: FloatArray, rhs: FloatArray, trans: str) -> FloatArray:
    x, info = dtbtrs(cb, rhs, uplo="L", trans=trans)
    if info != 0:
        raise np.linalg.LinAlgError(f"banded triangular solve failed (info {info})")
    return np.asarray(x)


#: rows added per step when following a Schur column's forward substitution past its segment
_TAIL_CHUNK = 12 * 64
#: a Schur column's tail is dropped once its last rows fall below this fraction of its peak
_TAIL_TOLERANCE = 1e-17


def _forward_local(cb: FloatArray, rhs: FloatArray, r0: int) -> FloatArray:
    """Solve ``L y = b`` for ``b`` zero outside rows ``[r0, r0 + len(rhs))``.

    ``y`` is zero above ``r0``; below the support of ``b`` it follows the homogeneous
    recurrence of the factor, which decays along the chain wherever there are observations. It
    is followed chunk by chunk until its last ``BANDWIDTH`` rows are below ``_TAIL_TOLERANCE``
    of its peak (contributions under double precision), or to the end. Returns ``y`` from row
    ``r0`` on, as far as computed.
    """
    N, b = cb.shape[1], BANDWIDTH
    end = min(r0 + len(rhs) + _TAIL_CHUNK, N)
    first = np.zeros((end - r0, rhs.shape[1]), order="F")
    first[: len(rhs)] = rhs
    parts = [_tbtrs(cb[:, r0:end], first, "N")]
    peak = float(np.abs(parts[0]).max(initial=0.0))
    jj, ii = np.meshgrid(np.arange(b), np.arange(b))
    upper = jj >= ii
    while end < N:
        last = parts[-1][-b:]
        if float(np.abs(last).max()) <= _TAIL_TOLERANCE * peak:
            break
        nxt = min(end + _TAIL_CHUNK, N)
        # coupling of rows end + i to rows end - b + j of the factor: L[end + i, end - b + j]
        M = np.where(upper, cb[np.where(upper, b + ii - jj, 0), end - b + jj], 0.0)
        rhs2 = np.zeros((nxt - end, rhs.shape[1]), order="F")
        rows = min(b, nxt - end)
        rhs2[:rows] = -(M @ last)[:rows]
        parts.append(_tbtrs(cb[:, end:nxt], rhs2, "N"))
        end = nxt
    return np.concatenate(parts) if len(parts) > 1 else parts[0]


@dataclass(eq=False)
class _Factor:
    """The damped normal matrix, factored: banded Cholesky of ``A`` and the Schur complement.

    With ``A = L L'`` and ``W = L^-1 B``: ``S = C - W'W``; for a gradient ``(a, c)`` the step
    is ``g = S^-1 (-c - W' w)`` with ``w = -L^-1 a``, and ``x = L^-T (w - W g)``.
    """

    n: int
    cb: FloatArray  # LAPACK band of L
    starts: list[int]  # first row of each grasp's columns of W
    W: list[FloatArray]  # (rows, 6) each
    S_factor: tuple[FloatArray, bool] | None

    def solve(self, bx: FloatArray, bg: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The step ``-(J'J + damping)^-1 (bx, bg)``: dx (n, 12), dg (k, 6)."""
        w = _tbtrs(self.cb, -bx.reshape(-1, 1), "N")[:, 0]
        k = len(self.W)
        if k == 0 or self.S_factor is None:
            return _tbtrs(self.cb, w[:, None], "T")[:, 0].reshape(self.n, _BLOCK), np.zeros((0, 6))
        rhs_g = -bg.reshape(-1).copy()
        for s, (r0, Ws) in enumerate(zip(self.starts, self.W, strict=True)):
            rhs_g[6 * s : 6 * s + 6] -= Ws.T @ w[r0 : r0 + len(Ws)]
        dg = cho_solve(self.S_factor, rhs_g, check_finite=False)
        for s, (r0, Ws) in enumerate(zip(self.starts, self.W, strict=True)):
            w[r0 : r0 + len(Ws)] -= Ws @ dg[6 * s : 6 * s + 6]
        dx = _tbtrs(self.cb, w[:, None], "T")[:, 0]
        return dx.reshape(self.n, _BLOCK), dg.reshape(k, 6)


def _factorize(edges: _Edges, lin: _Linearization, lam: float, min_diagonal: float) -> _Factor:
    """Factor ``J'J + lam diag(J'J)`` (Marquardt's damping, floored at ``min_diagonal``).

    Grasp ``s``'s columns of ``B`` are zero outside its segment, so its columns of ``W`` are
    zero above the segment and decay below it (:func:`_forward_local`): the elimination costs
    O(n) plus a decay length per grasp, however many grasps there are.

    Raises
    ------
    numpy.linalg.LinAlgError
        If the damped system is not positive definite.
    """
    n, k = edges.n, edges.k
    ab = _band(lin)
    d = ab[0].copy()
    ab[0] = d + lam * np.maximum(d, min_diagonal)
    cb, info = dpbtrf(ab, lower=1, overwrite_ab=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"normal equations not positive definite (info {info})")
    if k == 0:
        return _Factor(n, cb, [], [], None)
    starts, W = [], []
    for s in range(k):
        sel = edges.g_segment == s
        first = edges.g_first[s]
        frames = edges.g_frame[sel]
        rows = np.zeros((int(frames.max()) + 1 - first, _BLOCK, 6))
        rows[frames - first] = lin.B[sel]
        W.append(_forward_local(cb, rows.reshape(-1, 6), first * _BLOCK))
        starts.append(first * _BLOCK)
    S = np.zeros((6 * k, 6 * k))
    for s in range(k):
        blk = lin.C[s]
        S[6 * s : 6 * s + 6, 6 * s : 6 * s + 6] = blk + np.diag(
            lam * np.maximum(np.diag(blk), min_diagonal)
        )
        for t in range(s + 1):
            lo = max(starts[s], starts[t])
            hi = min(starts[s] + len(W[s]), starts[t] + len(W[t]))
            if hi <= lo:
                continue
            Sst = W[s][lo - starts[s] : hi - starts[s]].T @ W[t][lo - starts[t] : hi - starts[t]]
            S[6 * s : 6 * s + 6, 6 * t : 6 * t + 6] -= Sst
            if t != s:
                S[6 * t : 6 * t + 6, 6 * s : 6 * s + 6] -= Sst.T
    return _Factor(n, cb, starts, W, cho_factor(S, check_finite=False))


def solve_normal_equations(
    edges: _Edges, lin: _Linearization, lam: float, min_diagonal: float
) -> tuple[FloatArray, FloatArray]:
    """Solve the damped normal equations ``(J'J + lam diag(J'J)) d = -J'r``.

    Returns
    -------
    dx : ndarray, shape (n, 12)
    dg : ndarray, shape (k, 6)
    """
    return _factorize(edges, lin, lam, min_diagonal).solve(lin.bx, lin.bg)


def _retract(X: SE3, G: SE3, dx: FloatArray, dg: FloatArray) -> tuple[SE3, SE3]:
    """``X . Exp(delta)`` for every vertex; ``dx`` is (n, 12) ``[hand, object]``, ``dg`` (k, 6)."""
    return X @ SE3.exp(_per_vertex(dx)), (G @ SE3.exp(dg) if len(dg) else G)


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
    edges = _prepare(problem)
    X, G = _vertices(State(problem.hand, problem.obj, problem.grasp)), problem.grasp
    res = _evaluate(edges, X, G)
    costs = [res.cost]
    lam = opt.initial_lambda
    iterations = accepted = 0
    converged = res.cost <= opt.absolute_tolerance
    factor: _Factor | None = None
    lin: _Linearization | None = None
    lin_of: _Residuals | None = None  # the state `lin` belongs to
    fresh = True  # refactor the normal matrix at the current state
    while not converged and iterations < opt.max_iterations:
        iterations += 1
        if fresh or factor is None:
            if lin is None or lin_of is not res:  # after a rejected step only lambda changes
                lin, lin_of = _linearize(edges, res), res
            bx, bg = lin.bx, lin.bg
            try:
                factor = _factorize(edges, lin, lam, opt.min_diagonal)
            except (LinAlgError, np.linalg.LinAlgError):
                lam *= opt.lambda_factor
                log.debug("LM: system not positive definite, lambda -> %.3g", lam)
                continue
            refreshed = True
        else:
            gx, bg = _gradient(edges, res)
            bx = np.concatenate([gx[: edges.n], gx[edges.n :]], axis=1)
            refreshed = False
        dx, dg = factor.solve(bx, bg)
        # the quadratic model's decrease, -g'd/2 (exact for lambda -> 0): once it is below
        # the tolerance, the step is not worth evaluating
        predicted = -0.5 * (float(bx.ravel() @ dx.ravel()) + float(bg.ravel() @ dg.ravel()))
        if predicted <= opt.relative_tolerance * res.cost:
            converged = True
            break
        Xc, Gc = _retract(X, G, dx, dg)
        new = _evaluate(edges, Xc, Gc)
        log.debug(
            "LM %d: cost %.9g -> %.9g (lambda %.3g, %s normal matrix)",
            iterations,
            res.cost,
            new.cost,
            lam,
            "new" if refreshed else "reused",
        )
        if new.cost <= res.cost:
            decrease = res.cost - new.cost
            X, G, res = Xc, Gc, new
            accepted += 1
            costs.append(new.cost)
            if refreshed:
                lam = max(lam / opt.lambda_factor, 1e-12)
            if decrease <= opt.relative_tolerance * costs[-2] or new.cost <= opt.absolute_tolerance:
                converged = True
            # the normal matrix changes little near the optimum: reuse its factor while the
            # steps it gives keep their promise (the gradient stays exact, so does the optimum)
            fresh = accepted < opt.fresh_steps or decrease < 0.5 * predicted
        elif not refreshed:
            fresh = True  # the reused factor failed: make a new one here
        else:
            if new.cost - res.cost <= opt.relative_tolerance * res.cost:
                converged = True  # a rounding-level increase: at the optimum to precision
                continue
            lam *= opt.lambda_factor
            if lam > 1e12:
                converged = True  # no further decrease possible: at the optimum to precision
    n = problem.n_frames
    state = State(X[:n], X[n:], G)
    summary = SolverSummary(
        iterations=iterations,
        accepted=accepted,
        initial_cost=costs[0],
        final_cost=costs[-1],
        converged=converged,
        seconds=time.perf_counter() - t0,
        costs=tuple(costs),
    )
    log.info("%s", summary)
    return state, summary
