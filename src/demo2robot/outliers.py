"""Gross tracker outliers, found before anything else looks at a stream.

A tracker that loses its target for a frame reports a pose flipped half a turn, or one tens of
centimetres away; the paper's least squares would follow it, and the segmentation would see a
burst of speed. Each raw stream is screened on its own: every sample is predicted from its
neighbours: interpolated between each pair of one of the ``neighbours`` samples before it and
one of those after it, and extrapolated from two on the same side (for a sample at the edge of
an occlusion), each pair spanning at most ``max_span`` with the sample (a line across an
occlusion says nothing about the motion inside it). It is an outlier when the median distance
to those predictions exceeds ``max_position`` or the median angle exceeds ``max_rotation``. The
median takes a few outliers among the neighbours in its stride. Outliers keep their stamp, are
marked not observed, and get the pose interpolated between their observed neighbours, so that
every later step treats them as a short occlusion.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot.se3 import interpolate
from demo2robot.trajectory import Trajectory

log = logging.getLogger(__name__)

BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ScreenOptions:
    """When a sample is a gross outlier.

    Attributes
    ----------
    max_position : float
        Metres: the median distance of a sample to its predictions above which it is an
        outlier. Far above what a hand moves off a straight line in a tenth of a second.
    max_rotation : float
        Radians: the same for the median angle.
    neighbours : int
        Samples on each side a sample is predicted from.
    max_span : float
        Seconds: a pair that spans more than this with the sample (across an occlusion)
        predicts nothing, as a straight line across a gap says little about the motion inside
        it. A sample with no pair this short is not judged.
    """

    max_position: float = 0.08
    max_rotation: float = float(np.deg2rad(40.0))
    neighbours: int = 3
    max_span: float = 0.25

    def __post_init__(self) -> None:
        positive = (self.max_position, self.max_rotation, self.neighbours, self.max_span)
        if not all(v > 0 for v in positive):
            raise ValueError("max_position, max_rotation, neighbours and max_span must be positive")


def _pairs(k: int, one_sided: bool) -> list[tuple[int, int]]:
    """Offsets (lo, hi) of the neighbour pairs a sample is predicted from: one before and one
    after it (interpolation), or with ``one_sided`` two on the same side (extrapolation, for
    a sample at the edge of an occlusion)."""
    if not one_sided:
        return [(-a, b) for a in range(1, k + 1) for b in range(1, k + 1)]
    before = [(-a, -b) for a in range(2, k + 1) for b in range(1, a)]
    after = [(a, b) for a in range(1, k) for b in range(a + 1, k + 1)]
    return before + after


def _scores(
    t: NDArray[np.float64],
    P: NDArray[np.float64],
    R: NDArray[np.float64],
    opt: ScreenOptions,
    one_sided: bool,
) -> NDArray[np.float64]:
    """How far each sample is off its neighbours' predictions, in units of the thresholds:
    ``max(median distance / max_position, median angle / max_rotation)`` over the pairs
    (:func:`_pairs`) that span at most ``max_span`` with the sample; 0 for a sample without
    such a pair."""
    m = len(t)
    pairs = _pairs(opt.neighbours, one_sided)
    dist = np.full((m, len(pairs)), np.nan)
    angle = np.full((m, len(pairs)), np.nan)
    for col, (da, db) in enumerate(pairs):
        i = np.arange(max(0, -min(da, db)), m - max(0, max(da, db)))
        if not len(i):
            continue
        lo, hi = i + da, i + db
        first = np.minimum(t[lo], t[i])
        last = np.maximum(t[hi], t[i])
        short = last - first <= opt.max_span
        i, lo, hi = i[short], lo[short], hi[short]
        if not len(i):
            continue
        # the line and the geodesic through the pair, evaluated at the sample's time
        s = ((t[i] - t[lo]) / (t[hi] - t[lo]))[:, None]
        dist[i, col] = np.linalg.norm(P[lo] + s * (P[hi] - P[lo]) - P[i], axis=1)
        step = Rotation.from_matrix(np.einsum("kji,kjl->kil", R[lo], R[hi])).as_rotvec()
        predicted = R[lo] @ Rotation.from_rotvec(s * step).as_matrix()
        off = np.einsum("kji,kjl->kil", predicted, R[i])
        angle[i, col] = Rotation.from_matrix(off).magnitude()
    judged = ~np.isnan(dist).all(axis=1)
    if not one_sided:  # interpolation needs two neighbours on each side, not one alone
        used = ~np.isnan(dist)
        for side in (0, 1):
            offset = np.array([pair[side] for pair in pairs])
            seen = [used[:, offset == o].any(axis=1) for o in np.unique(offset)]
            judged &= np.sum(seen, axis=0) >= 2
    score = np.zeros(m)
    score[judged] = np.maximum(
        np.nanmedian(dist[judged], axis=1) / opt.max_position,
        np.nanmedian(angle[judged], axis=1) / opt.max_rotation,
    )
    return score


def find_outliers(trajectory: Trajectory, options: ScreenOptions | None = None) -> BoolArray:
    """Which observed samples of a raw stream are gross outliers, shape (n,).

    Found in passes: each flags the samples above the thresholds that are the worst among
    their ``neighbours`` on either side, and the next pass judges the rest without them, so
    that two outliers side by side do not make their good neighbours look bad; the passes by
    interpolation come first, then those by extrapolation (samples at an occlusion's edge).
    """
    opt = options or ScreenOptions()
    out = np.zeros(len(trajectory), dtype=bool)
    keep = np.flatnonzero(trajectory.observed)
    rotations = trajectory.poses.rotation
    k = opt.neighbours
    # interpolation first; extrapolation then judges the samples at the edge of an occlusion,
    # so that a good edge sample is not judged from an outlier beside it
    for one_sided in (False, True):
        while len(keep) >= 3:
            t, P, R = trajectory.timestamps[keep], trajectory.positions[keep], rotations[keep]
            score = _scores(t, P, R, opt, one_sided)
            if one_sided:  # only for the samples interpolation cannot judge
                score[_scores(t, P, R, opt, False) > 0] = 0.0
            window = np.lib.stride_tricks.sliding_window_view(np.pad(score, k), 2 * k + 1)
            worst = (score > 1.0) & (score >= window.max(axis=1))
            if not worst.any():
                break
            out[keep[worst]] = True
            keep = keep[~worst]
    return out


def drop_samples(trajectory: Trajectory, drop: BoolArray) -> Trajectory:
    """The trajectory with the samples ``drop`` marked not observed and their poses
    interpolated between the observed samples around them (held beyond the first and last)."""
    keep = trajectory.observed & ~drop
    if not drop.any() or not keep.any():
        return trajectory
    t = trajectory.timestamps
    poses = interpolate(t[keep], trajectory.poses[keep], np.clip(t, t[keep][0], t[keep][-1]))
    positions = np.where(drop[:, None], poses.translation, trajectory.positions)
    quats = np.where(drop[:, None], poses.quat_xyzw, trajectory.quat_xyzw)
    return Trajectory(t, positions, quats, keep, trajectory.name)


def screen(
    trajectory: Trajectory, options: ScreenOptions | None = None
) -> tuple[Trajectory, BoolArray]:
    """A raw stream with its gross outliers (:func:`find_outliers`) marked not observed and
    their poses interpolated between the observed samples around them
    (:func:`drop_samples`); and the outlier mask.
    """
    outliers = find_outliers(trajectory, options)
    if outliers.any():
        log.info(
            "%s: %d gross outliers of %d samples marked not observed",
            trajectory.name or "stream",
            int(outliers.sum()),
            len(trajectory),
        )
    return drop_samples(trajectory, outliers), outliers
