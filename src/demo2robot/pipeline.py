"""The chain of steps that exists so far, composed: load, time-match, segment, correct; and
the demonstrated grasps of corrected demonstrations for grasp adaption."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from demo2robot.align import match
from demo2robot.correct import CorrectionResult, CorrectOptions, correct
from demo2robot.errors import InputError
from demo2robot.io import read_corrected, read_trajectory
from demo2robot.io.outputs import atomic_directory, write_correction
from demo2robot.se3 import SE3
from demo2robot.segment import Segmentation, SegmentOptions, segment
from demo2robot.trajectory import Trajectory

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PipelineOptions:
    """Options of every step.

    Attributes
    ----------
    segment : SegmentOptions
    correct : CorrectOptions
    """

    segment: SegmentOptions = field(default_factory=SegmentOptions)
    correct: CorrectOptions = field(default_factory=CorrectOptions)


@dataclass(frozen=True, eq=False)
class CorrectedDemonstration:
    """Everything the chain produced for one demonstration.

    Attributes
    ----------
    raw_hand, raw_object : Trajectory
        As read.
    hand, obj : Trajectory
        Time-matched (lerp/slerp filled), before correction.
    segmentation : Segmentation
    result : CorrectionResult
        Corrected trajectories and grasps.
    """

    raw_hand: Trajectory
    raw_object: Trajectory
    hand: Trajectory
    obj: Trajectory
    segmentation: Segmentation
    result: CorrectionResult

    def segment_times(self) -> list[tuple[float, float]]:
        """Stamps ``(start, end)`` of the manipulation segments."""
        t = self.hand.timestamps
        return [(float(t[s.start]), float(t[s.stop - 1])) for s in self.result.segments]


def correct_trajectories(
    raw_hand: Trajectory, raw_object: Trajectory, options: PipelineOptions | None = None
) -> CorrectedDemonstration:
    """Time-match, segment and correct a raw hand/object pair (paper §IV)."""
    opt = options or PipelineOptions()
    hand, obj = match(raw_hand, raw_object)
    seg = segment(hand, obj, opt.segment)
    result = correct(hand, obj, seg, opt.correct)
    return CorrectedDemonstration(raw_hand, raw_object, hand, obj, seg, result)


def correct_files(
    hand_path: str | Path, object_path: str | Path, options: PipelineOptions | None = None
) -> CorrectedDemonstration:
    """:func:`correct_trajectories` on two trajectory files (TUM or CSV)."""
    return correct_trajectories(read_trajectory(hand_path), read_trajectory(object_path), options)


def solver_record(result: CorrectionResult) -> dict[str, Any]:
    """The solver summary as plain data (for ``grasp.json``)."""
    s = result.summary
    return {
        "iterations": s.iterations,
        "initial_cost": s.initial_cost,
        "final_cost": s.final_cost,
        "converged": s.converged,
        "seconds": s.seconds,
    }


def write_outputs(
    demo: CorrectedDemonstration,
    out: str | Path,
    also: Sequence[Callable[[Path], None]] = (),
) -> Path:
    """Write the outputs of ``demo2robot correct`` into ``out`` atomically; returns ``out``.

    ``also`` are further writers, each called with the (temporary) output folder before it
    replaces ``out``, so that their files are part of the same all-or-nothing write.
    """
    out = Path(out)
    with atomic_directory(out) as tmp:
        write_correction(
            tmp,
            demo.result.hand,
            demo.result.obj,
            demo.segmentation.labels,
            demo.result.grasps,
            demo.segment_times(),
            {"solver": solver_record(demo.result)},
        )
        for writer in also:
            writer(tmp)
    log.info("wrote %s", out)
    return out


def load_demonstrated_grasps(folders: Sequence[str | Path]) -> SE3:
    """``X_G`` (eq. 4) of several corrected demonstrations of one object: ``T_object_hand``
    at every manipulation frame of the outputs of ``demo2robot correct`` in ``folders``.

    Raises
    ------
    InputError
        If a folder is not such an output or has no manipulation frame.
    """
    from demo2robot.grasp import demonstrated_grasps

    parts = []
    for folder in folders:
        hand, obj, labels = read_corrected(folder)
        grasps = demonstrated_grasps(hand, obj, labels)
        if len(grasps) == 0:
            raise InputError("no manipulation frame in segments.csv", Path(folder) / "segments.csv")
        parts.append(grasps)
    if not parts:
        raise InputError("no demonstration folder given")
    return SE3.concatenate(parts)
