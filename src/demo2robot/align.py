"""Time matching of the hand and object streams (paper §IV-A).

Both raw trajectories are brought onto one timeline, the union of their timestamps inside the
span that both cover. A stream keeps its own pose wherever it has a sample at a stamp; at the
other stream's stamps it gets a pose interpolated linearly in position and by slerp in rotation,
and its observed mask is False there.
"""

from __future__ import annotations

import logging

import numpy as np

from demo2robot.errors import InputError
from demo2robot.se3 import interpolate
from demo2robot.trajectory import Trajectory

log = logging.getLogger(__name__)


def common_timeline(a: Trajectory, b: Trajectory) -> np.ndarray:
    """The union of both trajectories' stamps inside their common span, shape (m,).

    Raises
    ------
    InputError
        When the spans do not overlap.
    """
    lo = max(a.timestamps[0], b.timestamps[0])
    hi = min(a.timestamps[-1], b.timestamps[-1])
    if hi <= lo:
        raise InputError(
            f"no time overlap with {b.name or 'the other stream'} "
            f"([{a.timestamps[0]:.6f}, {a.timestamps[-1]:.6f}] vs "
            f"[{b.timestamps[0]:.6f}, {b.timestamps[-1]:.6f}])",
            a.name or None,
        )
    t = np.union1d(a.timestamps, b.timestamps)
    return t[(t >= lo) & (t <= hi)]


def resample(trajectory: Trajectory, timeline: np.ndarray) -> Trajectory:
    """The trajectory at every stamp of ``timeline`` (which lies inside its span).

    Stamps that the trajectory has keep its pose and its observed flag; the others get a
    lerp/slerp pose between the neighbouring samples and ``observed = False``.
    """
    timeline = np.asarray(timeline, dtype=np.float64)
    poses = interpolate(trajectory.timestamps, trajectory.poses, timeline)
    idx = np.searchsorted(trajectory.timestamps, timeline)
    idx = np.clip(idx, 0, len(trajectory) - 1)
    own = trajectory.timestamps[idx] == timeline
    # keep the measured values bit for bit where the stream has a sample
    positions = poses.translation.copy()
    quats = poses.quat_xyzw
    positions[own] = trajectory.positions[idx[own]]
    quats[own] = trajectory.quat_xyzw[idx[own]]
    observed = own & trajectory.observed[idx]
    return Trajectory(timeline, positions, quats, observed, trajectory.name)


def match(hand: Trajectory, obj: Trajectory) -> tuple[Trajectory, Trajectory]:
    """Time-match the hand and object trajectories.

    Parameters
    ----------
    hand, obj : Trajectory
        Raw tracker output, each on its own clock.

    Returns
    -------
    hand, obj : Trajectory
        Both on the same timeline (see :func:`common_timeline`), with observed masks.
    """
    timeline = common_timeline(hand, obj)
    h, o = resample(hand, timeline), resample(obj, timeline)
    log.info(
        "time matching: %d stamps over %.2f s; hand observed %d, object observed %d",
        len(timeline),
        timeline[-1] - timeline[0],
        int(h.observed.sum()),
        int(o.observed.sum()),
    )
    return h, o
