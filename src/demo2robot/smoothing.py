"""Savitzky–Golay smoothing of irregularly sampled signals and of pose trajectories."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from demo2robot.trajectory import Trajectory

FloatArray = NDArray[np.float64]


def _uniform_grid(timestamps: FloatArray) -> FloatArray:
    step = float(np.clip(np.median(np.diff(timestamps)), 1.0 / 240.0, 1.0 / 15.0))
    n = max(int(np.floor((timestamps[-1] - timestamps[0]) / step)) + 1, 2)
    return timestamps[0] + step * np.arange(n)


def _derivative_rows(x: FloatArray, order: int, deriv: int) -> FloatArray:
    """Rows that evaluate the ``deriv``-th derivative of a polynomial of degree ``order`` (its
    coefficients in increasing powers) at the points ``x``: shape (len(x), order + 1)."""
    rows = np.zeros((len(x), order + 1))
    for j in range(deriv, order + 1):
        factor = float(np.prod(np.arange(j - deriv + 1, j + 1)))  # j! / (j - deriv)!
        rows[:, j] = factor * x ** (j - deriv)
    return rows


def savgol_filter(
    values: FloatArray, window: int, order: int, deriv: int = 0, delta: float = 1.0
) -> FloatArray:
    """Savitzky–Golay filter of uniformly sampled ``values`` (n, d) along axis 0: each sample
    is the ``deriv``-th derivative (per ``delta``) of the least-squares polynomial of degree
    ``order`` through the ``window`` (odd, at most n) samples centred on it; the first and last
    ``window // 2`` samples take the polynomial through the first or last window (scipy's
    ``mode="interp"``). A small least-squares fit in numpy: scipy.signal costs 0.4 s to import."""
    y = np.asarray(values, dtype=np.float64)
    n, half = len(y), window // 2
    if window % 2 != 1 or not 0 <= order < window <= n or deriv < 0:
        raise ValueError(f"need an odd window <= {n} samples above order {order}, got {window}")
    x = np.arange(window, dtype=np.float64) - half  # centred: better conditioned powers
    fit = np.linalg.pinv(np.vander(x, order + 1, increasing=True))  # (order + 1, window)
    scale = delta**-deriv
    out = np.empty_like(y)
    centre = _derivative_rows(x[half : half + 1], order, deriv) @ fit  # (1, window)
    windows = np.lib.stride_tricks.sliding_window_view(y, window, axis=0)  # (n-w+1, d, w)
    out[half : n - half] = (windows @ centre[0]) * scale
    if half:
        out[:half] = _derivative_rows(x[:half], order, deriv) @ (fit @ y[:window]) * scale
        tail = _derivative_rows(x[window - half :], order, deriv) @ (fit @ y[n - window :])
        out[n - half :] = tail * scale
    return out


def savgol(
    timestamps: FloatArray,
    values: FloatArray,
    window: float = 0.4,
    polyorder: int = 2,
    deriv: int = 0,
) -> FloatArray:
    """Savitzky–Golay filter (or derivative) of a signal sampled at irregular stamps.

    The signal is resampled onto a uniform grid (the median step), filtered there and
    interpolated back to the stamps.

    Parameters
    ----------
    timestamps : ndarray, shape (n,)
        Strictly increasing, ``n >= 2``.
    values : ndarray, shape (n, d)
    window : float
        Filter window in seconds (rounded to an odd number of grid steps).
    polyorder : int
    deriv : int
        0 smooths; 1 gives the first derivative (per second), and so on.

    Returns
    -------
    ndarray, shape (n, d)
    """
    grid = _uniform_grid(timestamps)
    step = grid[1] - grid[0]
    wl = max(round(window / step) | 1, polyorder + 2 | 1)
    if wl > len(grid):
        wl = len(grid) if len(grid) % 2 else len(grid) - 1
    order = min(polyorder, wl - 1)
    cols = range(values.shape[1])
    on_grid = np.stack([np.interp(grid, timestamps, values[:, k]) for k in cols], axis=1)
    out = savgol_filter(on_grid, wl, order, deriv=deriv, delta=step)
    return np.stack([np.interp(timestamps, grid, out[:, k]) for k in cols], axis=1)


def continuous_quaternions(quat_xyzw: FloatArray) -> FloatArray:
    """Flip quaternion signs so that consecutive ones are in the same hemisphere, (n, 4)."""
    q = np.array(quat_xyzw, dtype=np.float64)
    if len(q) < 2:
        return q
    flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    return q * sign[:, None]


def smooth_trajectory(
    trajectory: Trajectory, window: float = 0.4, polyorder: int = 2
) -> Trajectory:
    """Savitzky–Golay smoothed copy of a trajectory (positions, and sign-aligned quaternions).

    Rotations are smoothed as quaternion components after making their signs continuous, and
    renormalised: accurate for the small changes within one window. The observed mask is kept.
    """
    if len(trajectory) < 3 or window <= 0:
        return trajectory
    t = trajectory.timestamps
    p = savgol(t, trajectory.positions, window, polyorder)
    q = savgol(t, continuous_quaternions(trajectory.quat_xyzw), window, polyorder)
    return Trajectory(t, p, q, trajectory.observed, trajectory.name)
