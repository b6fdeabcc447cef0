"""How a person grasps and moves: the demonstrator's hand in the world.

The second of the simulation's rooms (``DESIGN.md``, "The simulation's rooms"). A person
reaches for the object, holds it in the way that suits it (a fingertip grasp of a handle, a wide
grasp with the palm on a box, a bowl by its rim), manipulates it along the world's own path
(:mod:`demo2robot.sim.tasks`: the door turns on its hinge, the box is carried onto the shelf)
with minimum-jerk timing, lets go and retreats to a rest. What comes out is the true motion:
the palm (the frame that holds the object, with a gripper's axes: +z the approach, y across
the handle), the marker strapped on the back of the hand, and the object at any time, and the
true grasp ``T_object_palm``.

Without sim-to-real gaps (:class:`~demo2robot.sim.sim_to_real.SimToReal`) the marker is mounted
exactly on the palm frame and the hand holds the object rigidly. With them, the marker is
mounted turned and off the palm's origin (:func:`sample_mount`: tens of degrees about an axis
drawn per task and recording session, re-mounted by a few degrees between demonstrations), and
the hand slips a few millimetres on the object over the manipulation (:func:`sample_slip`).

A person acts in the world, so this module knows the world's true geometry; it knows nothing of
the trackers that watch it (:mod:`demo2robot.sim.tracker`: clocks, noise, the marker's wobble,
gaps), of the physics, or of the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot.se3 import SE3
from demo2robot.sim.sim_to_real import SimToReal
from demo2robot.sim.tasks import (
    BowlGeometry,
    CerealGeometry,
    DoorGeometry,
    DrawerGeometry,
    Geometry,
    SlideGeometry,
    unit,
)

FloatArray = NDArray[np.float64]


# -- how people hold things ---------------------------------------------------------------------


@dataclass(frozen=True)
class HandGrasp:
    """How a person holds an object: where the marker on the back of the hand ends up.

    Attributes
    ----------
    offset : tuple of 2 floats
        Range of the marker's distance from the grasp point (metres): large for a fingertip
        grasp of a handle, small for a wide grasp with the palm on the object.
    roll_deg : tuple of 2 floats
        Range of the hand's turn about the grasp point's normal (degrees), either sign.
    tilt_deg : float
        Largest tilt of the hand away from the normal (degrees).
    """

    offset: tuple[float, float]
    roll_deg: tuple[float, float]
    tilt_deg: float


#: a fingertip grasp of a handle: the back of the hand well away from the bar, turned freely
FINGERTIP = HandGrasp((0.05, 0.08), (20.0, 70.0), 25.0)
#: a wide grasp, the palm flat on the object and the fingers spread across it
WIDE = HandGrasp((0.03, 0.045), (0.0, 12.0), 10.0)
#: a bowl held by its rim, the palm over the rim
RIM = HandGrasp((0.035, 0.05), (0.0, 15.0), 15.0)


#: the grasp a person uses on each task's object
_STYLES: dict[type, HandGrasp] = {
    CerealGeometry: WIDE,
    BowlGeometry: RIM,
    DoorGeometry: FINGERTIP,
    DrawerGeometry: FINGERTIP,
    SlideGeometry: FINGERTIP,
}


def grasp_style(geometry: Geometry) -> HandGrasp:
    """How a person holds the object of ``geometry``: a handle (door, drawer, sliding door)
    with the fingertips, the cereal box with a wide grasp, the bowl by its rim."""
    return _STYLES[type(geometry)]


# -- the true motion ----------------------------------------------------------------------------


def _min_jerk(x: FloatArray) -> FloatArray:
    """Minimum-jerk profile ``10x³ − 15x⁴ + 6x⁵`` of ``x`` clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


@dataclass(frozen=True)
class Motion:
    """The true motion of one demonstration, evaluated exactly at any time ``tau`` (s since
    the start).

    Attributes
    ----------
    geometry : Geometry
        The world the person acts in.
    grasp : SE3
        ``T_object_palm``: the palm in the object's frame when the grasp is made (at the start
        of the manipulation), length 1. Without a slip it stays so while the object is held.
    rest_start, rest_end : SE3
        ``T_world_palm`` at rest before the reach and after the retreat, length 1 each.
    bulge_reach, bulge_retreat : ndarray, shape (3,)
        Sideways bow of the reach and the retreat path at their middle (world frame, m).
    phases : ndarray, shape (8,)
        Boundaries (s) of: rest, reach, hold (still, holding; labelled reach), manipulation,
        hold (still, before letting go; labelled retreat), retreat, rest.
    mount : SE3 or None
        ``T_palm_marker``: where the hand marker sits on the palm (:func:`sample_mount`),
        length 1; None: on the palm frame itself (the marker is the palm).
    slip : ndarray, shape (3,), or None
        How far the palm slips on the object over the manipulation, in the object's frame (m),
        with a minimum-jerk profile from its start to its end (:func:`sample_slip`); None:
        no slip.
    """

    geometry: Geometry
    grasp: SE3
    rest_start: SE3
    rest_end: SE3
    bulge_reach: FloatArray
    bulge_retreat: FloatArray
    phases: FloatArray
    mount: SE3 | None = None
    slip: FloatArray | None = None

    @property
    def duration(self) -> float:
        """Length of the whole motion (s)."""
        return float(self.phases[-1])

    @property
    def marker_grasp(self) -> SE3:
        """``T_object_marker`` when the grasp is made, length 1: the grasp as the trackers
        see it (``T_object_hand`` of the paper's eq. 4)."""
        return self.grasp if self.mount is None else self.grasp @ self.mount

    def _progress(self, tau: FloatArray) -> FloatArray:
        """The manipulation's minimum-jerk progress at times ``tau``: 0 before, 1 after."""
        b = self.phases
        return _min_jerk((tau - b[3]) / (b[4] - b[3]))

    def object_at(self, tau: FloatArray) -> SE3:
        """True ``T_world_object`` at times ``tau``, shape (n,): still, then moved along the
        world's path with a minimum-jerk profile during the manipulation, then still."""
        return self.geometry.pose_at(self._progress(tau))

    def grasp_at(self, tau: FloatArray) -> SE3:
        """True ``T_object_palm`` at times ``tau`` while the object is held (the grasp, slipped
        by the fraction of :attr:`slip` the manipulation has reached): length n, or 1 without
        a slip."""
        if self.slip is None:
            return self.grasp
        shift = np.outer(self._progress(np.atleast_1d(tau)), self.slip)
        return SE3(np.broadcast_to(np.eye(3), (len(shift), 3, 3)), shift) @ self.grasp

    def palm_at(self, tau: FloatArray) -> SE3:
        """True ``T_world_palm`` at times ``tau``, shape (n,): reach from rest to the grasp,
        held, retreat to another rest."""
        b = self.phases
        hand = self.object_at(tau) @ self.grasp_at(tau)
        R, p = hand.rotation, hand.translation
        grasp_start = self.geometry.pose_at([0.0]) @ self.grasp
        grasp_end = self.geometry.pose_at([1.0]) @ self.grasp_at(np.array([b[4]]))
        reach = tau < b[2]
        if reach.any():
            s = _min_jerk((tau[reach] - b[1]) / (b[2] - b[1]))
            R[reach], p[reach] = _pose_path(self.rest_start, grasp_start, s, self.bulge_reach)
        retreat = tau > b[5]
        if retreat.any():
            s = _min_jerk((tau[retreat] - b[5]) / (b[6] - b[5]))
            R[retreat], p[retreat] = _pose_path(grasp_end, self.rest_end, s, self.bulge_retreat)
        return SE3(R, p)

    def hand_at(self, tau: FloatArray) -> SE3:
        """True ``T_world_marker`` at times ``tau``, shape (n,): the hand marker's mount, what
        the hand tracker tracks (the palm itself without a :attr:`mount`)."""
        palm = self.palm_at(tau)
        return palm if self.mount is None else palm @ self.mount


def _pose_path(a: SE3, b: SE3, s: FloatArray, bulge: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Poses from ``a`` (s = 0) to ``b`` (s = 1): a bowed line and a slerp; (m,3,3), (m,3)."""
    rel = Rotation.from_matrix(a.rotation[0].T @ b.rotation[0]).as_rotvec()
    R = a.rotation[0] @ Rotation.from_rotvec(np.outer(s, rel)).as_matrix()
    p = (
        a.translation[0]
        + np.outer(s, b.translation[0] - a.translation[0])
        + np.outer(4.0 * s * (1.0 - s), bulge)
    )
    return R, p


def _random_unit(rng: np.random.Generator) -> FloatArray:
    return unit(rng.normal(size=3))


#: the palm's axes in the frame its offset and roll are drawn in: z turned to point from the
#: back of the hand into the palm, towards the handle, as a gripper's approach axis does
_MARKER_AXES = SE3(Rotation.from_euler("x", np.pi).as_matrix()[None], np.zeros((1, 3)))


def _sample_grasp(rng: np.random.Generator, handle: SE3, style: HandGrasp) -> SE3:
    """``T_object_palm``: the palm frame of a hand holding the object at ``handle`` in the
    ``style`` of grasp, its origin on the back of the hand, its z axis pointing into the palm
    (the hand's approach direction), its y roughly across the handle. Without a marker mount
    (:func:`sample_mount`) the hand marker sits exactly here."""
    tilt_axis = np.array([*unit(rng.normal(size=2)), 0.0])
    tilt = Rotation.from_rotvec(tilt_axis * np.deg2rad(rng.uniform(0.0, style.tilt_deg)))
    tilt_matrix = tilt.as_matrix()
    # away from the handle, in the handle frame
    offset = tilt_matrix[:, 2] * rng.uniform(*style.offset)
    roll = np.deg2rad(rng.uniform(*style.roll_deg)) * rng.choice([-1.0, 1.0])
    angles = [roll, rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35)]
    R = Rotation.from_euler("ZXY", angles).as_matrix()
    return handle @ SE3(R, offset) @ _MARKER_AXES


def _sample_rest(rng: np.random.Generator, at: SE3, outward: FloatArray) -> SE3:
    """A resting palm pose 0.3–0.5 m from ``at``, away from the object towards the robot."""
    towards_robot = -at.translation[0] * np.array([1.0, 1.0, 0.0])
    direction = unit(unit(outward) + unit(towards_robot) + 0.4 * _random_unit(rng))
    position = at.translation[0] + rng.uniform(0.3, 0.5) * direction
    turn = Rotation.from_rotvec(_random_unit(rng) * np.deg2rad(rng.uniform(20.0, 45.0)))
    return SE3(at.rotation[0] @ turn.as_matrix(), position)


def _sample_bulge(rng: np.random.Generator, a: SE3, b: SE3) -> FloatArray:
    line = unit(b.translation[0] - a.translation[0])
    side = rng.normal(size=3)
    side = unit(side - np.dot(side, line) * line)
    return np.asarray(side * rng.uniform(0.01, 0.05), dtype=np.float64)


#: how far the marker's offset from the palm's origin leans back, out of the back of the hand
#: (the marker stands on a small mount), per unit of its sideways offset
_MARKER_STANDOFF = 0.3


def sample_mount(
    session: np.random.Generator, demonstration: np.random.Generator, gaps: SimToReal
) -> SE3 | None:
    """``T_palm_marker``: where the hand marker is strapped on for one demonstration.

    The mount of a recording session is turned from the palm frame by exactly
    ``gaps.marker_mount_deg`` about a unit axis drawn from ``session`` (uniform on the sphere),
    its origin ``gaps.marker_offset_mm`` from the palm's origin in a direction drawn from
    ``session`` (sideways on the back of the hand, leaning out of it by
    :data:`_MARKER_STANDOFF`). Each demonstration re-mounts it: the session's rotation times a
    turn of up to ``gaps.marker_mount_jitter_deg`` (uniform angle, uniform axis) drawn from
    ``demonstration``. So the angle between the marker's and the palm's orientation is the
    mount angle ± the jitter.

    Parameters
    ----------
    session : numpy.random.Generator
        The same for every demonstration of a task in one session (see
        :func:`demo2robot.sim.demonstrator.simulate`'s ``session``).
    demonstration : numpy.random.Generator
        Per demonstration.
    gaps : SimToReal

    Returns
    -------
    SE3, length 1, or None
        None when the mount angle, its jitter and the offset are all 0 (the marker is the
        palm).
    """
    axis = _random_unit(session)
    azimuth = session.uniform(0.0, 2.0 * np.pi)
    jitter_axis = _random_unit(demonstration)
    jitter = demonstration.uniform(0.0, 1.0) * np.deg2rad(gaps.marker_mount_jitter_deg)
    if not (gaps.marker_mount_deg or gaps.marker_mount_jitter_deg or gaps.marker_offset_mm):
        return None
    mount = Rotation.from_rotvec(axis * np.deg2rad(gaps.marker_mount_deg))
    R = (mount * Rotation.from_rotvec(jitter_axis * jitter)).as_matrix()
    direction = unit(np.array([np.cos(azimuth), np.sin(azimuth), -_MARKER_STANDOFF]))
    return SE3(R[None], (direction * 1e-3 * gaps.marker_offset_mm)[None])


def sample_slip(rng: np.random.Generator, geometry: Geometry, slip_mm: float) -> FloatArray | None:
    """How far the palm slips on the object over one manipulation, in the object's frame (m).

    ``slip_mm`` long, in a direction drawn from ``rng`` in the tangent plane of the grasped
    surface (the x-y plane of the object's :meth:`handle_frame`: along or across the handle
    bar, along the box's face, along the bowl's rim), uniform in angle.

    Returns
    -------
    ndarray, shape (3,), or None
        None when ``slip_mm`` is 0.
    """
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    if not slip_mm:
        return None
    tangent = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    along = geometry.handle_frame().rotation[0] @ tangent
    return np.asarray(along * 1e-3 * slip_mm, dtype=np.float64)


def sample_motion(
    rng: np.random.Generator,
    geometry: Geometry,
    duration: float | None = None,
    *,
    mount: SE3 | None = None,
    slip: FloatArray | None = None,
) -> Motion:
    """A person's demonstration in ``geometry``: the phases' durations, the grasp (in the
    object's :func:`grasp_style`), the rests before and after, the reach's and retreat's bows.

    Parameters
    ----------
    rng : numpy.random.Generator
    geometry : Geometry
    duration : float, optional
        Total length (s): the drawn phases scaled in proportion. By default they add up to
        4.8-8.9 s.
    mount : SE3, optional
        ``T_palm_marker`` (:func:`sample_mount`); by default the marker is the palm.
    slip : ndarray, shape (3,), optional
        The slip over the manipulation (:func:`sample_slip`); by default none.

    Returns
    -------
    Motion
        ``rng`` draws the same numbers whatever ``mount`` and ``slip`` are.
    """
    durations = np.array(
        [
            rng.uniform(0.2, 0.5),  # still at rest
            rng.uniform(1.2, 2.0),  # reach
            rng.uniform(0.1, 0.3),  # still, holding the handle (label reach)
            rng.uniform(2.0, 3.5),  # manipulation
            rng.uniform(0.1, 0.3),  # still, before letting go (label retreat)
            rng.uniform(1.0, 1.8),  # retreat
            rng.uniform(0.2, 0.5),  # still at rest
        ]
    )
    if duration is not None:  # a slower or faster demonstrator: every phase in proportion
        durations = durations * (duration / durations.sum())
    phases = np.concatenate([[0.0], np.cumsum(durations)])
    handle = geometry.handle_frame()
    grasp = _sample_grasp(rng, handle, grasp_style(geometry))
    start = geometry.pose_at([0.0])
    end = geometry.pose_at([1.0])
    hand0, hand1 = start @ grasp, end @ grasp
    rest0 = _sample_rest(rng, hand0, (start @ handle).rotation[0][:, 2])
    rest1 = _sample_rest(rng, hand1, (end @ handle).rotation[0][:, 2])
    return Motion(
        geometry=geometry,
        grasp=grasp,
        rest_start=rest0,
        rest_end=rest1,
        bulge_reach=_sample_bulge(rng, rest0, hand0),
        bulge_retreat=_sample_bulge(rng, hand1, rest1),
        phases=phases,
        mount=mount,
        slip=None if slip is None else np.asarray(slip, dtype=np.float64).reshape(3),
    )
