"""demo2robot's Savitzky–Golay filter against scipy.signal's (the independent reference, still
a dependency through scipy), and on a polynomial it must reproduce exactly."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import savgol_filter as scipy_savgol

from demo2robot.smoothing import savgol_filter


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 80),
    half=st.integers(0, 12),
    order=st.integers(0, 4),
    deriv=st.integers(0, 2),
    delta=st.floats(0.01, 2.0),
    seed=st.integers(0, 2**16),
)
def test_matches_scipys_interp_mode(n, half, order, deriv, delta, seed):
    window = 2 * half + 1
    if window > n or order >= window:
        return
    y = np.random.default_rng(seed).normal(size=(n, 3))
    ours = savgol_filter(y, window, order, deriv, delta)
    ref = scipy_savgol(y, window, order, deriv=deriv, delta=delta, axis=0, mode="interp")
    np.testing.assert_allclose(ours, ref, atol=1e-9 * max(1.0, delta**-deriv))


def test_a_polynomial_of_the_filters_order_comes_back_with_its_derivative():
    t = np.linspace(0.0, 2.0, 41)
    y = (1.0 - 2.0 * t + 0.5 * t**2)[:, None]
    step = t[1] - t[0]
    np.testing.assert_allclose(savgol_filter(y, 9, 2, 0, step), y, atol=1e-12)
    np.testing.assert_allclose(savgol_filter(y, 9, 2, 1, step)[:, 0], -2.0 + t, atol=1e-10)


@pytest.mark.parametrize(("window", "order"), [(4, 2), (11, 2), (5, 5)])
def test_bad_windows_are_refused(window, order):
    with pytest.raises(ValueError, match="odd window"):
        savgol_filter(np.zeros((10, 1)), window, order)
