"""The correction solver's kernels in numpy and LAPACK: no compilation, nothing to load.

The same functions, with the same arguments and results, as :mod:`demo2robot.correct.kernels`
(read their documentation there), written the other way: :func:`accumulate` takes all edges
of a kind at once as stacks of 6 x 6 matrices (numpy's stacked ``matmul``, under 0.1 us per
6 x 6 product), and the banded Cholesky factor and its triangular solves are LAPACK's
``dpbtrf`` and ``dtbtrs`` (scipy's: :func:`_lapack`), which take the band in the kernels'
storage as it lies in memory (``band[j, d] = A[j + d, j]`` is LAPACK's lower band storage,
transposed).

The compiled kernels are 2.5-3 times faster per solve on 2 cores. Just in time they cost each
process 0.6-1.2 s to import numba and load them from its cache; ahead of time
(:data:`demo2robot.compiled.CORRECTION`) they import in milliseconds, but their first use on a
machine builds them. The solver takes these for short chains
(:func:`demo2robot.correct.solver.kernels_for`).
"""

from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import os
import sys
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from demo2robot.se3 import SE3, _angle_coefficients, between, hat

FloatArray = NDArray[np.float64]

#: what :func:`accumulate` computes
COST, GRADIENT, NORMAL = 0, 1, 2

_BLOCK = 12
_KD = 17
#: each band entry ``band[12 f + c, d] = A[12 f + c + d, 12 f + c]`` of frame ``f`` as an index
#: into its blocks laid side by side (in :func:`accumulate`): the diagonal block's hand, object and
#: object-hand 6 x 6 blocks, the next frame's hand-hand and object-object couplings to it, and a
#: zero for the rest (the upper triangle, hand-object couplings across frames, the frame after
#: next)
_C, _D = np.meshgrid(np.arange(_BLOCK), np.arange(_KD + 1), indexing="ij")


def _gather_index() -> NDArray[np.intp]:
    row, col = _C + _D, _C
    index = np.full(row.shape, 5 * 36, np.intp)
    for block, (r0, c0) in enumerate([(0, 0), (6, 6), (6, 0), (12, 0), (18, 6)]):
        inside = (row >= r0) & (row < r0 + 6) & (col >= c0) & (col < c0 + 6)
        index[inside] = 36 * block + 6 * (row[inside] - r0) + col[inside] - c0
    return index


_GATHER = _gather_index()


def _rows(v: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The component rows of (m, 3) vectors (contiguous rows: elementwise arithmetic on them
    is several times faster than on columns)."""
    x, y, z = np.ascontiguousarray(v.T)
    return x, y, z


def _jacobian(L: FloatArray, e: FloatArray) -> FloatArray:
    """``J = L Jr^-1(e)`` for errors ``e`` (m, 6): with ``Jr^-1 = [[K, -K Q K], [0, K]]``,
    built as a stack and multiplied by ``L``.

    ``K = I + P/2 + c P^2`` (``P = hat(phi)``, ``P^2 = phi phi' - theta^2 I``), and with
    ``s = phi . rho`` and ``w = phi x rho``: ``Q = -hat(rho)/2 + b (rho phi' + phi rho' - 2 s I
    + s P) + d (phi w' - w phi' - s P) - 2 e s P^2``, the forms of
    :func:`demo2robot.correct.kernels.right_jacobian_inv`; entry by entry on component rows.
    """
    m = len(e)
    r, p = _rows(e[:, :3]), _rows(e[:, 3:])
    theta, _, b, c, d, ee = _angle_coefficients(e[:, 3:])
    t2 = theta * theta
    s = p[0] * r[0] + p[1] * r[1] + p[2] * r[2]
    w = (p[1] * r[2] - p[2] * r[1], p[2] * r[0] - p[0] * r[2], p[0] * r[1] - p[1] * r[0])
    es2 = 2.0 * ee * s
    sP = (b - d) * s  # the coefficient of P in Q
    K = np.empty((m, 3, 3))
    Q = np.empty((m, 3, 3))
    for i in range(3):
        for j in range(3):
            pp = p[i] * p[j]
            if i == j:
                pp = pp - t2
                K[:, i, i] = 1.0 + c * pp
                Q[:, i, i] = 2.0 * b * (r[i] * p[i] - s) - es2 * pp
                continue
            k = 3 - i - j
            sign = 1.0 if (j - i) % 3 == 2 else -1.0  # hat(v)[i, j] = sign * v[k]
            K[:, i, j] = (0.5 * sign) * p[k] + c * pp
            Q[:, i, j] = (
                sign * (sP * p[k] - 0.5 * r[k])
                + b * (r[i] * p[j] + p[i] * r[j])
                + d * (p[i] * w[j] - w[i] * p[j])
                - es2 * pp
            )
    Jinv = np.zeros((m, 6, 6))
    Jinv[:, :3, :3] = K
    Jinv[:, 3:, 3:] = K
    Jinv[:, :3, 3:] = -np.matmul(np.matmul(K, Q), K)
    J = np.matmul(L, Jinv)  # one product of contiguous stacks: faster than four of the blocks
    return J


def _residual(E: SE3, L: FloatArray) -> tuple[float, FloatArray, FloatArray]:
    """The cost of the edges with error poses ``E`` and square-root informations ``L``, their
    errors ``e = Log(E)`` and whitened residuals ``r = L e``."""
    e = E.log()
    r = np.matmul(L, e[:, :, None])[:, :, 0]
    return 0.5 * float(np.sum(r * r)), e, r


def _derivatives(L: FloatArray, e: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The whitened Jacobians ``J = L Jr^-1(e)`` with respect to the error poses, and
    ``g = J' r``."""
    J = _jacobian(L, e)
    return J, np.matmul(r[:, None, :], J)[:, 0]  # g' = r' J: no transposed operand


def _minus(J: FloatArray, T: SE3) -> FloatArray:
    """``-J Ad(T^-1)``, with ``Ad(T^-1) = [[R', -R' hat(t)], [0, R']]`` for ``T = (R, t)``
    built as a stack (one product of contiguous stacks is faster than those of the blocks)."""
    Rt = T.rotation.transpose(0, 2, 1)
    ad = np.zeros(J.shape)
    ad[:, :3, :3] = Rt
    ad[:, 3:, 3:] = Rt
    ad[:, :3, 3:] = np.matmul(Rt, hat(T.translation))
    ad[:, :3, 3:] *= -1.0
    return -np.matmul(J, ad)


def _first_gradient(T: SE3, g: FloatArray) -> FloatArray:
    """``-Ad(T^-1)' g = -(R g1, t x R g1 + R g2)`` for ``T = (R, t)``: the gradient of the
    vertex whose Jacobian is :func:`_minus`."""
    R = T.rotation
    a = np.matmul(R, g[:, :3, None])[:, :, 0]
    out = np.empty_like(g)
    np.negative(a, out=out[:, :3])
    out[:, 3:] = -(np.cross(T.translation, a) + np.matmul(R, g[:, 3:, None])[:, :, 0])
    return out


def _atb(A: FloatArray, B: FloatArray) -> FloatArray:
    return np.matmul(A.transpose(0, 2, 1), B)


def _add(target: FloatArray, index: NDArray[np.intp], values: FloatArray) -> None:
    """``target[index] += values``, repeated indices summed; evenly spaced indices (a chain's
    frames, one of the two vertices of each) as a slice, which is several times faster."""
    m = len(index)
    if m == 0:
        return
    first, last = int(index[0]), int(index[-1])
    step = (last - first) // (m - 1) if m > 1 else 1
    steps = np.diff(index)
    if step > 0 and bool(np.all(steps == step)):
        target[first : last + 1 : step] += values
    elif bool(np.all(steps > 0)):
        target[index] += values
    else:
        np.add.at(target, index, values)


def accumulate(
    XR: FloatArray,
    Xt: FloatArray,
    GR: FloatArray,
    Gt: FloatArray,
    u_vertex: NDArray[np.intp],
    u_R: FloatArray,
    u_t: FloatArray,
    u_L: FloatArray,
    b_vertex: NDArray[np.intp],
    b_R: FloatArray,
    b_t: FloatArray,
    b_L: FloatArray,
    g_frame: NDArray[np.intp],
    g_segment: NDArray[np.intp],
    g_L: FloatArray,
    mode: int,
    grad: FloatArray,
    grad_g: FloatArray,
    band: FloatArray,
    B: FloatArray,
    C: FloatArray,
    lo: int,
    hi: int,
) -> float:
    """:func:`demo2robot.correct.kernels.accumulate`, each kind of edge as one stack.

    The normal matrix's blocks are summed per frame (:data:`_GATHER`'s five 6 x 6 blocks) and
    then written into the band's rows of the frames ``[lo, hi)`` (the edges of a part, which
    reach no frame outside it), or added into the rows of the frames the edges reach (where
    ``lo == hi``: the edges between two parts).
    """
    n = XR.shape[0] // 2
    normal = mode == NORMAL
    reached = [u_vertex % n, b_vertex % n, b_vertex % n + 1, g_frame]
    reached = [f for f in reached if len(f)]
    if not reached:
        if normal:
            band[_BLOCK * lo : _BLOCK * hi] = 0.0
        return 0.0
    # the rows of the frames [lo, hi) are written, the others (the edges between two parts)
    # added to
    first, last = min(int(f[0]) for f in reached), max(int(f[-1]) for f in reached)
    own_rows = lo < hi
    if own_rows and (first < lo or last >= hi):
        raise ValueError(f"edges reach frames {first}..{last} outside the part [{lo}, {hi})")
    f0, f1 = (lo, hi) if own_rows else (first, last + 1)
    frames = f1 - f0 if normal else 0
    # the blocks of a frame's hand or object (at 2 f + side), of its object-hand coupling,
    # and of the next frame's hand or object coupling to it (at 2 f + side)
    own, cross, nxt = (
        np.zeros((2 * frames, 6, 6)),
        np.zeros((frames, 6, 6)),
        np.zeros((2 * frames, 6, 6)),
    )
    per_vertex = grad.reshape(-1, 6)  # row 2 f + side
    X = SE3(XR, Xt)
    cost = 0.0
    if len(u_vertex):
        part, e, r = _residual(SE3(u_R, u_t) @ X[u_vertex], u_L)
        cost += part
        if mode != COST:
            J, g = _derivatives(u_L, e, r)
            at = 2 * (u_vertex % n) + u_vertex // n
            _add(per_vertex, at, g)
            if normal:
                _add(own, at - 2 * f0, _atb(J, J))
    if len(b_vertex):
        T = between(X[b_vertex], X[b_vertex + 1])
        part, e, r = _residual(SE3(b_R, b_t) @ T, b_L)
        cost += part
        if mode != COST:
            J, g = _derivatives(b_L, e, r)
            at = 2 * (b_vertex % n) + b_vertex // n
            _add(per_vertex, at + 2, g)
            _add(per_vertex, at, _first_gradient(T, g))
            if normal:
                Jm = _minus(J, T)
                _add(own, at - 2 * f0, _atb(Jm, Jm))
                _add(own, at + 2 - 2 * f0, _atb(J, J))
                _add(nxt, at - 2 * f0, _atb(J, Jm))
    if len(g_frame):
        f = g_frame
        T = between(X[n + f], X[f])  # O^-1 H
        E = between(SE3(GR, Gt)[g_segment], T)
        part, e, r = _residual(E, g_L)
        cost += part
        if mode != COST:
            J, g = _derivatives(g_L, e, r)
            _add(per_vertex, 2 * f, g)
            _add(per_vertex, 2 * f + 1, _first_gradient(T, g))
            np.add.at(grad_g, g_segment, _first_gradient(E, g))
            if normal:
                Jm = _minus(J, T)  # O: -J Ad((O^-1 H)^-1)
                JG = _minus(J, E)  # G: -J Ad(E^-1)
                fl = f - f0
                _add(own, 2 * fl, _atb(J, J))
                _add(own, 2 * fl + 1, _atb(Jm, Jm))
                _add(cross, fl, _atb(Jm, J))
                B[:, :6] += _atb(J, JG)
                B[:, 6:] += _atb(Jm, JG)
                np.add.at(C, g_segment, _atb(JG, JG))
    if normal:
        flat = np.zeros((frames, 5 * 36 + 1))
        flat[:, :72] = own.reshape(frames, 72)
        flat[:, 72:108] = cross.reshape(frames, 36)
        flat[:, 108:180] = nxt.reshape(frames, 72)
        rows = flat[:, _GATHER].reshape(-1, _KD + 1)
        end = min(len(band), _BLOCK * f1)
        if own_rows:
            band[_BLOCK * f0 : end] = rows[: end - _BLOCK * f0]
        else:
            band[_BLOCK * f0 : end] += rows[: end - _BLOCK * f0]
    return cost


def unary_errors(
    XR: FloatArray,
    Xt: FloatArray,
    u_vertex: NDArray[np.intp],
    u_R: FloatArray,
    u_t: FloatArray,
    out: FloatArray,
) -> None:
    """:func:`demo2robot.correct.kernels.unary_errors`."""
    if len(u_vertex):
        out[:] = (SE3(u_R, u_t) @ SE3(XR, Xt)[u_vertex]).log()


def retract(
    R: FloatArray, t: FloatArray, delta: FloatArray, R_out: FloatArray, t_out: FloatArray
) -> None:
    """``(R_out, t_out)[i] = (R, t)[i] @ Exp(delta[i])`` for every row."""
    E = SE3.exp(delta) if len(delta) else SE3(np.zeros((0, 3, 3)), np.zeros((0, 3)))
    moved = SE3(R, t) @ E
    R_out[:], t_out[:] = moved.rotation, moved.translation


def band_reverse(band: FloatArray) -> None:
    """:func:`demo2robot.correct.kernels.band_reverse`."""
    N = band.shape[0]
    for d in range(min(band.shape[1], N)):
        band[: N - d, d] = band[: N - d, d][::-1].copy()


def _flapack_alone() -> ModuleType | None:
    """scipy.linalg's compiled LAPACK module, loaded without its package; None where it is
    not found or does not load."""
    scipy = importlib.util.find_spec("scipy")
    if scipy is None or not scipy.submodule_search_locations:
        return None
    where = [os.path.join(p, "linalg") for p in scipy.submodule_search_locations]
    found = importlib.machinery.PathFinder.find_spec("_flapack", where)
    if found is None or found.origin is None:
        return None
    spec = importlib.util.spec_from_file_location("scipy.linalg._flapack", found.origin)
    if spec is None or spec.loader is None:
        return None
    try:
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except (ImportError, OSError):
        return None
    return module


@functools.cache
def _lapack() -> Any:
    """scipy's LAPACK routines (``dpbtrf``, ``dtbtrs``: those :mod:`scipy.linalg.lapack`
    exports), at the first factor.

    Unless scipy.linalg is imported already, its compiled LAPACK module is loaded by itself,
    in about 5 ms (:func:`_flapack_alone`): importing the package takes 0.13-0.25 s on 2 cores
    (it brings scipy's array-API layer, and with it numpy.f2py and numpy.testing), as long as
    the bundled example's whole correction. Where that module cannot be loaded alone, the
    package is imported.
    """
    module = None if "scipy.linalg" in sys.modules else _flapack_alone()
    if module is not None:
        return module
    from scipy.linalg import lapack

    return lapack


def band_cholesky(band: FloatArray, lam: float = 0.0, floor: float = 0.0) -> int:
    """:func:`demo2robot.correct.kernels.band_cholesky`, by LAPACK's ``dpbtrf``."""
    if lam:
        x = band[:, 0]
        x += lam * np.maximum(x, floor)
    if band.shape[0] == 0:
        return 0
    factor, info = _lapack().dpbtrf(band.T, lower=1, overwrite_ab=1)
    if not np.may_share_memory(factor, band):  # not factored in place (never with C order)
        band[:] = factor.T
    if info != 0:
        return int(info)
    bad = np.flatnonzero(~(band[:, 0] > 0.0))  # LAPACK lets a NaN pivot through
    return int(bad[0]) + 1 if len(bad) else 0


def _tbtrs(L: FloatArray, b: FloatArray, trans: str) -> FloatArray:
    x, info = _lapack().dtbtrs(L.T, b, uplo="L", trans=trans, diag="N")
    if info != 0:
        raise ValueError(f"dtbtrs: argument {-info} illegal")
    return np.asarray(x)


#: :func:`band_forward` solves this many rows past the right-hand side's at a time, at first
_TAIL_ROWS = 1536


def band_forward(L: FloatArray, b: FloatArray, out: FloatArray, tolerance: float) -> int:
    """:func:`demo2robot.correct.kernels.band_forward`: by ``dtbtrs`` on the rows of ``b``,
    then on ever longer runs of rows after them until the solution's last ``kd`` rows are
    below ``tolerance`` times its largest entry."""
    kd = L.shape[1] - 1
    N, m, c = out.shape[0], b.shape[0], b.shape[1]
    if tolerance <= 0.0 or N <= m:
        rhs = np.zeros((N, c))
        rhs[:m] = b[:N]
        out[:N] = _tbtrs(L, rhs, "N")
        return N
    out[:m] = _tbtrs(L[:m], b, "N")
    peak = float(np.abs(out[:m]).max(initial=0.0))
    start, size, quiet = m, _TAIL_ROWS, 0
    while start < N:
        end = min(N, start + size)
        # the run's right-hand side: the terms of the kd rows before it
        rhs = np.zeros((end - start, c))
        for d in range(1, kd + 1):
            i = np.arange(max(start, d), min(start + d, end))  # rows with a term d above
            rhs[i - start] -= L[i - d, d, None] * out[i - d]
        y = _tbtrs(L[start:end], rhs, "N")
        out[start:end] = y
        row_max = np.abs(y).max(axis=1)
        peaks = np.maximum(peak, np.maximum.accumulate(row_max))
        loud = row_max > tolerance * peaks
        # quiet rows in a row up to each row, counting those at the end of the runs before
        last_loud = np.maximum.accumulate(np.where(loud, np.arange(len(y)), -1))
        since = np.arange(len(y)) - last_loud + np.where(last_loud < 0, quiet, 0)
        done = np.flatnonzero(since >= kd)
        if len(done):
            return start + int(done[0]) + 1
        peak, quiet = float(peaks[-1]), int(since[-1])
        start, size = end, 2 * size
    return N


def band_backward(L: FloatArray, y: FloatArray) -> None:
    """:func:`demo2robot.correct.kernels.band_backward`, by ``dtbtrs``."""
    y[:] = _tbtrs(L, y[:, None], "T")[:, 0]
