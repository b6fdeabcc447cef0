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
trackers watching (:mod:`demo2robot.sim.tracker`), with the sim-to-real gaps
(:class:`~demo2robot.sim.sim_to_real.SimToReal`) each room draws if asked. A
:class:`Demonstration` holds both sides, the raw streams and the truth;
:func:`write_demonstration` writes them as files side by side, the raw streams being all that
the robot's side may read.

Frames (see ``DESIGN.md``): the world frame is the robot's base/camera frame with **+x forward
(towards the object), +y left, +z up**. Poses are ``T_world_object`` and ``T_world_hand``, the
hand being the hand *marker* (what the hand tracker tracks); the grasp is ``T_object_hand``
(the marker in the object's frame), so that ``T_world_hand = T_world_object @ T_object_hand``
during manipulation. The palm (the frame that physically holds the object, with a gripper's
axes) is the marker without gaps; with them the marker is mounted turned and off the palm's
origin, and the palm slips a little on the object while it is moved.

Every random number comes from ``numpy.random.default_rng(seed)``, split into independent child
generators (geometry, motion, each stream's clock, noise, wobble, flips, and the gaps), so that
changing the tracker options leaves the true motion of a seed unchanged. The sim-to-real gaps
draw from generators of their own, so that they leave everything else unchanged: the marker's
mount of a session from ``numpy.random.default_rng([session, 31, task])``, a demonstration's
re-mount, slip and trackers' bias from the three children of
``numpy.random.default_rng([seed, 37, task])`` (``task`` the index in :data:`TASKS`).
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
from demo2robot.sim.human import sample_motion, sample_mount, sample_slip
from demo2robot.sim.sim_to_real import SimToReal, active
from demo2robot.sim.tasks import GEOMETRY_OF_TASK, TASKS, Geometry, sample_geometry
from demo2robot.sim.tracker import Bias, Gap, Generators, TrackerOptions, draw_bias, observe
from demo2robot.trajectory import Trajectory

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: Rate of the dense ground-truth clock (Hz).
TRUTH_RATE_HZ = 200.0

#: The forced hand gap leaves at least half of this (s) observed at each end of manipulation.
_FORCED_GAP_SLACK_S = 0.4

#: Seeds of a session's marker mount: ``default_rng([session, _MOUNT_TAG, task index])``.
_MOUNT_TAG = 31
#: Seeds of a demonstration's re-mount, slip and bias: ``default_rng([seed, _GAPS_TAG, task
#: index]).spawn(3)``.
_GAPS_TAG = 37


@dataclass(frozen=True, eq=False)
class DrawnGaps:
    """The sim-to-real gaps of one demonstration as drawn (the truth; never the robot's).

    Attributes
    ----------
    gaps : SimToReal
        The magnitudes they were drawn with.
    session : int
        The seed of the recording session (whose marker mount this is).
    mount : SE3 or None
        ``T_palm_marker``, length 1 (:func:`demo2robot.sim.human.sample_mount`); None: the
        marker is the palm.
    slip : ndarray, shape (3,), or None
        The palm's slip over the manipulation in the object's frame, m
        (:func:`demo2robot.sim.human.sample_slip`).
    bias : Bias or None
        The hand and object streams' constant position biases, world frame, m
        (:func:`demo2robot.sim.tracker.draw_bias`).
    """

    gaps: SimToReal
    session: int
    mount: SE3 | None
    slip: FloatArray | None
    bias: Bias | None

    def record(self) -> dict[str, object]:
        """As JSON: the magnitudes and what was drawn (``truth_sim_to_real.json``)."""

        def pose(T: SE3 | None) -> dict[str, list[float]] | None:
            if T is None:
                return None
            return {
                "position": T.translation[0].tolist(),
                "quaternion_xyzw": T.quat_xyzw[0].tolist(),
            }

        return {
            "sim_to_real": self.gaps.record(),
            "session": self.session,
            "marker_in_palm": pose(self.mount),
            "marker_mount_angle_deg": (
                None if self.mount is None else float(np.rad2deg(self.mount.rotation_angle()[0]))
            ),
            "slip_in_object_m": None if self.slip is None else self.slip.tolist(),
            "bias_m": None
            if self.bias is None
            else {"hand": self.bias.hand.tolist(), "object": self.bias.object.tolist()},
        }


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A simulated demonstration: what the trackers saw and what really happened.

    Attributes
    ----------
    task : str
        One of :data:`TASKS`.
    hand : Trajectory
        Raw hand-marker track ``T_world_hand``, as a tracker writes it: own clock, noise, marker
        wobble, bias, sign flips, gaps as missing samples (all samples ``observed``).
    object : Trajectory
        Raw object track ``T_world_object``.
    truth_hand : Trajectory
        True pose of the hand marker's mount, what the hand tracker tracks (no wobble, no
        noise, no bias), on a dense 200 Hz clock covering the whole demonstration. Without
        sim-to-real gaps this is the palm.
    truth_object : Trajectory
        True object pose on the same clock.
    grasp : SE3
        True ``T_object_hand`` (the marker in the object's frame) when the grasp is made, at the
        start of the manipulation, length 1; it stays so during the manipulation unless the
        hand slips.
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
    truth_palm : Trajectory or None
        True pose of the palm (the frame that holds the object, with a gripper's axes: +z the
        approach) on the truth's clock; equal to :attr:`truth_hand` without a marker mount.
    palm_grasp : SE3 or None
        True ``T_object_palm`` when the grasp is made, length 1.
    sim_to_real : DrawnGaps or None
        The sim-to-real gaps as drawn; None without any of the demonstrator's (the marker's
        mount, the slip, the bias).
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
    truth_palm: Trajectory | None = None
    palm_grasp: SE3 | None = None
    sim_to_real: DrawnGaps | None = None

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
    gaps: SimToReal | None = None,
    session: int | None = None,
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
    gaps : SimToReal, optional
        The sim-to-real gaps to draw: the marker mounted turned and off the palm
        (re-mounted per demonstration), the hand slipping on the object over the
        manipulation, each tracker stream biased. None or :meth:`SimToReal.none`: no gaps,
        exactly the demonstration of old. (The mesh error and the physics' spread are drawn
        elsewhere: :func:`demo2robot.sim.knowledge.given_mesh`,
        :func:`demo2robot.sim.tasks.drawn_physics`.)
    session : int, optional
        The seed of the recording session whose marker mount this demonstration shares
        (:func:`write_demonstrations` passes its first seed); by default ``seed``.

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
    drawn: DrawnGaps | None = None
    on = active(gaps)
    if on is not None:
        session_seed = seed if session is None else session
        task_index = TASKS.index(task)
        rng_session = np.random.default_rng([session_seed, _MOUNT_TAG, task_index])
        rng_remount, rng_slip, rng_bias = np.random.default_rng(
            [seed, _GAPS_TAG, task_index]
        ).spawn(3)
        mount = sample_mount(rng_session, rng_remount, on)
        slip = sample_slip(rng_slip, geometry, on.in_hand_slip_mm)
        bias = draw_bias(rng_bias, 1e-3 * on.tracker_bias_mm)
        if mount is not None or slip is not None or bias is not None:  # the demonstrator's
            drawn = DrawnGaps(on, session_seed, mount, slip, bias)
    motion = sample_motion(
        rng_motion,
        geometry,
        duration,
        mount=None if drawn is None else drawn.mount,
        slip=None if drawn is None else drawn.slip,
    )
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
    truth_palm = (
        truth_hand
        if motion.mount is None
        else Trajectory.from_poses(t_truth, motion.palm_at(tau_truth), name="truth_palm")
    )
    duration = float(tau_truth[-1])

    # What the trackers report.
    seen = observe(
        motion.hand_at,
        motion.object_at,
        duration,
        opts,
        Generators(*rng_tracker),
        forced,
        bias=None if drawn is None else drawn.bias,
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
        grasp=motion.marker_grasp,
        segments=segments,
        gaps=seen.gaps,
        geometry=geometry,
        seed=seed,
        hand_outliers=seen.hand_outliers,
        object_outliers=seen.object_outliers,
        truth_palm=truth_palm,
        palm_grasp=motion.grasp,
        sim_to_real=drawn,
    )


def write_demonstration(demo: Demonstration, folder: str | Path) -> None:
    """Write a demonstration folder.

    Writes ``hand.tum`` and ``object.tum`` (the raw streams, a demonstration folder as
    ``DESIGN.md`` defines it), and the truth: ``truth_hand.tum`` (the true pose of what the hand
    tracker tracks: the marker), ``truth_object.tum``, ``truth_segments.csv`` (header
    ``label,start,end``), ``truth_gaps.csv`` (the occlusions, header ``stream,start,end``) and
    ``truth_grasp.json`` (``position``, ``quaternion_xyzw`` of ``T_object_hand``, the marker
    in the object's frame when the grasp is made, plus ``task`` and ``seed``).

    A demonstration with sim-to-real gaps also gets ``truth_palm.tum`` (the true palm, the
    frame that holds the object), the keys ``frame`` (``"marker"``) and ``palm`` (the palm's
    ``position`` and ``quaternion_xyzw`` in the object's frame) in ``truth_grasp.json``, and
    ``truth_sim_to_real.json`` (:meth:`DrawnGaps.record`). Without gaps the files are exactly
    those of old.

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
    drawn = demo.sim_to_real
    if drawn is not None and demo.truth_palm is not None:
        write_tum(out / "truth_palm.tum", demo.truth_palm)
    with open(out / "truth_segments.csv", "w", newline="") as fh:
        fh.write("label,start,end\n")
        fh.writelines(f"{label},{t0:.9f},{t1:.9f}\n" for label, t0, t1 in demo.segments)
    with open(out / "truth_gaps.csv", "w", newline="") as fh:
        fh.write("stream,start,end\n")
        fh.writelines(f"{g.stream},{g.start:.9f},{g.end:.9f}\n" for g in demo.gaps)
    grasp: dict[str, object] = {
        "position": demo.grasp.translation[0].tolist(),
        "quaternion_xyzw": demo.grasp.quat_xyzw[0].tolist(),
        "task": demo.task,
        "seed": demo.seed,
    }
    if drawn is not None:
        grasp["frame"] = "marker"
        if demo.palm_grasp is not None:
            grasp["palm"] = {
                "position": demo.palm_grasp.translation[0].tolist(),
                "quaternion_xyzw": demo.palm_grasp.quat_xyzw[0].tolist(),
            }
        (out / "truth_sim_to_real.json").write_text(json.dumps(drawn.record(), indent=2) + "\n")
    (out / "truth_grasp.json").write_text(json.dumps(grasp, indent=2) + "\n")
    logger.info("wrote demonstration %s (seed %d) to %s", demo.task, demo.seed, out)


def write_demonstrations(
    task: str,
    folder: str | Path,
    seeds: Sequence[int],
    duration: float | None = None,
    hand_gap: float | None = None,
    *,
    gaps: SimToReal | None = None,
    tracker: TrackerOptions | None = None,
) -> tuple[Geometry, list[Path]]:
    """Demonstrations of one object written into ``folder``: the object of the first seed,
    one demonstration per seed (:func:`simulate`, with ``hand_gap`` seconds of the hand
    occluded in the middle of the manipulation if given), each in a folder
    ``{task}{index:02d}`` (:func:`write_demonstration`).

    With ``gaps``, all are recorded in one session (the first seed's): the marker is strapped
    on the same way for all, re-mounted by the jitter between them; each draws its own slip
    and bias. None (the default) or :meth:`SimToReal.none`: no gaps. ``tracker`` is
    :func:`simulate`'s.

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
            task,
            seed,
            geometry=geometry,
            duration=duration,
            hand_gap_in_manipulation=hand_gap,
            tracker=tracker,
            gaps=gaps,
            session=seeds[0],
        )
        write_demonstration(demo, out)
        folders.append(out)
    return geometry, folders
