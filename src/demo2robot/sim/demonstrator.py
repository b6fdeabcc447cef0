"""A seeded kinematic simulator of a human demonstration, as a robot's trackers observe it.

A human reaches for an object, manipulates it (carries a cereal box onto a shelf, puts a bowl into
an open drawer, opens a swivel door, pulls a drawer, or slides a sliding door open: the paper's
five tasks) and retreats. A marker on the back of the hand and a model-based object tracker
report the hand and the object pose, each on its own jittered ~30 Hz clock, with noise, a slowly
wobbling hand marker, occlusion gaps and random quaternion sign flips. The ground truth (dense
200 Hz poses, the true grasp and the true segments) comes with the raw streams, so that every later
step of the pipeline can be scored.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from demo2robot.io.tum import write_tum
from demo2robot.se3 import SE3, interpolate
from demo2robot.trajectory import Trajectory

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

#: The simulated tasks (the paper's Cereal, Bowl, Door, Drawer and Slide).
TASKS = ("cereal", "bowl", "door", "drawer", "slide")

#: Rate of the dense ground-truth clock (Hz).
TRUTH_RATE_HZ = 200.0

#: Random gaps keep this far (s) from both ends of the demonstration.
_EDGE_MARGIN_S = 0.3
#: Minimum time (s) between any two occlusion gaps (of either stream).
_GAP_SEPARATION_S = 0.2
#: The forced hand gap leaves at least half of this (s) observed at each end of manipulation.
_FORCED_GAP_SLACK_S = 0.4
#: Stream samples keep at least this far (s) inside the truth's time span.
_STAMP_MARGIN_S = 1e-3


def _min_jerk(x: FloatArray) -> FloatArray:
    """Minimum-jerk profile ``10x³ − 15x⁴ + 6x⁵`` of ``x`` clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _rot_z(angle: FloatArray | float) -> FloatArray:
    """Rotations about +z, shape (n, 3, 3) (n = 1 for a scalar)."""
    a = np.atleast_1d(np.asarray(angle, dtype=np.float64))
    rotvec = np.zeros((a.shape[0], 3))
    rotvec[:, 2] = a
    return Rotation.from_rotvec(rotvec).as_matrix()


def _quat(matrix: FloatArray) -> Quat:
    q = Rotation.from_matrix(matrix).as_quat(canonical=True)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _vec(a: ArrayLike) -> Vec3:
    v = np.asarray(a, dtype=np.float64).reshape(3)
    return (float(v[0]), float(v[1]), float(v[2]))


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v)


def _frame_from_zx(z: FloatArray, x: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) with columns x, y, z from a z axis and a hint for x."""
    z = _unit(z)
    x = _unit(x - np.dot(x, z) * z)
    return np.column_stack([x, np.cross(z, x), z])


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


# -- task geometry ------------------------------------------------------------------------------


def _linear_poses(position: Vec3, quat_xyzw: Quat, length: float, u: FloatArray) -> SE3:
    """Poses moved ``u * length`` along their own +x from ``position`` (drawer, slide)."""
    R = Rotation.from_quat(quat_xyzw).as_matrix()
    p = np.asarray(position) + np.outer(u * length, R[:, 0])
    return SE3(np.tile(R, (len(u), 1, 1)), p)


@dataclass(frozen=True)
class DoorGeometry:
    """A swivel door on a vertical hinge; the object frame is the door panel.

    The panel frame has its origin at the centre of the panel (where a model-based tracker puts
    the origin of a panel model, and a point that moves when the door turns), +x along the panel
    from the hinge to the free edge, +z along the hinge axis (up), +y the panel normal on the
    handle side (towards the robot when closed). The hinge axis lies in the panel's mid-plane
    along its edge ``x = -width / 2``. Opening rotates the panel by ``+opening_angle`` about
    ``hinge_axis`` through ``hinge_position``, towards the puller.

    Attributes
    ----------
    hinge_position : tuple of 3 floats
        World position of the bottom end of the hinge axis (the panel's bottom corner on the
        hinge side), metres.
    hinge_axis : tuple of 3 floats
        Unit hinge axis in the world (the panel frame's +z).
    closed_quat_xyzw : tuple of 4 floats
        Orientation of the panel frame when the door is closed, xyzw.
    width, height, thickness : float
        Panel size along its x, z and y axes, metres.
    handle_radius : float
        Distance of the handle bar from the hinge axis, along the panel's x, metres.
    handle_height : float
        Height of the grasp point on the handle above the panel's bottom edge (above
        ``hinge_position`` along the axis), metres.
    handle_standoff : float
        Distance of the handle bar from the panel's mid-plane, along +y, metres.
    handle_length : float
        Length of the (vertical) handle bar, metres.
    opening_angle : float
        How far the demonstrator opens the door, radians.
    """

    hinge_position: Vec3
    hinge_axis: Vec3
    closed_quat_xyzw: Quat
    width: float
    height: float
    thickness: float
    handle_radius: float
    handle_height: float
    handle_standoff: float
    handle_length: float
    opening_angle: float

    hand_grasp: ClassVar[HandGrasp] = FINGERTIP

    def pose_at(self, u: ArrayLike) -> SE3:
        """Panel poses ``T_world_door`` at path parameters ``u`` (0 closed, 1 fully opened).

        Parameters
        ----------
        u : array-like, shape (n,)

        Returns
        -------
        SE3, length n
        """
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        axis = np.asarray(self.hinge_axis)
        turn = Rotation.from_rotvec(np.outer(u * self.opening_angle, axis)).as_matrix()
        R = turn @ Rotation.from_quat(self.closed_quat_xyzw).as_matrix()
        centre = self.panel_in_hinge().translation[0]
        return SE3(R, np.asarray(self.hinge_position) + R @ centre)

    def panel_in_hinge(self) -> SE3:
        """``T_hinge_panel``: the panel frame in the frame at the hinge's foot that turns with
        the door (axes as the panel's), length 1."""
        return SE3(np.eye(3)[None], np.array([[0.5 * self.width, 0.0, 0.5 * self.height]]))

    def handle_frame(self) -> SE3:
        """Grasp-point frame ``T_door_handle``: origin on the bar, +z out of the panel, +x along
        the bar (up). Length 1."""
        R = _frame_from_zx(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
        p = np.array(
            [
                self.handle_radius - 0.5 * self.width,
                self.handle_standoff,
                self.handle_height - 0.5 * self.height,
            ]
        )
        return SE3(R, p)


@dataclass(frozen=True)
class DrawerGeometry:
    """A drawer pulled straight out of its cabinet; the object frame is the drawer body.

    The drawer frame has its origin at the centre of the drawer body, +x the pull direction (out
    of the cabinet, towards the robot), +z up.

    Attributes
    ----------
    closed_position : tuple of 3 floats
        World position of the drawer frame when the drawer is closed, metres.
    quat_xyzw : tuple of 4 floats
        Orientation of the drawer frame (constant), xyzw.
    depth, width, height : float
        Drawer body size along its x, y and z axes, metres.
    handle_standoff : float
        Distance of the (horizontal) handle bar in front of the drawer's front face, metres.
    handle_length : float
        Length of the handle bar (along the drawer's y), metres.
    pull_length : float
        How far the demonstrator pulls the drawer out, metres.
    """

    closed_position: Vec3
    quat_xyzw: Quat
    depth: float
    width: float
    height: float
    handle_standoff: float
    handle_length: float
    pull_length: float

    hand_grasp: ClassVar[HandGrasp] = FINGERTIP

    @property
    def pull_direction(self) -> Vec3:
        """Unit pull direction in the world (the drawer frame's +x)."""
        return _vec(Rotation.from_quat(self.quat_xyzw).as_matrix()[:, 0])

    def pose_at(self, u: ArrayLike) -> SE3:
        """Drawer poses ``T_world_drawer`` at path parameters ``u`` (0 closed, 1 pulled out).

        Parameters
        ----------
        u : array-like, shape (n,)

        Returns
        -------
        SE3, length n
        """
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        return _linear_poses(self.closed_position, self.quat_xyzw, self.pull_length, u)

    def handle_frame(self) -> SE3:
        """Grasp-point frame ``T_drawer_handle``: origin on the bar, +z out of the front and
        upwards (the back of a hand grasping the bar from above), +x along the bar. Length 1."""
        R = _frame_from_zx(np.array([1.0, 0.0, 0.8]), np.array([0.0, 1.0, 0.0]))
        p = np.array([0.5 * self.depth + self.handle_standoff, 0.0, 0.0])
        return SE3(R, p)


@dataclass(frozen=True)
class SlideGeometry:
    """A sliding door pushed sideways in its own plane; the object frame is the panel.

    The panel frame has its origin at the centre of the panel, +x along the panel in the
    opening direction, +y the panel normal on the handle side (towards the robot), +z up.

    Attributes
    ----------
    closed_position : tuple of 3 floats
        World position of the panel frame when the door is closed, metres.
    quat_xyzw : tuple of 4 floats
        Orientation of the panel frame (constant), xyzw.
    width, height, thickness : float
        Panel size along its x, z and y axes, metres.
    handle_x, handle_z : float
        Position of the handle bar's centre on the panel, in the panel frame, metres.
    handle_standoff : float
        Distance of the (vertical) handle bar's axis from the panel's mid-plane, metres.
    handle_length : float
        Length of the handle bar, metres: short, so that only a precise grasp fits between
        its posts.
    handle_radius : float
        Radius of the handle bar, metres.
    slide_length : float
        How far the demonstrator slides the door open, metres.
    """

    closed_position: Vec3
    quat_xyzw: Quat
    width: float
    height: float
    thickness: float
    handle_x: float
    handle_z: float
    handle_standoff: float
    handle_length: float
    handle_radius: float
    slide_length: float

    hand_grasp: ClassVar[HandGrasp] = FINGERTIP

    def pose_at(self, u: ArrayLike) -> SE3:
        """Panel poses ``T_world_panel`` at path parameters ``u`` (0 closed, 1 slid open).

        Parameters
        ----------
        u : array-like, shape (n,)

        Returns
        -------
        SE3, length n
        """
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        return _linear_poses(self.closed_position, self.quat_xyzw, self.slide_length, u)

    def handle_frame(self) -> SE3:
        """Grasp-point frame ``T_panel_handle``: origin on the bar, +z out of the panel, +x along
        the bar (up). Length 1."""
        R = _frame_from_zx(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
        return SE3(R, np.array([self.handle_x, self.handle_standoff, self.handle_z]))


@dataclass(frozen=True)
class _Carry:
    """An object picked up from a table and set down elsewhere; the object frame is the
    object's, +z up.

    The object is lifted, carried and lowered along a cubic Bezier curve that leaves the table
    straight up and comes down onto its target from ``clearance`` above its final pose,
    turning by ``end_yaw − start_yaw`` about the vertical on the way.

    Attributes
    ----------
    start_position : tuple of 3 floats
        World position of the object's frame standing on the table, metres.
    start_yaw : float
        Object heading on the table (rotation about world +z), radians.
    end_position : tuple of 3 floats
        World position of the object's frame at its target, metres.
    end_yaw : float
        Object heading at its target, radians.
    clearance : float
        Height of the carry above the final pose (the via-point), metres.
    table_height : float
        Height of the table's top surface (world z), metres.
    """

    start_position: Vec3
    start_yaw: float
    end_position: Vec3
    end_yaw: float
    clearance: float
    table_height: float

    def start_pose(self) -> SE3:
        """``T_world_object`` on the table, length 1."""
        return self.pose_at([0.0])

    def end_pose(self) -> SE3:
        """``T_world_object`` at the target, length 1."""
        return self.pose_at([1.0])

    def pose_at(self, u: ArrayLike) -> SE3:
        """Object poses ``T_world_object`` at path parameters ``u`` (0 on the table, 1 at the
        target).

        Parameters
        ----------
        u : array-like, shape (n,)

        Returns
        -------
        SE3, length n
        """
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        # a cubic Bezier curve: straight up off the table, over the target, straight down onto
        # it, parametrised by arc length so that a minimum-jerk u(t) moves the object with a
        # minimum-jerk speed profile along its path, as people move objects (Flash & Hogan)
        dense = np.linspace(0.0, 1.0, 513)
        curve = self._bezier(dense)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
        b = np.interp(np.clip(u, 0.0, 1.0) * arc[-1], arc, dense)
        p = self._bezier(b)
        yaw = self.start_yaw + (self.end_yaw - self.start_yaw) * u
        return SE3(_rot_z(yaw), p)

    def _bezier(self, b: FloatArray) -> FloatArray:
        p0 = np.asarray(self.start_position)
        p3 = np.asarray(self.end_position)
        # inner control points twice the clearance up: the curve then peaks about `clearance`
        # above the target pose
        p1 = p0 + np.array([0.0, 0.0, max(p3[2] - p0[2], 0.0) + 2.0 * self.clearance])
        p2 = p3 + np.array([0.0, 0.0, 2.0 * self.clearance])
        v = 1.0 - b
        return (
            np.outer(v**3, p0)
            + np.outer(3 * v**2 * b, p1)
            + np.outer(3 * v * b**2, p2)
            + np.outer(b**3, p3)
        )


@dataclass(frozen=True)
class CerealGeometry(_Carry):
    """A cereal box carried from a table onto a higher shelf (see :class:`_Carry`).

    The box frame has its origin at the box's centre and its axes along its edges: +x its
    length, pointing at the person (the box stands with a narrow face to the front), +y its
    width, +z up. The person holds it by the front face, the palm on it and thumb and fingers
    spread across the box's width on its sides.

    Attributes
    ----------
    size : tuple of 3 floats
        Box edge lengths along its x, y, z, metres.
    grasp_height : float
        Height of the grasp point above the box's centre, metres.
    shelf_position : tuple of 3 floats
        Centre of the shelf board's top surface, metres.
    shelf_size : tuple of 3 floats
        Shelf board size (x, y, thickness), axis-aligned with the box's final heading, metres.
    """

    size: Vec3
    grasp_height: float
    shelf_position: Vec3
    shelf_size: Vec3

    hand_grasp: ClassVar[HandGrasp] = WIDE

    def handle_frame(self) -> SE3:
        """Grasp-point frame ``T_box_handle``: on the front face (+x), +z out of it, +x up, y
        across the box's width. Length 1."""
        R = _frame_from_zx(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
        return SE3(R, np.array([0.5 * self.size[0], 0.0, self.grasp_height]))


@dataclass(frozen=True)
class BowlGeometry(_Carry):
    """A bowl carried from a table into an open drawer (see :class:`_Carry`).

    The bowl frame has its origin on the bowl's axis at half its height, +z up, +x towards the
    person. The person holds it by the rim nearest to them, the palm over the rim.

    Attributes
    ----------
    radius : float
        Outer radius of the rim, metres.
    bottom_radius : float
        Outer radius of the flat bottom, metres.
    height : float
        Height of the bowl, metres.
    rim_height : float
        Height of the upright band of wall under the rim, metres; below it the wall slopes
        in to the bottom.
    wall : float
        Wall thickness, metres.
    drawer_position : tuple of 3 floats
        Centre of the open drawer's floor (its top surface), metres.
    drawer_yaw : float
        Heading of the drawer (rotation about world +z), radians.
    drawer_inner : tuple of 2 floats
        Inner length and width of the drawer, metres.
    drawer_wall_height : float
        Height of the drawer's walls above its floor, metres.
    """

    radius: float
    bottom_radius: float
    height: float
    rim_height: float
    wall: float
    drawer_position: Vec3
    drawer_yaw: float
    drawer_inner: tuple[float, float]
    drawer_wall_height: float

    hand_grasp: ClassVar[HandGrasp] = RIM

    def handle_frame(self) -> SE3:
        """Grasp-point frame ``T_bowl_handle``: the top of the rim nearest the person (+x),
        +z up, +x along the rim, y across the wall. Length 1."""
        R = _frame_from_zx(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
        return SE3(R, np.array([self.radius - 0.5 * self.wall, 0.0, 0.5 * self.height]))


#: Any task geometry.
Geometry = CerealGeometry | BowlGeometry | DoorGeometry | DrawerGeometry | SlideGeometry


def moved(geometry: Geometry, placement: SE3) -> Geometry:
    """The scene moved by ``placement`` (a motion of the world frame, length 1) with
    everything in it: the door's hinge, the drawer's or the sliding door's closed pose, or a
    carried object's start and target with the table, shelf or drawer. Carry scenes move only
    by turns about the vertical."""
    R = placement.rotation[0]

    def at(point: Vec3) -> Vec3:
        return _vec(placement.act(np.asarray(point))[0])

    def turned(quat: Quat) -> Quat:
        return _quat(R @ Rotation.from_quat(quat).as_matrix())

    if isinstance(geometry, DoorGeometry):
        return dataclasses.replace(
            geometry,
            hinge_position=at(geometry.hinge_position),
            hinge_axis=_vec(R @ np.asarray(geometry.hinge_axis)),
            closed_quat_xyzw=turned(geometry.closed_quat_xyzw),
        )
    if isinstance(geometry, DrawerGeometry | SlideGeometry):
        return dataclasses.replace(
            geometry,
            closed_position=at(geometry.closed_position),
            quat_xyzw=turned(geometry.quat_xyzw),
        )
    if not np.allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError("a carry scene moves only by turns about the vertical")
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    out = dataclasses.replace(
        geometry,
        start_position=at(geometry.start_position),
        start_yaw=geometry.start_yaw + yaw,
        end_position=at(geometry.end_position),
        end_yaw=geometry.end_yaw + yaw,
        table_height=geometry.table_height + float(placement.translation[0, 2]),
    )
    if isinstance(out, CerealGeometry):
        return dataclasses.replace(out, shelf_position=at(out.shelf_position))
    return dataclasses.replace(
        out, drawer_position=at(out.drawer_position), drawer_yaw=out.drawer_yaw + yaw
    )


def _sample_door(rng: np.random.Generator) -> DoorGeometry:
    handle_radius = rng.uniform(0.55, 0.7)
    height = rng.uniform(0.7, 0.9)
    closed = _rot_z(0.5 * np.pi + np.deg2rad(rng.uniform(-10.0, 10.0)))[0]
    return DoorGeometry(
        hinge_position=_vec([rng.uniform(0.6, 0.9), rng.uniform(-0.45, -0.3), -0.3]),
        hinge_axis=(0.0, 0.0, 1.0),
        closed_quat_xyzw=_quat(closed),
        width=handle_radius + rng.uniform(0.05, 0.08),
        height=height,
        thickness=0.02,
        handle_radius=handle_radius,
        handle_height=rng.uniform(0.4, 0.55) * height,
        handle_standoff=rng.uniform(0.05, 0.07),
        handle_length=0.15,
        opening_angle=float(np.deg2rad(rng.uniform(45.0, 75.0))),
    )


def _sample_drawer(rng: np.random.Generator) -> DrawerGeometry:
    depth = rng.uniform(0.35, 0.45)
    position = [rng.uniform(0.6, 0.9) + 0.5 * depth, rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.1)]
    return DrawerGeometry(
        closed_position=_vec(position),
        quat_xyzw=_quat(_rot_z(np.pi + np.deg2rad(rng.uniform(-15.0, 15.0)))[0]),
        depth=depth,
        width=rng.uniform(0.35, 0.5),
        height=rng.uniform(0.12, 0.2),
        handle_standoff=rng.uniform(0.03, 0.05),
        handle_length=0.12,
        pull_length=rng.uniform(0.22, 0.32),
    )


def _sample_slide(rng: np.random.Generator) -> SlideGeometry:
    width = rng.uniform(0.4, 0.5)
    height = rng.uniform(0.5, 0.65)
    # the panel faces the robot (its +y towards -x of the world) and opens to the robot's left
    closed = _rot_z(0.5 * np.pi + np.deg2rad(rng.uniform(-10.0, 10.0)))[0]
    return SlideGeometry(
        closed_position=_vec([rng.uniform(0.75, 0.9), rng.uniform(-0.25, -0.05), 0.0]),
        quat_xyzw=_quat(closed),
        width=width,
        height=height,
        thickness=0.015,
        handle_x=-0.5 * width + rng.uniform(0.06, 0.08),
        handle_z=rng.uniform(-0.05, 0.05),
        handle_standoff=rng.uniform(0.032, 0.036),
        handle_length=0.08,
        handle_radius=0.007,
        slide_length=rng.uniform(0.2, 0.28),
    )


def _carry_path(
    rng: np.random.Generator, start: FloatArray, carry: float, rise: float
) -> tuple[FloatArray, float, float]:
    """Where a carry to the robot's left ends (the object's frame), and the start and end
    yaws: the object's +x faces the robot at the start, within 20 degrees."""
    heading = 0.5 * np.pi + np.deg2rad(rng.uniform(-30.0, 30.0))
    end = start + np.array([carry * np.cos(heading), carry * np.sin(heading), rise])
    start_yaw = np.pi + np.deg2rad(rng.uniform(-20.0, 20.0))
    turn = np.deg2rad(rng.uniform(10.0, 30.0)) * rng.choice([-1.0, 1.0])
    return end, float(start_yaw), float(start_yaw + turn)


def _sample_cereal(rng: np.random.Generator) -> CerealGeometry:
    size = np.array([rng.uniform(0.17, 0.21), rng.uniform(0.055, 0.065), rng.uniform(0.25, 0.3)])
    table = rng.uniform(-0.3, -0.2)
    start = np.array([rng.uniform(0.6, 0.7), rng.uniform(-0.25, -0.1), table + 0.5 * size[2]])
    end, start_yaw, end_yaw = _carry_path(
        rng, start, rng.uniform(0.35, 0.45), rng.uniform(0.2, 0.3)
    )
    side = float(size.max()) + 0.06
    return CerealGeometry(
        start_position=_vec(start),
        start_yaw=start_yaw,
        end_position=_vec(end),
        end_yaw=end_yaw,
        clearance=rng.uniform(0.03, 0.06),
        table_height=float(table),
        size=_vec(size),
        grasp_height=float(rng.uniform(0.1, 0.25) * size[2]),
        shelf_position=_vec(end - [0.0, 0.0, 0.5 * size[2]]),
        shelf_size=(side, side, 0.02),
    )


def _sample_bowl(rng: np.random.Generator) -> BowlGeometry:
    radius = rng.uniform(0.075, 0.085)
    height = rng.uniform(0.07, 0.08)
    table = rng.uniform(-0.3, -0.2)
    start = np.array([rng.uniform(0.55, 0.65), rng.uniform(-0.25, -0.1), table + 0.5 * height])
    # the open drawer stands a little lower than the table, to the robot's left
    drop = rng.uniform(0.0, 0.05)
    end, start_yaw, end_yaw = _carry_path(rng, start, rng.uniform(0.47, 0.55), -drop)
    wall_height = 0.08
    return BowlGeometry(
        start_position=_vec(start),
        start_yaw=start_yaw,
        end_position=_vec(end),
        end_yaw=end_yaw,
        clearance=wall_height + rng.uniform(0.04, 0.06),
        table_height=float(table),
        radius=radius,
        bottom_radius=0.6 * radius,
        height=height,
        rim_height=0.04,
        wall=0.006,
        drawer_position=_vec(end - [0.0, 0.0, 0.5 * height]),
        drawer_yaw=float(rng.uniform(-0.2, 0.2)),
        drawer_inner=(0.36, 0.4),
        drawer_wall_height=wall_height,
    )


_SAMPLERS: dict[str, Callable[[np.random.Generator], Geometry]] = {
    "cereal": _sample_cereal,
    "bowl": _sample_bowl,
    "door": _sample_door,
    "drawer": _sample_drawer,
    "slide": _sample_slide,
}
_GEOMETRY_OF_TASK: dict[str, type] = {
    "cereal": CerealGeometry,
    "bowl": BowlGeometry,
    "door": DoorGeometry,
    "drawer": DrawerGeometry,
    "slide": SlideGeometry,
}


# -- options and results ------------------------------------------------------------------------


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


# -- the true motion ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Motion:
    """The true motion, evaluated exactly at any time ``tau`` (s since the start)."""

    geometry: Geometry
    grasp: SE3  # T_object_hand
    rest_start: SE3  # T_world_hand before the reach
    rest_end: SE3  # T_world_hand after the retreat
    bulge_reach: FloatArray  # (3,) sideways bow of the reach path
    bulge_retreat: FloatArray
    phases: FloatArray  # (8,) boundaries: rest, reach, hold, manipulation, hold, retreat, rest

    @property
    def duration(self) -> float:
        return float(self.phases[-1])

    def object_at(self, tau: FloatArray) -> SE3:
        b = self.phases
        return self.geometry.pose_at(_min_jerk((tau - b[3]) / (b[4] - b[3])))

    def hand_at(self, tau: FloatArray) -> SE3:
        b = self.phases
        hand = self.object_at(tau) @ self.grasp
        R, p = hand.rotation, hand.translation
        grasp_start = self.geometry.pose_at([0.0]) @ self.grasp
        grasp_end = self.geometry.pose_at([1.0]) @ self.grasp
        reach = tau < b[2]
        if reach.any():
            s = _min_jerk((tau[reach] - b[1]) / (b[2] - b[1]))
            R[reach], p[reach] = _pose_path(self.rest_start, grasp_start, s, self.bulge_reach)
        retreat = tau > b[5]
        if retreat.any():
            s = _min_jerk((tau[retreat] - b[5]) / (b[6] - b[5]))
            R[retreat], p[retreat] = _pose_path(grasp_end, self.rest_end, s, self.bulge_retreat)
        return SE3(R, p)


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
    return _unit(rng.normal(size=3))


#: the marker's axes in the frame its offset and roll are drawn in: z turned to point from the
#: back of the hand into the palm, towards the handle, as a gripper's approach axis does
_MARKER_AXES = SE3(Rotation.from_euler("x", np.pi).as_matrix()[None], np.zeros((1, 3)))


def _sample_grasp(rng: np.random.Generator, handle: SE3, style: HandGrasp) -> SE3:
    """``T_object_hand``: the marker on the back of a hand holding the object at ``handle``
    in the ``style`` of grasp, its z axis pointing into the palm (the hand's approach
    direction), its y roughly across the handle."""
    tilt_axis = np.array([*_unit(rng.normal(size=2)), 0.0])
    tilt = Rotation.from_rotvec(tilt_axis * np.deg2rad(rng.uniform(0.0, style.tilt_deg)))
    tilt_matrix = tilt.as_matrix()
    # away from the handle, in the handle frame
    offset = tilt_matrix[:, 2] * rng.uniform(*style.offset)
    roll = np.deg2rad(rng.uniform(*style.roll_deg)) * rng.choice([-1.0, 1.0])
    angles = [roll, rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35)]
    R = Rotation.from_euler("ZXY", angles).as_matrix()
    return handle @ SE3(R, offset) @ _MARKER_AXES


def _sample_rest(rng: np.random.Generator, at: SE3, outward: FloatArray) -> SE3:
    """A resting hand pose 0.3–0.5 m from ``at``, away from the object towards the robot."""
    towards_robot = -at.translation[0] * np.array([1.0, 1.0, 0.0])
    direction = _unit(_unit(outward) + _unit(towards_robot) + 0.4 * _random_unit(rng))
    position = at.translation[0] + rng.uniform(0.3, 0.5) * direction
    turn = Rotation.from_rotvec(_random_unit(rng) * np.deg2rad(rng.uniform(20.0, 45.0)))
    return SE3(at.rotation[0] @ turn.as_matrix(), position)


def _sample_bulge(rng: np.random.Generator, a: SE3, b: SE3) -> FloatArray:
    line = _unit(b.translation[0] - a.translation[0])
    side = rng.normal(size=3)
    side = _unit(side - np.dot(side, line) * line)
    return np.asarray(side * rng.uniform(0.01, 0.05), dtype=np.float64)


def _sample_motion(
    rng: np.random.Generator, geometry: Geometry, duration: float | None = None
) -> _Motion:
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
    grasp = _sample_grasp(rng, handle, geometry.hand_grasp)
    start = geometry.pose_at([0.0])
    end = geometry.pose_at([1.0])
    hand0, hand1 = start @ grasp, end @ grasp
    rest0 = _sample_rest(rng, hand0, (start @ handle).rotation[0][:, 2])
    rest1 = _sample_rest(rng, hand1, (end @ handle).rotation[0][:, 2])
    return _Motion(
        geometry=geometry,
        grasp=grasp,
        rest_start=rest0,
        rest_end=rest1,
        bulge_reach=_sample_bulge(rng, rest0, hand0),
        bulge_retreat=_sample_bulge(rng, hand1, rest1),
        phases=phases,
    )


# -- the trackers -------------------------------------------------------------------------------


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
    if task not in _SAMPLERS:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    opts = TrackerOptions() if tracker is None else tracker
    (
        rng_geometry,
        rng_motion,
        rng_hand_clock,
        rng_object_clock,
        rng_hand_noise,
        rng_object_noise,
        rng_wobble,
        rng_hand_flip,
        rng_object_flip,
        rng_gaps,
        rng_outliers,
    ) = np.random.default_rng(seed).spawn(11)

    if geometry is None:
        geometry = _SAMPLERS[task](rng_geometry)
    elif not isinstance(geometry, _GEOMETRY_OF_TASK[task]):
        raise ValueError(f"a {task} needs a {_GEOMETRY_OF_TASK[task].__name__}")
    if duration is not None and not (math.isfinite(duration) and duration >= 2.0):
        raise ValueError(f"duration must be at least 2 s, got {duration!r}")
    motion = _sample_motion(rng_motion, geometry, duration)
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

    # Raw streams.
    gaps = _place_gaps(rng_gaps, opts, duration, forced)
    tau_hand = _stream_clock(rng_hand_clock, opts, duration)
    tau_object = _stream_clock(rng_object_clock, opts, duration)
    hand_meas = perturb(
        rng_hand_noise,
        motion.hand_at(tau_hand) @ _wobble(rng_wobble, opts, tau_hand),
        opts.hand_noise_m,
        opts.hand_noise_rad,
    )
    object_meas = perturb(
        rng_object_noise, motion.object_at(tau_object), opts.object_noise_m, opts.object_noise_rad
    )
    hand_bad = object_bad = np.zeros(0, dtype=np.intp)
    if opts.hand_outliers or opts.object_outliers:
        hand_meas, hand_bad = _gross_failures(rng_outliers, hand_meas, opts.hand_outliers, opts)
        object_meas, object_bad = _gross_failures(
            rng_outliers, object_meas, opts.object_outliers, opts
        )
    hand = _to_trajectory(rng_hand_flip, t0 + tau_hand, hand_meas, opts.flip_probability, "hand")
    obj = _to_trajectory(
        rng_object_flip, t0 + tau_object, object_meas, opts.flip_probability, "object"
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

    segments = (
        ("reach", float(t_truth[0]), t0 + float(b[3])),
        ("manipulation", t0 + float(b[3]), t0 + float(b[4])),
        ("retreat", t0 + float(b[4]), float(t_truth[-1])),
    )
    gap_records = tuple(
        sorted((Gap(s, t0 + g0, t0 + g1) for s, g0, g1 in gaps), key=lambda g: g.start)
    )
    logger.debug(
        "simulated %s seed %d: %.2f s, %d hand and %d object samples, %d gaps",
        task,
        seed,
        duration,
        len(hand),
        len(obj),
        len(gap_records),
    )
    return Demonstration(
        task=task,
        hand=hand,
        object=obj,
        truth_hand=truth_hand,
        truth_object=truth_object,
        grasp=motion.grasp,
        segments=segments,
        gaps=gap_records,
        geometry=geometry,
        seed=seed,
        hand_outliers=np.intersect1d(t0 + tau_hand[hand_bad], hand.timestamps),
        object_outliers=np.intersect1d(t0 + tau_object[object_bad], obj.timestamps),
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
