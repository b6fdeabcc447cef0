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
    from scipy.signal import savgol_filter  # 0.4 s to import: only where a command filters

    out = savgol_filter(on_grid, wl, order, deriv=deriv, delta=step, axis=0, mode="interp")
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
