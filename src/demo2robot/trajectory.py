"""The :class:`Trajectory` value: timestamped 6-DoF poses with an observed mask."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from demo2robot.se3 import SE3

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class Trajectory:
    """A sequence of timestamped poses, validated on construction.

    Parameters
    ----------
    timestamps : array-like, shape (n,)
        Seconds, finite and strictly increasing.
    positions : array-like, shape (n, 3)
        Metres.
    quat_xyzw : array-like, shape (n, 4)
        Orientations as quaternions ``(qx, qy, qz, qw)``; any sign, normalised on construction.
    observed : array-like of bool, shape (n,), optional
        True where the pose was measured, False where it was filled in (interpolated or
        estimated). Defaults to all True.
    name : str, optional
        Where the trajectory came from (a file name); used in error messages.

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values, non-increasing timestamps or zero quaternions; the
        message names the first offending index and stamp.

    Notes
    -----
    The arrays are read-only; derive new trajectories with :meth:`select` / :meth:`with_poses`.
    """

    __slots__ = ("name", "observed", "positions", "quat_xyzw", "timestamps")

    timestamps: FloatArray
    positions: FloatArray
    quat_xyzw: FloatArray
    observed: BoolArray
    name: str

    def __init__(
        self,
        timestamps: ArrayLike,
        positions: ArrayLike,
        quat_xyzw: ArrayLike,
        observed: ArrayLike | None = None,
        name: str = "",
    ) -> None:
        self.name = name
        t = np.asarray(timestamps, dtype=np.float64)
        p = np.asarray(positions, dtype=np.float64)
        q = np.asarray(quat_xyzw, dtype=np.float64)
        n = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1:
            raise ValueError(f"timestamps must have shape (n,), got {t.shape}")
        if p.shape != (n, 3):
            raise ValueError(f"positions must have shape ({n}, 3), got {p.shape}")
        if q.shape != (n, 4):
            raise ValueError(f"quat_xyzw must have shape ({n}, 4), got {q.shape}")
        obs = np.ones(n, dtype=bool) if observed is None else np.asarray(observed, dtype=bool)
        if obs.shape != (n,):
            raise ValueError(f"observed must have shape ({n},), got {obs.shape}")
        bad = ~(np.isfinite(t) & np.isfinite(p).all(1) & np.isfinite(q).all(1))
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"non-finite value at index {i} (stamp {t[i]!r})")
        dt = np.diff(t)
        if (dt <= 0).any():
            i = int(np.argmax(dt <= 0)) + 1
            what = "duplicate" if dt[i - 1] == 0 else "decreasing"
            raise ValueError(f"{what} timestamp at index {i} (stamp {t[i]!r})")
        norm = np.linalg.norm(q, axis=1)
        if (norm < 1e-9).any():
            i = int(np.argmax(norm < 1e-9))
            raise ValueError(f"zero quaternion at index {i} (stamp {t[i]!r})")
        for name, arr in (("timestamps", t), ("positions", p), ("quat_xyzw", q / norm[:, None])):
            arr = np.array(arr, dtype=np.float64)
            arr.setflags(write=False)
            setattr(self, name, arr)
        obs = obs.copy()
        obs.setflags(write=False)
        self.observed = obs

    def __repr__(self) -> str:
        span = f"{self.timestamps[0]:.3f}..{self.timestamps[-1]:.3f}" if len(self) else "empty"
        return (
            f"Trajectory(n={len(self)}, t={span}, observed={int(self.observed.sum())}"
            f"{', name=' + repr(self.name) if self.name else ''})"
        )

    # -- constructors -----------------------------------------------------------------------------
    @classmethod
    def from_poses(
        cls,
        timestamps: ArrayLike,
        poses: SE3,
        observed: ArrayLike | None = None,
        name: str = "",
    ) -> Trajectory:
        """From timestamps and an :class:`SE3` batch of the same length."""
        return cls(
            np.asarray(timestamps, dtype=np.float64),
            poses.translation,
            poses.quat_xyzw,
            None if observed is None else np.asarray(observed, dtype=bool),
            name,
        )

    @classmethod
    def from_array(
        cls, data: ArrayLike, observed: ArrayLike | None = None, name: str = ""
    ) -> Trajectory:
        """From an array of shape (n, 8): ``timestamp x y z qx qy qz qw``."""
        a = np.asarray(data, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 8:
            raise ValueError(f"trajectory array must have shape (n, 8), got {a.shape}")
        return cls(
            a[:, 0], a[:, 1:4], a[:, 4:8], None if observed is None else np.asarray(observed), name
        )

    # -- views ------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def poses(self) -> SE3:
        """The poses as an :class:`SE3` batch (``T_world_x``)."""
        return SE3.from_pos_quat(self.positions, self.quat_xyzw)

    @property
    def duration(self) -> float:
        """``timestamps[-1] - timestamps[0]`` in seconds (0 for fewer than two poses)."""
        return float(self.timestamps[-1] - self.timestamps[0]) if len(self) > 1 else 0.0

    def time_to_observation(self) -> FloatArray:
        """Seconds from each stamp to the nearest observed stamp, shape (n,); inf if none."""
        t = self.timestamps
        obs = t[self.observed]
        if not len(obs):
            return np.full(len(t), np.inf)
        i = np.clip(np.searchsorted(obs, t), 1, max(len(obs) - 1, 1))
        before = obs[np.maximum(i - 1, 0)]
        after = obs[np.minimum(i, len(obs) - 1)]
        return np.asarray(np.minimum(np.abs(t - before), np.abs(after - t)))

    def as_array(self) -> FloatArray:
        """Array of shape (n, 8): ``timestamp x y z qx qy qz qw``."""
        return np.column_stack([self.timestamps, self.positions, self.quat_xyzw])

    def select(self, mask_or_index: ArrayLike) -> Trajectory:
        """The sub-trajectory at a boolean mask or an index array (kept in time order)."""
        idx = np.asarray(mask_or_index)
        return Trajectory(
            self.timestamps[idx],
            self.positions[idx],
            self.quat_xyzw[idx],
            self.observed[idx],
            self.name,
        )

    def with_poses(self, poses: SE3, observed: ArrayLike | None = None) -> Trajectory:
        """The same timestamps with other poses (and optionally another observed mask)."""
        return Trajectory.from_poses(
            self.timestamps, poses, self.observed if observed is None else observed, self.name
        )
