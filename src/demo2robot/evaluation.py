"""Comparing results with ground truth (simulated demonstrations): a corrected demonstration,
a generated door opening."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from demo2robot.errors import InputError
from demo2robot.io import read_trajectory
from demo2robot.pipeline import CorrectedDemonstration
from demo2robot.se3 import SE3, interpolate
from demo2robot.segment import LABELS, MANIPULATION, Segmentation, runs
from demo2robot.sim.tasks import DoorGeometry
from demo2robot.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """True hand and object poses and segments of a demonstration.

    Attributes
    ----------
    hand, obj : Trajectory
        Dense true poses.
    segments : list of (label, start, end)
    """

    hand: Trajectory
    obj: Trajectory
    segments: list[tuple[str, float, float]]

    def poses_at(self, t: NDArray[np.float64]) -> tuple[SE3, SE3]:
        """True hand and object poses at stamps inside the truth's span."""
        return (
            interpolate(self.hand.timestamps, self.hand.poses, t),
            interpolate(self.obj.timestamps, self.obj.poses, t),
        )

    def labels_at(self, t: NDArray[np.float64]) -> NDArray[np.str_]:
        """True segment labels at stamps."""
        out = np.full(len(t), self.segments[0][0], dtype="<U12")
        for label, a, _ in self.segments:
            out[t >= a] = label
        return out


def read_truth(folder: str | Path) -> GroundTruth | None:
    """``truth_hand.tum``, ``truth_object.tum``, ``truth_segments.csv`` of a folder, if there."""
    folder = Path(folder)
    names = ("truth_hand.tum", "truth_object.tum", "truth_segments.csv")
    if not all((folder / n).exists() for n in names):
        return None
    segments = []
    with open(folder / "truth_segments.csv", newline="") as fh:
        for i, row in enumerate(csv.DictReader(fh), start=2):
            if row.get("label") not in LABELS:
                raise InputError(f"unknown label {row.get('label')!r}", folder / names[2], i)
            segments.append((row["label"], float(row["start"]), float(row["end"])))
    return GroundTruth(
        read_trajectory(folder / names[0]), read_trajectory(folder / names[1]), segments
    )


def rmse(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Root mean square of the row-wise distances of two (n, 3) arrays (0 for n = 0)."""
    if not len(a):
        return 0.0
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def occluded_frames(observed: NDArray[np.bool_], t: NDArray[np.float64], min_gap: float):
    """Mask of the frames inside runs of unobserved frames lasting at least ``min_gap`` s."""
    mask = np.zeros(len(t), dtype=bool)
    for a, b in runs(~observed):
        lo, hi = t[max(a - 1, 0)], t[min(b, len(t) - 1)]
        if hi - lo >= min_gap:
            mask[a:b] = True
    return mask


def relative_variation(hand: Trajectory, obj: Trajectory, segmentation: Segmentation) -> float:
    """Largest distance of the hand-in-object position from its mean, over all manipulations."""
    H, O = hand.poses, obj.poses
    worst = 0.0
    for s in segmentation.manipulation_slices:
        rel = (O[s].inv() @ H[s]).translation
        worst = max(worst, float(np.linalg.norm(rel - rel.mean(axis=0), axis=1).max()))
    return worst


@dataclass(frozen=True)
class TruthComparison:
    """Errors of a corrected demonstration against the truth (metres, seconds)."""

    hand_rmse_matched: float
    hand_rmse_corrected: float
    object_rmse_matched: float
    object_rmse_corrected: float
    gap_frames: int
    gap_rmse_interpolated: float
    gap_rmse_corrected: float
    relative_variation_matched: float
    relative_variation_corrected: float
    label_agreement: float
    start_error: float
    end_error: float

    def format(self) -> str:
        """A few lines for the terminal."""
        mm = 1e3
        lines = [
            f"hand RMSE:   matched {self.hand_rmse_matched * mm:6.2f} mm -> corrected "
            f"{self.hand_rmse_corrected * mm:6.2f} mm",
            f"object RMSE: matched {self.object_rmse_matched * mm:6.2f} mm -> corrected "
            f"{self.object_rmse_corrected * mm:6.2f} mm",
            f"hand occluded >= 0.5 s in manipulation ({self.gap_frames} frames): lerp/slerp "
            f"{self.gap_rmse_interpolated * mm:6.2f} mm -> corrected "
            f"{self.gap_rmse_corrected * mm:6.2f} mm",
            "hand-in-object variation over manipulation: "
            f"{self.relative_variation_matched * mm:.2f} mm -> "
            f"{self.relative_variation_corrected * mm:.2f} mm",
            f"segment labels agree on {self.label_agreement:.1%} of frames; manipulation "
            f"starts {self.start_error:+.3f} s, ends {self.end_error:+.3f} s from the truth",
        ]
        return "\n".join(lines)


def compare_to_truth(demo: CorrectedDemonstration, truth: GroundTruth) -> TruthComparison:
    """Errors of the matched input and of the corrected trajectories against the truth."""
    t = demo.hand.timestamps
    th, to = truth.poses_at(t)
    seg = demo.segmentation
    # the occlusions that the grasp constraint can bridge: inside a (true) manipulation
    gap = occluded_frames(demo.hand.observed, t, 0.5) & (truth.labels_at(t) == MANIPULATION)
    first = seg.manipulation_slices[0]
    true_manip = [(a, b) for lab, a, b in truth.segments if lab == MANIPULATION]
    return TruthComparison(
        hand_rmse_matched=rmse(demo.hand.positions, th.translation),
        hand_rmse_corrected=rmse(demo.result.hand.positions, th.translation),
        object_rmse_matched=rmse(demo.obj.positions, to.translation),
        object_rmse_corrected=rmse(demo.result.obj.positions, to.translation),
        gap_frames=int(gap.sum()),
        gap_rmse_interpolated=rmse(demo.hand.positions[gap], th.translation[gap]),
        gap_rmse_corrected=rmse(demo.result.hand.positions[gap], th.translation[gap]),
        relative_variation_matched=relative_variation(demo.hand, demo.obj, seg),
        relative_variation_corrected=relative_variation(demo.result.hand, demo.result.obj, seg),
        label_agreement=float(np.mean(truth.labels_at(t) == seg.labels)),
        start_error=float(t[first.start] - true_manip[0][0]),
        end_error=float(t[first.stop - 1] - true_manip[0][1]),
    )


def gap_and_object_errors(
    result: CorrectedDemonstration, truth: GroundTruth, gap: tuple[float, float]
) -> tuple[float, float]:
    """Position RMS errors (m) of a correction: the hand at the stamps inside ``gap`` (an
    occlusion, absolute times), and the object at every stamp."""
    t = result.hand.timestamps
    hand, obj = truth.poses_at(t)
    inside = (t > gap[0]) & (t < gap[1])
    return (
        rmse(result.result.hand.positions[inside], hand.translation[inside]),
        rmse(result.result.obj.positions, obj.translation),
    )


@dataclass(frozen=True)
class ArcCheck:
    """How a generated door opening compares with the door's true arc.

    Attributes
    ----------
    radius_error : float
        Largest deviation of the manipulation's TCP from the circle of the grasp point about
        the hinge axis, metres.
    sweep, opening : float
        Angle the TCP swept about the hinge, and the angle the door was demonstrated to open,
        radians.
    max_step : float
        Largest distance between consecutive TCP poses into, through and out of the
        manipulation, metres.
    """

    radius_error: float
    sweep: float
    opening: float
    max_step: float

    def format(self) -> str:
        return (
            f"generated door opening: off the true arc by {self.radius_error * 1e3:.1f} mm at "
            f"most, swept {np.degrees(self.sweep):.1f} deg (demonstrated "
            f"{np.degrees(self.opening):.1f}), largest step {self.max_step * 1e3:.1f} mm"
        )


def door_arc_check(
    geometry: DoorGeometry, placement: SE3, tcp: SE3, labels: Sequence[str], grasp: SE3
) -> ArcCheck:
    """Compare generated TCP poses with the arc of a door moved by ``placement`` (applied to
    the demonstrated scene's world frame), for the grasp ``grasp = T_door_tcp``."""
    m = np.asarray(labels) == MANIPULATION
    foot = placement.act(np.asarray(geometry.hinge_position))[0]
    axis = placement.rotation[0] @ np.asarray(geometry.hinge_axis)
    p = tcp.translation[m] - foot
    radial = p - np.outer(p @ axis, axis)
    g = grasp.translation[0]  # the hinge runs along x = -width / 2, y = 0 of the panel frame
    radius = float(np.hypot(g[0] + 0.5 * geometry.width, g[1]))
    e1 = radial[0] / np.linalg.norm(radial[0])
    e2 = np.cross(axis, e1)
    angle = np.unwrap(np.arctan2(radial @ e2, radial @ e1))
    inside = np.flatnonzero(m)
    steps = np.linalg.norm(np.diff(tcp.translation, axis=0), axis=1)
    return ArcCheck(
        radius_error=float(np.abs(np.linalg.norm(radial, axis=1) - radius).max()),
        sweep=float(angle[-1] - angle[0]),
        opening=float(geometry.opening_angle),
        max_step=float(steps[max(inside[0] - 1, 0) : inside[-1] + 1].max()),
    )


#: the standard normal's 97.5 % quantile: a two-sided 95 % interval
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval of a success rate (95 % by default).

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or ``n``
    successes, the outcomes a handful of robot trials often has (0 of 10 gives [0, 0.28]).

    Parameters
    ----------
    successes : int
        0 <= successes <= n.
    n : int
        Trials, >= 0 (0 gives [0, 1]: nothing is known).
    z : float
        The normal quantile of the interval's confidence.

    Returns
    -------
    (low, high) : tuple of float
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # at 0 or n successes the bound is exactly 0 or 1 (the formula gives it up to rounding)
    low = 0.0 if successes == 0 else float(centre - half)
    high = 1.0 if successes == n else float(centre + half)
    return low, high
