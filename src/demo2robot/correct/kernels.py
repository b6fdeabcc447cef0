"""Compiled per-edge kernels of the correction solver.

One pass over the edges computes, for each, its error pose, its error ``e = Log(E)``, the
whitened residual ``r = L e`` and the cost, and, when asked, its exact Jacobians and their
contributions to the gradient ``J' r`` and to the Gauss–Newton normal matrix ``J' J``. Written
as loops over scalars and compiled with numba, so that no (m, 6, 6) temporaries go through
memory: the numpy formulation of the same algebra (:mod:`demo2robot.se3`) is the reference the
tests hold these kernels to.

Conventions are those of :mod:`demo2robot.se3`: tangent vectors ``(rho, phi)``, right
perturbations ``X Exp(d)``. Vertices are numbered ``0 .. n-1`` (hand poses) and ``n .. 2n-1``
(object poses); the unknowns of frame ``i`` are ``12 i .. 12 i + 11``, hand then object. The
frame block of the normal matrix is written into ``band`` (shape (12 n, 18)) as
``band[j, d] = A[j + d, j]`` (the transpose of LAPACK's lower band storage), factored in place
by :func:`band_cholesky`; :func:`band_forward` and :func:`band_backward` are the triangular
solves with that factor.

Every kernel is compiled on first use and cached next to this file (numba's ``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from demo2robot.correct.arrays import COST, GRADIENT, NORMAL  # what accumulate computes

#: Below this rotation angle (rad) the coefficients are summed as Taylor series up to the
#: 8th power (truncation below 1e-14 relative); above it the closed forms, whose cancellation
#: grows as the angle shrinks, keep at least 12 digits. The switch and the series are
#: :mod:`demo2robot.se3`'s (``SERIES_ANGLE``, ``A_SERIES`` ..), written out here: numba bakes
#: a global into the compiled code, and its cache is renewed when this file changes, not se3.
SERIES_ANGLE = 0.3


#: the frame band's sub-diagonals (the solver's ``BANDWIDTH``): the banded factor and solves
#: run their loops over a row's band with this constant length wherever the whole band is
#: inside the matrix, so that the compiler unrolls them (1.3-2.5 times faster than with the
#: length read at run time, the same sums)
KD = 17

#: :func:`accumulate` takes the edges in runs of this many frames, kind by kind: the band's rows
#: of a run (about 110 kB) stay in cache between the kinds
SWEEP_FRAMES = 64


@njit(cache=True)
def coefficients(theta: float) -> tuple[float, float, float, float, float]:
    """The coefficients ``a .. e`` of :func:`demo2robot.se3._angle_coefficients`."""
    if theta < SERIES_ANGLE:
        z = theta * theta
        a = 0.5 + z * (-1.0 / 24.0 + z * (1.0 / 720.0 + z * (-1.0 / 40320.0 + z / 3628800.0)))
        b = 1.0 / 6.0 + z * (
            -1.0 / 120.0 + z * (1.0 / 5040.0 + z * (-1.0 / 362880.0 + z / 39916800.0))
        )
        c = 1.0 / 12.0 + z * (
            1.0 / 720.0 + z * (1.0 / 30240.0 + z * (1.0 / 1209600.0 + z / 47900160.0))
        )
        d = 1.0 / 24.0 + z * (
            -1.0 / 720.0 + z * (1.0 / 40320.0 + z * (-1.0 / 3628800.0 + z / 479001600.0))
        )
        e = 1.0 / 120.0 + z * (
            -1.0 / 2520.0 + z * (1.0 / 120960.0 + z * (-1.0 / 9979200.0 + z / 1245404160.0))
        )
        return a, b, c, d, e
    t2 = theta * theta
    s, co = math.sin(theta), math.cos(theta)
    a = (1.0 - co) / t2
    b = (theta - s) / (t2 * theta)
    c = 1.0 / t2 - (1.0 + co) / (2.0 * theta * s)
    d = (t2 + 2.0 * co - 2.0) / (2.0 * t2 * t2)
    e = (2.0 * theta - 3.0 * s + theta * co) / (2.0 * t2 * t2 * theta)
    return a, b, c, d, e


@njit(cache=True)
def log(Rs: np.ndarray, ts: np.ndarray, i: int, xi: np.ndarray) -> float:
    """``xi = Log(Rs[i], ts[i])``, (rho, phi); returns the rotation angle in [0, pi].

    The rotation vector comes from the quaternion (Shepperd's choice of the largest
    component), accurate at every angle including pi.
    """
    r00, r01, r02 = Rs[i, 0, 0], Rs[i, 0, 1], Rs[i, 0, 2]
    r10, r11, r12 = Rs[i, 1, 0], Rs[i, 1, 1], Rs[i, 1, 2]
    r20, r21, r22 = Rs[i, 2, 0], Rs[i, 2, 1], Rs[i, 2, 2]
    t0, t1, t2 = ts[i, 0], ts[i, 1], ts[i, 2]
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        q4 = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w, x, y, z = 0.25 * q4, (r21 - r12) / q4, (r02 - r20) / q4, (r10 - r01) / q4
    elif r00 >= r11 and r00 >= r22:
        q4 = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        w, x, y, z = (r21 - r12) / q4, 0.25 * q4, (r01 + r10) / q4, (r02 + r20) / q4
    elif r11 >= r22:
        q4 = 2.0 * math.sqrt(max(1.0 + r11 - r00 - r22, 0.0))
        w, x, y, z = (r02 - r20) / q4, (r01 + r10) / q4, 0.25 * q4, (r12 + r21) / q4
    else:
        q4 = 2.0 * math.sqrt(max(1.0 + r22 - r00 - r11, 0.0))
        w, x, y, z = (r10 - r01) / q4, (r02 + r20) / q4, (r12 + r21) / q4, 0.25 * q4
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    theta = 2.0 * math.atan2(s, w)
    # theta / s = 2 atan(s / w) / s = (2 / w) (1 - s^2 / (3 w^2) + ...)
    k = 2.0 / w * (1.0 - s * s / (3.0 * w * w)) if s < 1e-6 else theta / s
    px, py, pz = k * x, k * y, k * z
    c = coefficients(theta)[2]
    # rho = V^-1 t = t - 1/2 phi x t + c phi x (phi x t)
    ax, ay, az = py * t2 - pz * t1, pz * t0 - px * t2, px * t1 - py * t0
    xi[0] = t0 - 0.5 * ax + c * (py * az - pz * ay)
    xi[1] = t1 - 0.5 * ay + c * (pz * ax - px * az)
    xi[2] = t2 - 0.5 * az + c * (px * ay - py * ax)
    xi[3], xi[4], xi[5] = px, py, pz
    return theta


@njit(cache=True)
def right_jacobian_inv(xi: np.ndarray, out: np.ndarray) -> None:
    """``out = Jr^-1(xi)`` (6 x 6), the value of :func:`demo2robot.se3.right_jacobian_inv`.

    ``[[K, -K Q K], [0, K]]`` with ``K = I + P/2 + c P^2`` (``P = hat(phi)``) and ``Q`` the left
    Jacobian's coupling block at ``(-rho, -phi)``. Products of hats reduce to outer products:
    with ``s = phi . rho`` and ``w = phi x rho``,
    ``Q = -hat(rho)/2 + b (rho phi' + phi rho' - 2 s I + s P) + d (phi w' - w phi' - s P)
    - 2 e s (phi phi' - theta^2 I)``.
    """
    r0, r1, r2 = xi[0], xi[1], xi[2]
    p0, p1, p2 = xi[3], xi[4], xi[5]
    t2 = p0 * p0 + p1 * p1 + p2 * p2
    _, b, c, d, e = coefficients(math.sqrt(t2))
    s = p0 * r0 + p1 * r1 + p2 * r2
    w0, w1, w2 = p1 * r2 - p2 * r1, p2 * r0 - p0 * r2, p0 * r1 - p1 * r0
    ph = (p0, p1, p2)
    rh = (r0, r1, r2)
    wh = (w0, w1, w2)
    # hat(phi) and hat(rho) as (row, col) -> value, via the skew pattern
    for i in range(3):
        for j in range(3):
            if i == j:
                P_ij = 0.0
                R_ij = 0.0
                eye = 1.0
            else:
                k = 3 - i - j
                sign = 1.0 if (j - i) % 3 == 2 else -1.0  # hat(v)[i, j] = sign * v[k]
                P_ij = sign * ph[k]
                R_ij = sign * rh[k]
                eye = 0.0
            pp = ph[i] * ph[j] - t2 * eye  # hat(phi)^2
            out[i, j] = eye + 0.5 * P_ij + c * pp  # K
            out[i + 3, j + 3] = eye + 0.5 * P_ij + c * pp
            out[i + 3, j] = 0.0
            # Q, held in the lower-left block until it is used
            out[i + 3, j] = (
                -0.5 * R_ij
                + b * (rh[i] * ph[j] + ph[i] * rh[j] - 2.0 * s * eye + s * P_ij)
                + d * (ph[i] * wh[j] - wh[i] * ph[j] - s * P_ij)
                - 2.0 * e * s * pp
            )
    # top right: -K Q K
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                kq = 0.0
                for m in range(3):
                    kq += out[i, m] * out[m + 3, k]
                acc += kq * out[k, j]
            out[i, j + 3] = -acc
    for i in range(3):
        for j in range(3):
            out[i + 3, j] = 0.0


# Poses are passed as (rotations, translations, index) rather than as views: a view passed to
# a compiled function costs a reference count round trip, several times the arithmetic here.


@njit(cache=True)
def _compose(Ra, ta, a, Rb, tb, b, R, t, c) -> None:
    """``(R, t)[c] = (Ra, ta)[a] @ (Rb, tb)[b]``."""
    for i in range(3):
        for j in range(3):
            R[c, i, j] = (
                Ra[a, i, 0] * Rb[b, 0, j] + Ra[a, i, 1] * Rb[b, 1, j] + Ra[a, i, 2] * Rb[b, 2, j]
            )
        t[c, i] = (
            Ra[a, i, 0] * tb[b, 0] + Ra[a, i, 1] * tb[b, 1] + Ra[a, i, 2] * tb[b, 2] + ta[a, i]
        )


@njit(cache=True)
def _between(Ra, ta, a, Rb, tb, b, R, t) -> None:
    """``(R, t)[0] = (Ra, ta)[a]^-1 @ (Rb, tb)[b]``."""
    d0, d1, d2 = tb[b, 0] - ta[a, 0], tb[b, 1] - ta[a, 1], tb[b, 2] - ta[a, 2]
    for i in range(3):
        for j in range(3):
            R[0, i, j] = (
                Ra[a, 0, i] * Rb[b, 0, j] + Ra[a, 1, i] * Rb[b, 1, j] + Ra[a, 2, i] * Rb[b, 2, j]
            )
        t[0, i] = Ra[a, 0, i] * d0 + Ra[a, 1, i] * d1 + Ra[a, 2, i] * d2


@njit(cache=True)
def _edge(ER, Et, L, q, mode, e, r, J, g, Jinv) -> float:
    """Residual of edge ``q`` with error pose ``E = (ER, Et)[0]`` and square-root information
    ``L[q]``; with ``mode >= GRADIENT`` also its whitened Jacobian ``J = L Jr^-1(e)`` and
    ``g = J' r``. Returns the edge's cost."""
    log(ER, Et, 0, e)
    cost = 0.0
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += L[q, i, j] * e[j]
        r[i] = acc
        cost += acc * acc
    if mode >= GRADIENT:
        right_jacobian_inv(e, Jinv)
        for i in range(6):
            for j in range(6):
                acc = 0.0
                for k in range(3 if j < 3 else 6):  # Jinv's lower-left block is zero
                    acc += L[q, i, k] * Jinv[k, j]
                J[i, j] = acc
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += J[j, i] * r[j]
            g[i] = acc
    return 0.5 * cost


@njit(cache=True)
def _minus(J, Rs, ts, p, g, mode, Jm, grad, row) -> None:
    """The vertex whose Jacobian is ``Jm = -J Ad(T^-1)``, ``T = (R, t) = (Rs, ts)[p]``.

    ``grad[row:row+6] -= Ad(T^-1)' g = (R g1, t x R g1 + R g2)``, and for the normal matrix
    ``Jm = [-J1 R', (J1 R') hat(t) - J2 R']``, row by row ``(-k, k x t - J2 R')`` with
    ``k = J1 R'``.
    """
    r00, r01, r02 = Rs[p, 0, 0], Rs[p, 0, 1], Rs[p, 0, 2]
    r10, r11, r12 = Rs[p, 1, 0], Rs[p, 1, 1], Rs[p, 1, 2]
    r20, r21, r22 = Rs[p, 2, 0], Rs[p, 2, 1], Rs[p, 2, 2]
    t0, t1, t2 = ts[p, 0], ts[p, 1], ts[p, 2]
    a0 = r00 * g[0] + r01 * g[1] + r02 * g[2]
    a1 = r10 * g[0] + r11 * g[1] + r12 * g[2]
    a2 = r20 * g[0] + r21 * g[1] + r22 * g[2]
    grad[row] -= a0
    grad[row + 1] -= a1
    grad[row + 2] -= a2
    grad[row + 3] -= t1 * a2 - t2 * a1 + r00 * g[3] + r01 * g[4] + r02 * g[5]
    grad[row + 4] -= t2 * a0 - t0 * a2 + r10 * g[3] + r11 * g[4] + r12 * g[5]
    grad[row + 5] -= t0 * a1 - t1 * a0 + r20 * g[3] + r21 * g[4] + r22 * g[5]
    if mode != NORMAL:
        return
    for i in range(6):
        k0 = J[i, 0] * r00 + J[i, 1] * r01 + J[i, 2] * r02
        k1 = J[i, 0] * r10 + J[i, 1] * r11 + J[i, 2] * r12
        k2 = J[i, 0] * r20 + J[i, 1] * r21 + J[i, 2] * r22
        u0 = J[i, 3] * r00 + J[i, 4] * r01 + J[i, 5] * r02
        u1 = J[i, 3] * r10 + J[i, 4] * r11 + J[i, 5] * r12
        u2 = J[i, 3] * r20 + J[i, 4] * r21 + J[i, 5] * r22
        Jm[i, 0], Jm[i, 1], Jm[i, 2] = -k0, -k1, -k2
        Jm[i, 3] = k1 * t2 - k2 * t1 - u0
        Jm[i, 4] = k2 * t0 - k0 * t2 - u1
        Jm[i, 5] = k0 * t1 - k1 * t0 - u2


@njit(cache=True)
def _add_atb(band, row, col, A, B) -> None:
    """``A[row:row+6, col:col+6] += A' B`` into the band; on the diagonal (``row == col``) only
    its lower triangle."""
    off = row - col
    for a in range(6):
        for b in range(a + 1 if off == 0 else 6):
            acc = 0.0
            for k in range(6):
                acc += A[k, a] * B[k, b]
            band[col + b, off + a - b] += acc


@njit(cache=True)
def _add_atb_dense(out, q, row, A, B) -> None:
    """``out[q, row:row+6, :6] += A' B`` for 6 x 6 ``A``, ``B``."""
    for a in range(6):
        for b in range(6):
            acc = 0.0
            for k in range(6):
                acc += A[k, a] * B[k, b]
            out[q, row + a, b] += acc


@njit(cache=True, nogil=True)
def accumulate(
    XR,
    Xt,
    GR,
    Gt,
    u_vertex,
    u_R,
    u_t,
    u_L,
    b_vertex,
    b_R,
    b_t,
    b_L,
    g_frame,
    g_segment,
    g_L,
    mode,
    grad,
    grad_g,
    band,
    B,
    C,
    lo,
    hi,
):
    """Cost of all edges at vertices ``(XR, Xt)`` (2n) and grasps ``(GR, Gt)`` (k).

    With ``mode >= GRADIENT`` adds the gradient into ``grad`` (n, 12) and ``grad_g`` (k, 6);
    with ``mode == NORMAL`` also ``J' J`` into ``band`` (frame block), ``B`` (mg, 12, 6; the
    frame-grasp block of each ternary edge) and ``C`` (k, 6, 6). ``grad``, ``grad_g``, ``B``
    and ``C`` must be zero on entry; the band's rows of the frames ``[lo, hi)`` are zeroed here,
    just before their first use, and the rest must be zero or hold earlier sums to add to.

    Edges (``R, t`` are the measurements' inverses ``Z^-1``), each kind sorted by its (first)
    frame:

    * unary ``Log(Z^-1 X_v)`` at ``u_vertex``;
    * binary ``Log(Z^-1 X_v^-1 X_{v+1})`` from ``b_vertex``;
    * ternary ``Log(G_s^-1 O_f^-1 H_f)`` for ``g_frame`` ``f`` and ``g_segment`` ``s``.

    They are taken in runs of ``SWEEP_FRAMES`` frames (the run's unary edges, its binary edges,
    its ternary edges), so that the band's rows of a run are written while they are in cache.
    With one unary edge per vertex, every entry of the band and the gradient receives its terms
    in the order of a pass over all unary edges, then all binary, then all ternary, but for its
    first two, which commute: the same sums to the bit.

    Every error ``e = Log(E)`` has the derivative ``Jr^-1(e)`` with respect to a right
    perturbation of its error pose ``E``; the vertices' follow by the adjoint: unary ``X``:
    ``Jr^-1(e)``; binary ``X_{v+1}``: ``Jr^-1(e)``, ``X_v``: ``-Jr^-1(e) Ad(T^-1)`` with
    ``T = X_v^-1 X_{v+1}``; ternary ``H``: ``Jr^-1(e)``, ``O``: ``-Jr^-1(e) Ad((O^-1 H)^-1)``,
    ``G``: ``-Jr^-1(e) Ad(E^-1)``.
    """
    n = XR.shape[0] // 2
    gflat = grad.reshape(-1)
    gg = grad_g.reshape(-1)
    ER, Et = np.empty((1, 3, 3)), np.empty((1, 3))  # error pose
    TR, Tt = np.empty((1, 3, 3)), np.empty((1, 3))  # relative pose of the vertices
    e, r, g = np.empty(6), np.empty(6), np.empty(6)
    J, Jinv = np.empty((6, 6)), np.empty((6, 6))
    Jm, JG = np.empty((6, 6)), np.empty((6, 6))
    normal = mode == NORMAL
    cost = 0.0
    qu = qb = qg = 0
    nu, nb, ng = u_vertex.shape[0], b_vertex.shape[0], g_frame.shape[0]
    zeroed = lo  # the band's rows of the frames [lo, zeroed) are zero
    while qu < nu or qb < nb or qg < ng:
        # the frames [start, end) from the next one with an edge
        start = n
        if qu < nu:
            start = min(start, u_vertex[qu] - n if u_vertex[qu] >= n else u_vertex[qu])
        if qb < nb:
            start = min(start, b_vertex[qb] - n if b_vertex[qb] >= n else b_vertex[qb])
        if qg < ng:
            start = min(start, g_frame[qg])
        end = start + SWEEP_FRAMES
        if normal and zeroed < min(end + 1, hi):  # their rows and the next frame's
            band[12 * zeroed : 12 * min(end + 1, hi)] = 0.0
            zeroed = min(end + 1, hi)
        while qu < nu and (u_vertex[qu] - n if u_vertex[qu] >= n else u_vertex[qu]) < end:
            v = u_vertex[qu]
            _compose(u_R, u_t, qu, XR, Xt, v, ER, Et, 0)
            cost += _edge(ER, Et, u_L, qu, mode, e, r, J, g, Jinv)
            if mode != COST:
                row = 12 * (v - n) + 6 if v >= n else 12 * v
                for i in range(6):
                    gflat[row + i] += g[i]
                if normal:
                    _add_atb(band, row, row, J, J)
            qu += 1
        while qb < nb and (b_vertex[qb] - n if b_vertex[qb] >= n else b_vertex[qb]) < end:
            v = b_vertex[qb]
            _between(XR, Xt, v, XR, Xt, v + 1, TR, Tt)
            _compose(b_R, b_t, qb, TR, Tt, 0, ER, Et, 0)
            cost += _edge(ER, Et, b_L, qb, mode, e, r, J, g, Jinv)
            if mode != COST:
                ri = 12 * (v - n) + 6 if v >= n else 12 * v
                rj = ri + 12
                for i in range(6):
                    gflat[rj + i] += g[i]
                _minus(J, TR, Tt, 0, g, mode, Jm, gflat, ri)
                if normal:
                    _add_atb(band, ri, ri, Jm, Jm)
                    _add_atb(band, rj, rj, J, J)
                    _add_atb(band, rj, ri, J, Jm)
            qb += 1
        while qg < ng and g_frame[qg] < end:
            f, s = g_frame[qg], g_segment[qg]
            _between(XR, Xt, n + f, XR, Xt, f, TR, Tt)  # O^-1 H
            _between(GR, Gt, s, TR, Tt, 0, ER, Et)
            cost += _edge(ER, Et, g_L, qg, mode, e, r, J, g, Jinv)
            if mode != COST:
                rh, ro = 12 * f, 12 * f + 6
                for i in range(6):
                    gflat[rh + i] += g[i]
                _minus(J, TR, Tt, 0, g, mode, Jm, gflat, ro)  # O: -J Ad((O^-1 H)^-1)
                _minus(J, ER, Et, 0, g, mode, JG, gg, 6 * s)  # G: -J Ad(E^-1)
                if normal:
                    _add_atb(band, rh, rh, J, J)
                    _add_atb(band, ro, ro, Jm, Jm)
                    _add_atb(band, ro, rh, Jm, J)
                    _add_atb_dense(B, qg, 0, J, JG)
                    _add_atb_dense(B, qg, 6, Jm, JG)
                    _add_atb_dense(C, s, 0, JG, JG)
            qg += 1
    if normal and zeroed < hi:  # frames after the last edge
        band[12 * zeroed : 12 * hi] = 0.0
    return cost


@njit(cache=True, nogil=True)
def unary_errors(XR, Xt, u_vertex, u_R, u_t, out) -> None:
    """``out[q] = Log(Z_q^-1 X_v)`` for every unary edge ``q`` at vertex ``v = u_vertex[q]``
    (``u_R, u_t``: the measurements' inverses ``Z^-1``, as :func:`accumulate` takes them)."""
    ER, Et = np.empty((1, 3, 3)), np.empty((1, 3))
    e = np.empty(6)
    for q in range(u_vertex.shape[0]):
        _compose(u_R, u_t, q, XR, Xt, u_vertex[q], ER, Et, 0)
        log(ER, Et, 0, e)
        for i in range(6):
            out[q, i] = e[i]


@njit(cache=True)
def retract(R, t, delta, R_out, t_out) -> None:
    """``(R_out, t_out)[i] = (R, t)[i] @ Exp(delta[i])`` for every row."""
    E, v = np.empty((1, 3, 3)), np.empty((1, 3))  # Exp(delta[q])
    for q in range(R.shape[0]):
        r0, r1, r2 = delta[q, 0], delta[q, 1], delta[q, 2]
        px, py, pz = delta[q, 3], delta[q, 4], delta[q, 5]
        theta = math.sqrt(px * px + py * py + pz * pz)
        a, b, _, _, _ = coefficients(theta)
        s = 1.0 - theta * theta * b  # sin(t) / t
        co = 1.0 - a * theta * theta  # cos(t)
        # Rodrigues, and V rho = rho + a phi x rho + b phi x (phi x rho)
        E[0, 0, 0], E[0, 1, 1], E[0, 2, 2] = co + a * px * px, co + a * py * py, co + a * pz * pz
        E[0, 0, 1], E[0, 1, 0] = a * px * py - s * pz, a * px * py + s * pz
        E[0, 0, 2], E[0, 2, 0] = a * px * pz + s * py, a * px * pz - s * py
        E[0, 1, 2], E[0, 2, 1] = a * py * pz - s * px, a * py * pz + s * px
        c0, c1, c2 = py * r2 - pz * r1, pz * r0 - px * r2, px * r1 - py * r0
        v[0, 0] = r0 + a * c0 + b * (py * c2 - pz * c1)
        v[0, 1] = r1 + a * c1 + b * (pz * c0 - px * c2)
        v[0, 2] = r2 + a * c2 + b * (px * c1 - py * c0)
        _compose(R, t, q, E, v, 0, R_out, t_out, q)


@njit(cache=True, nogil=True)
def band_reverse(band) -> None:
    """The band of the matrix with its rows and columns in reverse order, in place: with
    ``N`` rows, ``band[j, d] = A[j + d, j]`` becomes ``A[N - 1 - j - d, N - 1 - j]``, i.e.
    ``band[N - 1 - j - d, d]``; each column ``d`` of the storage reversed over its first
    ``N - d`` rows (the rest lie past the matrix's end)."""
    N, width = band.shape
    for j in range(N // 2 + 1):
        for d in range(width):
            k = N - 1 - d - j
            if j < k:
                band[j, d], band[k, d] = band[k, d], band[j, d]


@njit(cache=True, nogil=True)
def band_cholesky(band, lam=0.0, floor=0.0) -> int:
    """Cholesky factor ``A + lam diag(max(A, floor)) = L L'`` in place, ``A`` symmetric banded
    in :func:`accumulate`'s storage ``band[j, d] = A[j + d, j]`` (N, kd + 1), which then holds
    ``L`` the same way.

    Column by column (LAPACK's unblocked ``dpbtf2``, on rows instead of columns): the pivot's
    square root, the column below it divided by it, and the rank-one update of the trailing
    ``kd x kd`` window. The damping (Marquardt's scaling of the diagonal, floored) is added to
    each diagonal entry as it enters the window, before its first update. Returns 0, or
    ``j + 1`` if the leading minor of order ``j + 1`` is not positive definite (then the factor
    is incomplete).
    """
    N, kd = band.shape[0], band.shape[1] - 1
    col = np.empty(kd + 1)  # the column below the pivot, apart from the band it updates
    for r in range(min(kd, N)):
        x = band[r, 0]
        band[r, 0] = x + lam * (x if x > floor else floor)
    for j in range(N):
        if j + kd < N:
            x = band[j + kd, 0]
            band[j + kd, 0] = x + lam * (x if x > floor else floor)
        pivot = band[j, 0]
        if not pivot > 0.0:  # also NaN
            return j + 1
        pivot = math.sqrt(pivot)
        band[j, 0] = pivot
        m = min(kd, N - 1 - j)
        scale = 1.0 / pivot  # as dpbtf2 scales: by the reciprocal
        for d in range(1, m + 1):
            col[d] = band[j, d] = band[j, d] * scale
        if m == KD and kd == KD:  # (see KD)
            for b in range(1, KD + 1):
                lb = col[b]
                for a in range(b, KD + 1):
                    band[j + b, a - b] -= col[a] * lb
        else:
            for b in range(1, m + 1):
                lb = col[b]
                for a in range(b, m + 1):
                    band[j + b, a - b] -= col[a] * lb
    return 0


@njit(cache=True, nogil=True)
def band_forward(L, b, out, tolerance) -> int:
    """Forward substitution ``L y = b`` with ``L`` lower banded as :func:`band_cholesky` leaves
    it (``L[j, d]`` is the matrix's ``L[j + d, j]``), for ``b`` (m, c) the first rows of a
    right-hand side that is zero below them.

    Past the rows of ``b`` the solution follows the homogeneous recurrence of the factor; it is
    computed until its last ``kd`` rows all fall below ``tolerance`` times its largest entry
    (then every later row does too, to that precision), or to the end. Writes ``y`` into ``out``
    (at least ``m`` rows) and returns the number of rows computed.
    """
    kd = L.shape[1] - 1
    N, m, c = out.shape[0], b.shape[0], b.shape[1]
    peak = 0.0
    quiet = 0  # consecutive rows below tolerance * peak
    # column by column: once row j is solved, its terms are taken off the kd rows below it,
    # each row's from the farthest row first, as a row-by-row sum would take them (the same
    # sums), but reading the factor along its rows: 1.6 times as fast. A row is set to its
    # right-hand side just before its first term, so that rows are touched only as computed
    for i in range(min(kd, N)):
        for col in range(c):
            out[i, col] = b[i, col] if i < m else 0.0
    for j in range(N):
        if j + kd < N:
            for col in range(c):
                out[j + kd, col] = b[j + kd, col] if j + kd < m else 0.0
        pivot = L[j, 0]
        row_max = 0.0
        for col in range(c):
            y = out[j, col] / pivot
            out[j, col] = y
            row_max = max(row_max, abs(y))
        peak = max(peak, row_max)
        if j >= m:
            quiet = quiet + 1 if row_max <= tolerance * peak else 0
            if quiet >= kd:
                return j + 1
        below = min(kd, N - 1 - j)  # rows with a term of row j
        if c == 1:  # in a register
            y = out[j, 0]
            if below == KD and kd == KD:  # (see KD)
                for d in range(1, KD + 1):
                    out[j + d, 0] -= L[j, d] * y
            else:
                for d in range(1, below + 1):
                    out[j + d, 0] -= L[j, d] * y
        elif below == KD and kd == KD:  # the columns side by side
            for d in range(1, KD + 1):
                x = L[j, d]
                for col in range(c):
                    out[j + d, col] -= x * out[j, col]
        else:
            for d in range(1, below + 1):
                x = L[j, d]
                for col in range(c):
                    out[j + d, col] -= x * out[j, col]
    return N


@njit(cache=True, nogil=True)
def band_backward(L, y) -> None:
    """Back substitution ``L' x = y`` in place, ``L`` as in :func:`band_forward`, ``y`` (N,)."""
    kd = L.shape[1] - 1
    N = y.shape[0]
    for j in range(N - 1, -1, -1):
        acc = y[j]
        m = min(kd, N - 1 - j)
        if m == KD and kd == KD:  # (see KD)
            for d in range(KD, 0, -1):  # the farthest first, as band_forward
                acc -= L[j, d] * y[j + d]
        else:
            for d in range(m, 0, -1):
                acc -= L[j, d] * y[j + d]
        y[j] = acc / L[j, 0]
