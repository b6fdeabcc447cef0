"""A seeded simulator of a human demonstration as a robot's trackers observe it: the
simulation's rooms put together.

A human reaches for an object, manipulates it (carries a cereal box onto a shelf, puts a bowl into
an open drawer, opens a swivel door, pulls a drawer, or slides a sliding door open: the paper's
five tasks) and retreats. A marker on the back of the hand and a model-based object tracker
report the hand and the object pose, each on its own jittered ~30 Hz clock, with noise, a slowly
wobbling hand marker, occlusion gaps and random quaternion sign flips. The ground truth (dense
200 Hz poses, the true grasp and the true segments) comes with the raw streams, so that every later
step of the pipeline can be scored.

This module only composes the rooms (``DESIGN.md``, "The simulation's rooms"): the world
(:mod:`demo2robot.sim.tasks`), the person acting in it (:mod:`demo2robot.sim.human`) and the
trackers watching (:mod:`demo2robot.sim.tracker`). A :class:`Demonstration` holds both sides,
the raw streams and the truth; :func:`write_demonstration` writes them as files side by side,
the raw streams being all that the robot's side may read.

Frames (see ``DESIGN.md``): the world frame is the robot's base/camera frame with **+x forward
(towards the object), +y left, +z up**. Poses are ``T_world_object`` and ``T_world_hand``; the grasp
is ``T_object_hand`` (the hand *marker* in the object's frame), so that
``T_world_hand = T_world_object @ T_object_hand`` during manipulation.

Every random number comes from ``numpy.random.default_rng(seed)``, split into independent child
generators (geometry, motion, each stream's clock, noise, wobble, flips, and the gaps), so that
changing the tracker options leaves the true motion of a seed unchanged.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from demo2robot.io.tum import write_tum
from demo2robot.se3 import SE3, interpolate
from demo2robot.sim.human import sample_motion
from demo2robot.sim.tasks import GEOMETRY_OF_TASK, TASKS, Geometry, sample_geometry
from demo2robot.sim.tracker import Gap, Generators, TrackerOptions, observe
from demo2robot.trajectory import Trajectory

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: Rate of the dense ground-truth clock (Hz).
TRUTH_RATE_HZ = 200.0

#: The forced hand gap leaves at least half of this (s) observed at each end of manipulation.
_FORCED_GAP_SLACK_S = 0.4


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A simulated demonstration: what the trackers saw and what really happened.

    Attributes
    ----------
    task : str
        One of :data:`TASKS`.
    hand : Trajectory
        Raw hand-marker track ``T_world_hand``, as a tracker writes it: own clock, noise, marker
        wobble, sign flips, gaps as missing samples (all samples ``observed``).
    object : Trajectory
        Raw object track ``T_world_object``.
    truth_hand : Trajectory
        True pose of the marker's nominal mount (no wobble, no noise) on a dense 200 Hz clock
        covering the whole demonstration.
    truth_object : Trajectory
        True object pose on the same clock.
    grasp : SE3
        True ``T_object_hand`` during manipulation, length 1.
    segments : tuple of (str, float, float)
        True ``(label, start, end)`` in absolute time, in order and contiguous, covering the
        truth's span: ``reach`` until the object starts to move, ``manipulation`` while it
        moves, ``retreat`` after.
    gaps : tuple of Gap
        The occlusion intervals of both streams, sorted by start.
    geometry : Geometry
        The task's scene, in the world frame (the numbers a physics scene is built from).
    seed : int
        The seed the demonstration was simulated with.
    hand_outliers, object_outliers : ndarray of float
        Stamps of the raw samples that are gross tracker failures
        (:attr:`TrackerOptions.hand_outliers`), those an occlusion hides left out.
    """

    task: str
    hand: Trajectory
    object: Trajectory
    truth_hand: Trajectory
    truth_object: Trajectory
    grasp: SE3
    segments: tuple[tuple[str, float, float], ...]
    gaps: tuple[Gap, ...]
    geometry: Geometry
    seed: int = 0
    hand_outliers: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(0))
    object_outliers: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @property
    def start(self) -> float:
        """First stamp of the truth (s, absolute)."""
        return float(self.truth_hand.timestamps[0])

    @property
    def end(self) -> float:
        """Last stamp of the truth (s, absolute)."""
        return float(self.truth_hand.timestamps[-1])

    def truth_at(self, t: ArrayLike) -> tuple[SE3, SE3]:
        """True hand and object poses at arbitrary times, interpolating the dense truth.

        Parameters
        ----------
        t : array-like, shape (m,) or scalar
            Absolute times inside ``[start, end]``.

        Returns
        -------
        T_world_hand, T_world_object : SE3, length m each
        """
        q = np.atleast_1d(np.asarray(t, dtype=np.float64))
        hand = interpolate(self.truth_hand.timestamps, self.truth_hand.poses, q)
        obj = interpolate(self.truth_object.timestamps, self.truth_object.poses, q)
        return hand, obj

    def labels_at(self, t: ArrayLike) -> NDArray[np.str_]:
        """True segment labels at times ``t``.

        A time on a boundary belongs to the later segment, except the very end, which belongs to
        the last one.

        Parameters
        ----------
        t : array-like, shape (m,) or scalar
            Absolute times inside ``[start, end]``.

        Returns
        -------
        ndarray of str, shape (m,), dtype ``<U12``
        """
        q = np.atleast_1d(np.asarray(t, dtype=np.float64))
        lo, hi = self.segments[0][1], self.segments[-1][2]
        if q.size and (q.min() < lo or q.max() > hi):
            raise ValueError(f"times must lie in [{lo}, {hi}]")
        starts = np.array([s[1] for s in self.segments[1:]])
        idx = np.searchsorted(starts, q, side="right")
        names = np.array([s[0] for s in self.segments], dtype="<U12")
        return names[idx]


def simulate(
    task: str,
    seed: int = 0,
    *,
    tracker: TrackerOptions | None = None,
    hand_gap_in_manipulation: float | None = None,
    geometry: Geometry | None = None,
    duration: float | None = None,
) -> Demonstration:
    """Simulate one demonstration of a task and how the trackers see it.

    Parameters
    ----------
    task : {"cereal", "bowl", "door", "drawer", "slide"}
        What the human does: carry a cereal box onto a shelf, put a bowl into an open drawer,
        open a swivel door, pull a drawer open, or slide a sliding door open.
    seed : int, default 0
        Seeds ``numpy.random.default_rng``; the same seed and options give identical arrays.
    tracker : TrackerOptions, optional
        The tracker model; defaults to ``TrackerOptions()``.
    hand_gap_in_manipulation : float, optional
        If given, the hand stream misses this many seconds centred in the manipulation segment
        (in addition to the random gaps, which never overlap it).
    geometry : Geometry, optional
        The scene to demonstrate in, instead of one drawn from ``seed``: several
        demonstrations of one object (the seed still draws the motion, grasp and tracker).
    duration : float, optional
        Total length of the demonstration, seconds (at least 2): the drawn phases are scaled
        in proportion. By default they add up to 4.8-8.9 s.

    Returns
    -------
    Demonstration

    Raises
    ------
    ValueError
        For an unknown task, or a forced gap that is not positive or longer than the
        manipulation segment minus 0.4 s.
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    opts = TrackerOptions() if tracker is None else tracker
    rng_geometry, rng_motion, *rng_tracker = np.random.default_rng(seed).spawn(11)

    # The world, and the person acting in it.
    if geometry is None:
        geometry = sample_geometry(task, rng_geometry)
    elif not isinstance(geometry, GEOMETRY_OF_TASK[task]):
        raise ValueError(f"a {task} needs a {GEOMETRY_OF_TASK[task].__name__}")
    if duration is not None and not (math.isfinite(duration) and duration >= 2.0):
        raise ValueError(f"duration must be at least 2 s, got {duration!r}")
    motion = sample_motion(rng_motion, geometry, duration)
    b = motion.phases
    manipulation = float(b[4] - b[3])

    forced: tuple[float, float] | None = None
    if hand_gap_in_manipulation is not None:
        d = float(hand_gap_in_manipulation)
        longest = manipulation - _FORCED_GAP_SLACK_S
        if not (math.isfinite(d) and 0 < d <= longest):
            raise ValueError(
                f"hand_gap_in_manipulation must lie in (0, {longest:.3f}] s for this "
                f"demonstration (manipulation lasts {manipulation:.3f} s), got {d!r}"
            )
        centre = 0.5 * float(b[3] + b[4])
        forced = (centre - 0.5 * d, centre + 0.5 * d)

    # Dense truth.
    n_truth = int(np.ceil(motion.duration * TRUTH_RATE_HZ)) + 1
    tau_truth = np.arange(n_truth) / TRUTH_RATE_HZ
    t0 = opts.time_origin
    t_truth = t0 + tau_truth
    truth_hand = Trajectory.from_poses(t_truth, motion.hand_at(tau_truth), name="truth_hand")
    truth_object = Trajectory.from_poses(t_truth, motion.object_at(tau_truth), name="truth_object")
    duration = float(tau_truth[-1])

    # What the trackers report.
    seen = observe(
        motion.hand_at, motion.object_at, duration, opts, Generators(*rng_tracker), forced
    )

    segments = (
        ("reach", float(t_truth[0]), t0 + float(b[3])),
        ("manipulation", t0 + float(b[3]), t0 + float(b[4])),
        ("retreat", t0 + float(b[4]), float(t_truth[-1])),
    )
    logger.debug(
        "simulated %s seed %d: %.2f s, %d hand and %d object samples, %d gaps",
        task,
        seed,
        duration,
        len(seen.hand),
        len(seen.object),
        len(seen.gaps),
    )
    return Demonstration(
        task=task,
        hand=seen.hand,
        object=seen.object,
        truth_hand=truth_hand,
        truth_object=truth_object,
        grasp=motion.grasp,
        segments=segments,
        gaps=seen.gaps,
        geometry=geometry,
        seed=seed,
        hand_outliers=seen.hand_outliers,
        object_outliers=seen.object_outliers,
    )


def write_demonstration(demo: Demonstration, folder: str | Path) -> None:
    """Write a demonstration folder.

    Writes ``hand.tum`` and ``object.tum`` (the raw streams, a demonstration folder as
    ``DESIGN.md`` defines it), and the truth: ``truth_hand.tum``, ``truth_object.tum``,
    ``truth_segments.csv`` (header ``label,start,end``), ``truth_gaps.csv`` (header
    ``stream,start,end``) and ``truth_grasp.json`` (``position``, ``quaternion_xyzw`` of
    ``T_object_hand``, plus ``task`` and ``seed``).

    Parameters
    ----------
    demo : Demonstration
    folder : str or Path
        Created if missing; existing files of these names are overwritten.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    write_tum(out / "hand.tum", demo.hand)
    write_tum(out / "object.tum", demo.object)
    write_tum(out / "truth_hand.tum", demo.truth_hand)
    write_tum(out / "truth_object.tum", demo.truth_object)
    with open(out / "truth_segments.csv", "w", newline="") as fh:
        fh.write("label,start,end\n")
        fh.writelines(f"{label},{t0:.9f},{t1:.9f}\n" for label, t0, t1 in demo.segments)
    with open(out / "truth_gaps.csv", "w", newline="") as fh:
        fh.write("stream,start,end\n")
        fh.writelines(f"{g.stream},{g.start:.9f},{g.end:.9f}\n" for g in demo.gaps)
    grasp = {
        "position": demo.grasp.translation[0].tolist(),
        "quaternion_xyzw": demo.grasp.quat_xyzw[0].tolist(),
        "task": demo.task,
        "seed": demo.seed,
    }
    (out / "truth_grasp.json").write_text(json.dumps(grasp, indent=2) + "\n")
    logger.info("wrote demonstration %s (seed %d) to %s", demo.task, demo.seed, out)


def write_demonstrations(
    task: str,
    folder: str | Path,
    seeds: Sequence[int],
    duration: float | None = None,
    hand_gap: float | None = None,
) -> tuple[Geometry, list[Path]]:
    """Demonstrations of one object written into ``folder``: the object of the first seed,
    one demonstration per seed (:func:`simulate`, with ``hand_gap`` seconds of the hand
    occluded in the middle of the manipulation if given), each in a folder
    ``{task}{index:02d}`` (:func:`write_demonstration`).

    Returns
    -------
    geometry : Geometry
        The object's scene.
    folders : list of Path
    """
    if not seeds:
        raise ValueError("need at least one seed")
    geometry = simulate(task, seeds[0]).geometry
    folders = []
    for index, seed in enumerate(seeds):
        out = Path(folder) / f"{task}{index:02d}"
        out.mkdir(parents=True)
        demo = simulate(
            task, seed, geometry=geometry, duration=duration, hand_gap_in_manipulation=hand_gap
        )
        write_demonstration(demo, out)
        folders.append(out)
    return geometry, folders
