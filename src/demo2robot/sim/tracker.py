"""What the cameras report: the robot's trackers watching a demonstration.

The third of the simulation's rooms (``DESIGN.md``, "The simulation's rooms"). A marker on
the back of the hand and a model-based object tracker report the hand and the object pose, each
on its own jittered ~30 Hz clock, with noise, a slowly wobbling hand marker, occlusion gaps,
random quaternion sign flips and, if asked, a constant bias of each stream's position
(:func:`draw_bias`, a sim-to-real gap) and gross failures (outliers). Its output, the two raw
streams, is what the robot's side sees of a demonstration (as ``hand.tum`` and ``object.tum``).

The tracker sees the true motion only as poses at the times it samples them (:func:`observe`
takes the hand's and the object's true poses as functions of time): it knows nothing of the
world's geometry (:mod:`demo2robot.sim.tasks`), of the grasp or how the person moves
(:mod:`demo2robot.sim.human`), or of the physics, and imports none of them.

Every random number comes from generators it is handed (:class:`Generators`), one per kind
of error and stream, so that changing the tracker options leaves the true motion unchanged.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot.se3 import SE3
from demo2robot.trajectory import Trajectory

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: Random gaps keep this far (s) from both ends of the demonstration.
_EDGE_MARGIN_S = 0.3
#: Minimum time (s) between any two occlusion gaps (of either stream).
_GAP_SEPARATION_S = 0.2
#: Stream samples keep at least this far (s) inside the truth's time span.
_STAMP_MARGIN_S = 1e-3


# -- the tracker's model ------------------------------------------------------------------------


@dataclass(frozen=True)
class TrackerOptions:
    """How the robot's trackers observe the demonstration.

    Attributes
    ----------
    rate_hz : float
        Nominal rate of each stream (Hz). The hand and the object stream run on separate clocks:
        each draws its own rate in ``rate_hz * (1 ± rate_spread)`` and its own start offset.
    rate_spread : float
        Relative spread of the two streams' actual rates (0.01: 29.7 to 30.3 Hz at 30 Hz).
    jitter_s : float
        Standard deviation of the per-sample timestamp jitter (s), clipped to ±3 σ and to
        ±0.3 of a sample period so that stamps stay strictly increasing.
    hand_noise_m : float
        Standard deviation of the hand's position noise per axis (m), in the world frame.
    hand_noise_rad : float
        Standard deviation of the hand's rotation noise per axis (rad): each measured orientation
        is ``R @ Exp(w)``, ``w ~ N(0, hand_noise_rad² I)``.
    object_noise_m : float
        Standard deviation of the object's position noise per axis (m).
    object_noise_rad : float
        Standard deviation of the object's rotation noise per axis (rad), right-multiplied.
    flip_probability : float
        Probability that an output quaternion is written as ``-q`` (each sample independently).
    wobble_m : float
        Amplitude per axis of the slow sinusoidal offset of the hand marker from its nominal
        mount on the hand (m), in the hand's frame.
    wobble_rad : float
        Amplitude per axis of the marker's slow rotation offset (rad).
    wobble_hz : float
        Frequency of the wobble (Hz); each of the six components gets a random phase and a
        frequency in ``wobble_hz * [0.8, 1.2]``.
    random_gaps : int
        Number of random occlusion gaps per stream, placed anywhere except within 0.3 s of the
        demonstration's ends, at least 0.2 s away from any other gap of either stream (so the
        hand and the object are never occluded at once). When no room is left (after 100 tries)
        fewer are placed and a warning is logged.
    min_gap_s : float
        Shortest random gap (s).
    max_gap_s : float
        Longest random gap (s).
    time_origin : float
        Absolute time (s, UNIX-like) at which the demonstration starts.
    hand_outliers, object_outliers : float
        Fraction of each stream's samples replaced by a gross tracker failure: half of them
        (drawn at random) the pose turned half a turn about a random axis, the others the
        position moved :attr:`outlier_jump_m` in a random direction. 0 by default.
    outlier_jump_m : float
        How far a jump outlier moves the position (m).
    """

    rate_hz: float = 30.0
    rate_spread: float = 0.01
    jitter_s: float = 0.003
    hand_noise_m: float = 0.004
    hand_noise_rad: float = float(np.deg2rad(2.5))
    object_noise_m: float = 0.0015
    object_noise_rad: float = float(np.deg2rad(1.0))
    flip_probability: float = 0.2
    wobble_m: float = 0.002
    wobble_rad: float = float(np.deg2rad(1.5))
    wobble_hz: float = 0.3
    random_gaps: int = 1
    min_gap_s: float = 0.3
    max_gap_s: float = 1.5
    time_origin: float = 1.7e9
    hand_outliers: float = 0.0
    object_outliers: float = 0.0
    outlier_jump_m: float = 0.3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz!r}")
        if not 0 <= self.rate_spread < 0.5:
            raise ValueError(f"rate_spread must lie in [0, 0.5), got {self.rate_spread!r}")
        for name in (
            "jitter_s",
            "hand_noise_m",
            "hand_noise_rad",
            "object_noise_m",
            "object_noise_rad",
            "wobble_m",
            "wobble_rad",
            "wobble_hz",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0 <= self.flip_probability <= 1:
            raise ValueError(f"flip_probability must lie in [0, 1], got {self.flip_probability!r}")
        if int(self.random_gaps) != self.random_gaps or self.random_gaps < 0:
            raise ValueError(
                f"random_gaps must be a non-negative integer, got {self.random_gaps!r}"
            )
        if not 0 < self.min_gap_s <= self.max_gap_s:
            raise ValueError(
                f"need 0 < min_gap_s <= max_gap_s, got {self.min_gap_s!r} and {self.max_gap_s!r}"
            )
        if not math.isfinite(self.time_origin):
            raise ValueError(f"time_origin must be finite, got {self.time_origin!r}")
        for name in ("hand_outliers", "object_outliers"):
            if not 0 <= getattr(self, name) <= 0.5:
                raise ValueError(f"{name} must lie in [0, 0.5], got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Gap:
    """An occlusion interval of one stream: no sample of it has ``start < t < end``.

    Attributes
    ----------
    stream : {"hand", "object"}
    start, end : float
        Absolute times (s).
    """

    stream: Literal["hand", "object"]
    start: float
    end: float

    @property
    def duration(self) -> float:
        """``end - start`` (s)."""
        return self.end - self.start


# -- what a stream reports --------------------------------------------------------------------


def _stream_clock(rng: np.random.Generator, opts: TrackerOptions, duration: float) -> FloatArray:
    """Sample times (s since the start) of one stream: own rate, offset and jitter."""
    rate = opts.rate_hz * (1.0 + rng.uniform(-opts.rate_spread, opts.rate_spread))
    dt = 1.0 / rate
    clip = min(3.0 * opts.jitter_s, 0.3 * dt)
    offset = _STAMP_MARGIN_S + clip + rng.uniform(0.0, dt)
    n = int(np.floor((duration - _STAMP_MARGIN_S - clip - offset) * rate)) + 1
    nominal = offset + np.arange(max(n, 0)) * dt
    jitter = np.clip(rng.normal(0.0, opts.jitter_s, size=nominal.shape), -clip, clip)
    return nominal + jitter


def perturb(rng: np.random.Generator, poses: SE3, noise_m: float, noise_rad: float) -> SE3:
    """Poses as a tracker measures them: each rotation times ``Exp(w)``, ``w ~ N(0, noise_rad²
    I)``, each position plus ``N(0, noise_m² I)`` (world frame)."""
    n = len(poses)
    dR = Rotation.from_rotvec(rng.normal(0.0, noise_rad, size=(n, 3))).as_matrix()
    return SE3(poses.rotation @ dR, poses.translation + rng.normal(0.0, noise_m, size=(n, 3)))


def _wobble(rng: np.random.Generator, opts: TrackerOptions, tau: FloatArray) -> SE3:
    """``T_hand_marker``: the slowly wobbling marker offset at times ``tau``."""
    phase = rng.uniform(0.0, 2.0 * np.pi, size=6)
    freq = opts.wobble_hz * rng.uniform(0.8, 1.2, size=6)
    wave = np.sin(2.0 * np.pi * np.outer(tau, freq) + phase)
    amplitude = np.array([opts.wobble_m] * 3 + [opts.wobble_rad] * 3)
    w = wave * amplitude
    return SE3(Rotation.from_rotvec(w[:, 3:]).as_matrix(), w[:, :3])


def _gross_failures(
    rng: np.random.Generator, poses: SE3, fraction: float, opts: TrackerOptions
) -> tuple[SE3, NDArray[np.intp]]:
    """``poses`` with ``fraction`` of them replaced by gross tracker failures (a half turn
    about a random axis, or a jump), and the indices replaced, sorted."""
    n = len(poses)
    bad = np.sort(rng.choice(n, size=round(fraction * n), replace=False))
    R, p = poses.rotation.copy(), poses.translation.copy()
    flip = rng.random(len(bad)) < 0.5
    axes = rng.normal(size=(len(bad), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    turn = Rotation.from_rotvec(np.pi * axes[flip]).as_matrix()
    R[bad[flip]] = R[bad[flip]] @ turn
    p[bad[~flip]] += opts.outlier_jump_m * axes[~flip]
    return SE3(R, p), bad


def _to_trajectory(
    rng: np.random.Generator, t: FloatArray, poses: SE3, flip_probability: float, name: str
) -> Trajectory:
    q = poses.quat_xyzw
    flip = rng.random(len(t)) < flip_probability
    q[flip] *= -1.0
    return Trajectory(t, poses.translation, q, np.ones(len(t), dtype=bool), name)


def _overlaps(a0: float, a1: float, spans: list[tuple[float, float]], margin: float) -> bool:
    return any(a0 < s1 + margin and s0 < a1 + margin for s0, s1 in spans)


def _place_gaps(
    rng: np.random.Generator,
    opts: TrackerOptions,
    duration: float,
    forced: tuple[float, float] | None,
) -> list[tuple[Literal["hand", "object"], float, float]]:
    """Occlusion intervals (s since the start): the forced hand gap, then random ones."""
    gaps: list[tuple[Literal["hand", "object"], float, float]] = []
    if forced is not None:
        gaps.append(("hand", *forced))
    lo, hi = _EDGE_MARGIN_S, duration - _EDGE_MARGIN_S
    streams: tuple[Literal["hand", "object"], ...] = ("hand", "object")
    for _ in range(int(opts.random_gaps)):
        for stream in streams:
            for _attempt in range(100):
                length = rng.uniform(opts.min_gap_s, opts.max_gap_s)
                if hi - lo <= length:
                    continue
                start = rng.uniform(lo, hi - length)
                spans = [(g[1], g[2]) for g in gaps]
                if not _overlaps(start, start + length, spans, _GAP_SEPARATION_S):
                    gaps.append((stream, start, start + length))
                    break
            else:
                logger.warning(
                    "no room for another random %s gap; placed %d gaps", stream, len(gaps)
                )
    return gaps


class Bias(NamedTuple):
    """Each stream's constant position bias over one demonstration (world frame, m): the
    calibration and model-fitting errors that noise does not average away."""

    hand: FloatArray
    object: FloatArray


def draw_bias(rng: np.random.Generator, largest_m: float) -> Bias | None:
    """The two streams' biases of one demonstration: for each (hand first), a direction
    uniform on the sphere and a length uniform in ``[0.5, 1] * largest_m``.

    Returns
    -------
    Bias, or None when ``largest_m`` is 0 (``rng`` draws the same numbers either way)
    """
    directions = rng.normal(size=(2, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    lengths = rng.uniform(0.5, 1.0, size=2) * largest_m
    if not largest_m:
        return None
    hand, obj = directions * lengths[:, None]
    return Bias(hand, obj)


class Generators(NamedTuple):
    """The tracker's independent random generators, one per stream and kind of error."""

    hand_clock: np.random.Generator
    object_clock: np.random.Generator
    hand_noise: np.random.Generator
    object_noise: np.random.Generator
    wobble: np.random.Generator
    hand_flip: np.random.Generator
    object_flip: np.random.Generator
    gaps: np.random.Generator
    outliers: np.random.Generator


@dataclass(frozen=True, eq=False)
class Observation:
    """What the trackers reported.

    Attributes
    ----------
    hand : Trajectory
        Raw hand-marker track ``T_world_hand``, as a tracker writes it: own clock, noise, marker
        wobble, sign flips, gaps as missing samples (all samples ``observed``).
    object : Trajectory
        Raw object track ``T_world_object``.
    gaps : tuple of Gap
        The occlusion intervals of both streams, sorted by start.
    hand_outliers, object_outliers : ndarray of float
        Stamps of the raw samples that are gross tracker failures, those an occlusion hides
        left out.
    """

    hand: Trajectory
    object: Trajectory
    gaps: tuple[Gap, ...]
    hand_outliers: FloatArray
    object_outliers: FloatArray


def observe(
    hand_at: Callable[[FloatArray], SE3],
    object_at: Callable[[FloatArray], SE3],
    duration: float,
    opts: TrackerOptions,
    rngs: Generators,
    forced: tuple[float, float] | None = None,
    bias: Bias | None = None,
) -> Observation:
    """The two raw streams of a demonstration ``duration`` seconds long.

    Parameters
    ----------
    hand_at, object_at : callable
        The true ``T_world_hand`` (the marker's mount on the hand: what the hand tracker
        tracks) and ``T_world_object`` at times (s since the start, shape (n,)), as SE3 of
        length n.
    duration : float
        Length of the demonstration (s); stamps are ``opts.time_origin`` plus times in
        ``(0, duration)``.
    opts : TrackerOptions
    rngs : Generators
    forced : (float, float), optional
        A hand occlusion (s since the start) placed before the random gaps, which keep away
        from it.
    bias : Bias, optional
        Constant offsets added to every measured position of each stream (:func:`draw_bias`);
        none by default.

    Returns
    -------
    Observation
    """
    t0 = opts.time_origin
    gaps = _place_gaps(rngs.gaps, opts, duration, forced)
    tau_hand = _stream_clock(rngs.hand_clock, opts, duration)
    tau_object = _stream_clock(rngs.object_clock, opts, duration)
    hand_meas = perturb(
        rngs.hand_noise,
        hand_at(tau_hand) @ _wobble(rngs.wobble, opts, tau_hand),
        opts.hand_noise_m,
        opts.hand_noise_rad,
    )
    object_meas = perturb(
        rngs.object_noise, object_at(tau_object), opts.object_noise_m, opts.object_noise_rad
    )
    if bias is not None:
        hand_meas = SE3(hand_meas.rotation, hand_meas.translation + bias.hand)
        object_meas = SE3(object_meas.rotation, object_meas.translation + bias.object)
    hand_bad = object_bad = np.zeros(0, dtype=np.intp)
    if opts.hand_outliers or opts.object_outliers:
        hand_meas, hand_bad = _gross_failures(rngs.outliers, hand_meas, opts.hand_outliers, opts)
        object_meas, object_bad = _gross_failures(
            rngs.outliers, object_meas, opts.object_outliers, opts
        )
    hand = _to_trajectory(rngs.hand_flip, t0 + tau_hand, hand_meas, opts.flip_probability, "hand")
    obj = _to_trajectory(
        rngs.object_flip, t0 + tau_object, object_meas, opts.flip_probability, "object"
    )
    hidden_hand = np.zeros(len(hand), dtype=bool)
    hidden_object = np.zeros(len(obj), dtype=bool)
    for stream, g0, g1 in gaps:
        if stream == "hand":
            hidden_hand |= (tau_hand > g0) & (tau_hand < g1)
        else:
            hidden_object |= (tau_object > g0) & (tau_object < g1)
    hand = hand.select(~hidden_hand)
    obj = obj.select(~hidden_object)
    gap_records = tuple(
        sorted((Gap(s, t0 + g0, t0 + g1) for s, g0, g1 in gaps), key=lambda g: g.start)
    )
    return Observation(
        hand=hand,
        object=obj,
        gaps=gap_records,
        hand_outliers=np.intersect1d(t0 + tau_hand[hand_bad], hand.timestamps),
        object_outliers=np.intersect1d(t0 + tau_object[object_bad], obj.timestamps),
    )
