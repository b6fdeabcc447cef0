"""The compiled per-edge kernels against the numpy SE(3) module they re-implement, and the
banded factor and solves of both kinds of kernels (numba's, numpy's and LAPACK's) against
dense linear algebra."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from demo2robot.correct import arrays as numpy_kernels
from demo2robot.correct import kernels
from demo2robot.se3 import SE3, right_jacobian_inv

#: both kinds of kernels, for the functions they share
BOTH = pytest.mark.parametrize("kern", [kernels, numpy_kernels], ids=["numba", "numpy"])

unit = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def tangent_batches(draw, max_angle=np.pi - 1e-6):
    """Tangents whose rotation angles cover zero, tiny, the series switch, large and near pi."""
    size = draw(st.integers(1, 6))
    xi = draw(arrays(np.float64, (size, 6), elements=unit)) * 2.0
    norm = np.linalg.norm(xi[:, 3:], axis=1, keepdims=True)
    axis = np.where(norm > 1e-3, xi[:, 3:] / np.maximum(norm, 1e-3), [1.0, 0.0, 0.0])
    special = [0.0, 1e-9, 1e-4, kernels.SERIES_ANGLE * (1 - 1e-9), kernels.SERIES_ANGLE, max_angle]
    angles = draw(
        st.lists(
            st.one_of(st.sampled_from(special), st.floats(0.0, max_angle)),
            min_size=size,
            max_size=size,
        )
    )
    xi[:, 3:] = axis * np.asarray(angles)[:, None]
    return xi


@given(tangent_batches())
def test_log_matches_se3(xi):
    T = SE3.exp(xi)
    R, t = np.ascontiguousarray(T.rotation), np.ascontiguousarray(T.translation)
    out = np.empty(6)
    expected = T.log()
    for i in range(len(xi)):
        theta = kernels.log(R, t, i, out)
        np.testing.assert_allclose(out, expected[i], atol=1e-9 * (1 + np.abs(expected[i]).max()))
        assert abs(theta - np.linalg.norm(expected[i, 3:])) < 1e-9


@given(tangent_batches())
def test_log_inverts_exp(xi):
    T = SE3.exp(xi)
    R, t = np.ascontiguousarray(T.rotation), np.ascontiguousarray(T.translation)
    out = np.empty(6)
    for i in range(len(xi)):
        kernels.log(R, t, i, out)
        # near pi the axis sign is ambiguous: compare the poses, not the vectors
        back = SE3.exp(out)
        np.testing.assert_allclose(back.rotation[0], T.rotation[i], atol=1e-9)
        np.testing.assert_allclose(back.translation[0], T.translation[i], atol=1e-8)


@given(tangent_batches(max_angle=3.0))
def test_right_jacobian_inv_matches_se3(xi):
    out = np.empty((6, 6))
    expected = right_jacobian_inv(xi)
    for i in range(len(xi)):
        kernels.right_jacobian_inv(np.ascontiguousarray(xi[i]), out)
        np.testing.assert_allclose(out, expected[i], atol=1e-10 * (1 + np.abs(expected[i]).max()))


@BOTH
@given(tangent_batches(), tangent_batches())
def test_retract_matches_exp_composition(kern, a, d):
    d = np.resize(d, a.shape)
    T = SE3.exp(a)
    R, t = np.empty_like(T.rotation), np.empty_like(T.translation)
    kern.retract(np.ascontiguousarray(T.rotation), np.ascontiguousarray(T.translation), d, R, t)
    expected = T @ SE3.exp(d)
    np.testing.assert_allclose(R, expected.rotation, atol=1e-12)
    np.testing.assert_allclose(t, expected.translation, atol=1e-11)


def test_coefficients_are_continuous_at_the_series_switch():
    below = np.array(kernels.coefficients(kernels.SERIES_ANGLE * (1 - 1e-12)))
    above = np.array(kernels.coefficients(kernels.SERIES_ANGLE))
    # the closed form of e = (2t - 3 sin t + t cos t) / (2 t^5) keeps ~12 digits at the switch
    np.testing.assert_allclose(below, above, rtol=1e-11)


def dense_of_band(band):
    """The symmetric matrix whose lower band is ``band[j, d] = A[j + d, j]``."""
    N = band.shape[0]
    A = np.zeros((N, N))
    for d in range(min(band.shape[1], N)):
        j = np.arange(N - d)
        A[j + d, j] = A[j, j + d] = band[: N - d, d]
    return A


@BOTH
@given(
    st.integers(1, 40),
    st.one_of(st.integers(0, 6), st.just(kernels.KD)),  # KD: the loops of constant length
    st.sampled_from([1, 2, 6]),
    st.integers(0, 2**32 - 1),
)
def test_band_cholesky_and_its_solves_match_dense_linear_algebra(kern, N, kd, c, seed):
    rng = np.random.default_rng(seed)
    # a banded SPD matrix: M M' + I with M lower banded
    M = np.tril(np.triu(rng.normal(size=(N, N)), -kd))
    A = M @ M.T + np.eye(N)
    band = np.zeros((N, kd + 1))
    for d in range(min(kd + 1, N)):
        band[: N - d, d] = np.diagonal(A, -d)
    np.testing.assert_array_equal(dense_of_band(band), A)
    assert kern.band_cholesky(band) == 0
    L = np.tril(dense_of_band(band))  # the factor, read back from the band
    np.testing.assert_allclose(L, np.linalg.cholesky(A), atol=1e-10)
    b = rng.normal(size=(N, c))
    y = np.empty((N, c))
    assert kern.band_forward(band, b, y, 0.0) == N
    np.testing.assert_allclose(L @ y, b, atol=1e-8)
    x = y[:, -1].copy()
    kern.band_backward(band, x)
    np.testing.assert_allclose(A @ x, b[:, -1], atol=1e-8)


def test_the_kernels_constant_band_is_the_solvers():
    from demo2robot.correct import solver

    assert kernels.KD == numpy_kernels._KD == solver.BANDWIDTH


@BOTH
@given(st.integers(0, 8), st.integers(0, 2**32 - 1))
def test_unary_errors_are_the_logs_of_the_measured_poses(kern, m, seed):
    rng = np.random.default_rng(seed)
    X = SE3.exp(rng.normal(scale=1.0, size=(5, 6)))
    Z = SE3.exp(rng.normal(scale=1.0, size=(m, 6)))
    vertex = rng.integers(0, 5, size=m).astype(np.intp)
    Zi = Z.inv()
    out = np.full((m, 6), np.nan)
    kern.unary_errors(
        X.rotation, X.translation, vertex, np.ascontiguousarray(Zi.rotation), Zi.translation, out
    )
    # Z Exp(e) = X: checked through the exponential, not the logarithm the kernels take
    moved = Z @ SE3.exp(out)
    np.testing.assert_allclose(moved.rotation, X[vertex].rotation, atol=1e-12)
    np.testing.assert_allclose(moved.translation, X[vertex].translation, atol=1e-12)


def test_lapack_loaded_alone_factors_and_solves():
    """The LAPACK module the numpy kernels load without scipy.linalg's package (a fresh
    process loads no scipy.linalg: test_startup) against dense numpy algebra."""
    alone = numpy_kernels._flapack_alone()
    assert alone is not None
    rng = np.random.default_rng(3)
    M = np.tril(np.triu(rng.normal(size=(9, 9)), -2))
    A = M @ M.T + np.eye(9)
    ab = np.array([np.concatenate([np.diagonal(A, -d), np.zeros(d)]) for d in range(3)])
    factor, info = alone.dpbtrf(ab, lower=1)
    assert info == 0
    L = np.zeros((9, 9))
    for d in range(3):
        L += np.diag(factor[d, : 9 - d], -d)
    np.testing.assert_allclose(L, np.linalg.cholesky(A), atol=1e-12)
    b = rng.normal(size=(9, 2))
    y, info = alone.dtbtrs(factor, b, uplo="L")
    assert info == 0
    np.testing.assert_allclose(L @ y, b, atol=1e-12)


@BOTH
def test_band_cholesky_reports_the_first_indefinite_minor(kern):
    A = np.array([[4.0, 2.0, 0.0], [2.0, 1.0, 1.0], [0.0, 1.0, 3.0]])  # minor 2 singular
    band = np.array([[4.0, 2.0], [1.0, 1.0], [3.0, 0.0]])
    np.testing.assert_array_equal(dense_of_band(band), A)
    assert kern.band_cholesky(band) == 2
    assert kern.band_cholesky(np.array([[np.nan]])) == 1
    assert kern.band_cholesky(np.array([[1.0, 0.5], [np.nan, 0.0]])) == 2


@BOTH
@given(st.integers(1, 30), st.integers(0, 5), st.floats(0.0, 10.0), st.floats(0.0, 2.0))
def test_band_cholesky_adds_marquardts_damping(kern, N, kd, lam, floor):
    rng = np.random.default_rng(N * 7 + kd)
    M = np.tril(np.triu(rng.normal(size=(N, N)), -kd))
    A = M @ M.T + 1e-3 * np.eye(N)
    band = np.zeros((N, kd + 1))
    for d in range(min(kd + 1, N)):
        band[: N - d, d] = np.diagonal(A, -d)
    assert kern.band_cholesky(band, lam, floor) == 0
    L = np.tril(dense_of_band(band))
    damped = A + lam * np.diag(np.maximum(np.diag(A), floor))
    np.testing.assert_allclose(L @ L.T, damped, atol=1e-9 * np.abs(damped).max())


@BOTH
@given(st.integers(1, 30), st.integers(0, 5))
def test_band_reverse_reverses_rows_and_columns(kern, N, kd):
    rng = np.random.default_rng(N * 11 + kd)
    band = rng.normal(size=(N, kd + 1))
    for d in range(1, min(kd + 1, N) + 1):  # the storage past the matrix's end
        band[N - d :, d:] = 0.0
    A = dense_of_band(band)
    kern.band_reverse(band)
    np.testing.assert_array_equal(dense_of_band(band), A[::-1, ::-1])


def chain_band(N, kd, rng, eps):
    """The band of a stiff chain (``2 + eps`` on the diagonal, -1 next to it, a little noise
    in the band's last column): the smaller ``eps``, the slower its factor's recurrence decays."""
    band = np.zeros((N, kd + 1))
    band[:, 1] = -1.0
    band[:, kd] = rng.uniform(-1e-5, 1e-5, size=N)
    band[:, 0] = 2.0 + eps + 2e-5
    for d in range(1, kd + 1):
        band[N - d :, d] = 0.0
    return band


@pytest.mark.parametrize(
    "N, m, eps, reach",
    [
        (6000, 30, 3e-4, (1566, 4638)),
        (12000, 12, 1e-5, (4620, 10764)),
        (3000, 12, 1e-6, (3000, 3000)),
    ],
)
def test_the_two_forward_solves_cut_their_tails_alike(N, m, eps, reach):
    """``band_forward`` with a tolerance: the numpy one (LAPACK on runs of rows after the
    right-hand side's, 1536 rows and then twice as many as before) stops at the row where
    numba's does, with the same values: in its second run, its third, and at the chain's end."""
    rng = np.random.default_rng(N)
    kd = 17
    band = chain_band(N, kd, rng, eps)
    assert kernels.band_cholesky(band) == 0
    b = rng.normal(size=(m, 6))
    outs, rows = [], []
    for kern in (kernels, numpy_kernels):
        out = np.full((N, 6), np.nan)  # rows not written are never read
        rows.append(kern.band_forward(band, b, out, 1e-17))
        outs.append(out[: rows[-1]])
    assert rows[0] == rows[1]
    assert reach[0] <= rows[0] <= reach[1]
    np.testing.assert_allclose(outs[1], outs[0], rtol=1e-12, atol=1e-300)
    # the rows left out are below the tolerance in the solve to the end
    full = np.full((N, 6), np.nan)
    kernels.band_forward(band, b, full, 0.0)
    assert np.abs(full[rows[0] :]).max(initial=0.0) <= 1e-16 * np.abs(full).max()
