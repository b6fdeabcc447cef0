"""The five worlds as they truly are: their geometry and their physical parameters.

This is the lowest of the simulation's rooms (``DESIGN.md``, "The simulation's rooms"): the
true scene of each of the paper's tasks (a cereal box and its shelf, a bowl and an open drawer,
a swivel door, a drawer, a sliding door), drawn from a seed, and the physical parameters that
:mod:`demo2robot.sim.physics` builds its scenes from (the objects' masses, the articulations'
ranges, damping and friction, and :func:`drawn_physics`: one execution's parameters drawn
about them, a sim-to-real gap). Everything here is the world's truth. The person who
demonstrates (:mod:`demo2robot.sim.human`) acts in it and the physics is made of it; the robot
never sees it, only the tracker's files (:mod:`demo2robot.sim.tracker`) and what it is given
(:mod:`demo2robot.sim.knowledge`).

This module knows nothing of the other rooms: how people hold things, how the trackers see, or
what the robot is told. It imports none of them.

Frames (see ``DESIGN.md``): the world frame is the robot's base/camera frame with **+x forward
(towards the object), +y left, +z up**. Each geometry's docstring defines its object frame (the
frame a model-based object tracker reports).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from demo2robot.se3 import SE3

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

#: The simulated tasks (the paper's Cereal, Bowl, Door, Drawer and Slide).
TASKS = ("cereal", "bowl", "door", "drawer", "slide")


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


def unit(v: FloatArray) -> FloatArray:
    """``v`` scaled to unit length (shared with :mod:`demo2robot.sim.human`)."""
    return v / np.linalg.norm(v)


def _frame_from_zx(z: FloatArray, x: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) with columns x, y, z from a z axis and a hint for x."""
    z = unit(z)
    x = unit(x - np.dot(x, z) * z)
    return np.column_stack([x, np.cross(z, x), z])


# -- the worlds' physical parameters ------------------------------------------------------------


@dataclass(frozen=True)
class Articulation:
    """The joint an object hangs on: damped, with dry friction, so that a motion fighting it
    meets resistance.

    Attributes
    ----------
    joint : {"hinge", "slide"}
        A hinge (a door) or a straight slide (a drawer, a sliding door); also the joint's name
        in the physics scene.
    axis : tuple of 3 floats
        The joint's axis in the frame of the object's body (its frame when closed), unit.
    range : tuple of 2 floats
        The joint's travel from closed, radians (hinge) or metres (slide): its stops.
    damping : float
        Viscous damping, N·m·s/rad (hinge) or N·s/m (slide).
    friction : float
        Dry friction, N·m (hinge) or N (slide).
    """

    joint: Literal["hinge", "slide"]
    axis: Vec3
    range: tuple[float, float]
    damping: float
    friction: float


#: a swivel door's hinge
HINGE = Articulation("hinge", (0.0, 0.0, 1.0), (-0.05, 2.0), damping=1.5, friction=0.4)
#: a drawer's or a sliding door's slide
SLIDE = Articulation("slide", (1.0, 0.0, 0.0), (-0.01, 0.6), damping=8.0, friction=2.0)


# -- the worlds' geometry -----------------------------------------------------------------------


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
    mass : float
        Mass of the panel, kg (a class attribute, as is ``articulation``).
    articulation : Articulation
        The hinge (:data:`HINGE`), its axis the panel's z.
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

    mass: ClassVar[float] = 4.0
    articulation: ClassVar[Articulation] = HINGE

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
    mass : float
        Mass of the drawer, kg (a class attribute, as is ``articulation``).
    articulation : Articulation
        The slide (:data:`SLIDE`), along the drawer's x.
    """

    closed_position: Vec3
    quat_xyzw: Quat
    depth: float
    width: float
    height: float
    handle_standoff: float
    handle_length: float
    pull_length: float

    mass: ClassVar[float] = 3.0
    articulation: ClassVar[Articulation] = SLIDE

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
    mass : float
        Mass of the panel, kg (a class attribute, as is ``articulation``).
    articulation : Articulation
        The slide (:data:`SLIDE`), along the panel's x.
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

    mass: ClassVar[float] = 3.0
    articulation: ClassVar[Articulation] = SLIDE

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
    mass : float
        Mass of the box, kg (a class attribute).
    """

    size: Vec3
    grasp_height: float
    shelf_position: Vec3
    shelf_size: Vec3

    mass: ClassVar[float] = 0.4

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
    mass : float
        Mass of the bowl, kg (a class attribute).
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

    mass: ClassVar[float] = 0.3

    def handle_frame(self) -> SE3:
        """Grasp-point frame ``T_bowl_handle``: the top of the rim nearest the person (+x),
        +z up, +x along the rim, y across the wall. Length 1."""
        R = _frame_from_zx(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
        return SE3(R, np.array([self.radius - 0.5 * self.wall, 0.0, 0.5 * self.height]))


#: Any task geometry.
Geometry = CerealGeometry | BowlGeometry | DoorGeometry | DrawerGeometry | SlideGeometry


# -- an execution's physical parameters ---------------------------------------------------------


@dataclass(frozen=True)
class PhysicsParameters:
    """The physical parameters of one execution: the world's own, or drawn about them
    (:func:`drawn_physics`), as a physics scene is built from them.

    Attributes
    ----------
    mass : float
        Mass of the object, kg (the world's: masses are not drawn).
    articulation : Articulation or None
        The object's joint with this execution's damping and dry friction; None for a carried
        object.
    friction_scale : float
        Factor on every contact's sliding friction coefficient (1: the scene's nominal
        friction).
    """

    mass: float
    articulation: Articulation | None
    friction_scale: float = 1.0


def true_physics(geometry: Geometry) -> PhysicsParameters:
    """The world's own physical parameters of ``geometry``'s object (no spread)."""
    articulation = getattr(geometry, "articulation", None)
    return PhysicsParameters(float(geometry.mass), articulation, 1.0)


def drawn_physics(
    geometry: Geometry, rng: np.random.Generator, spread_pct: float
) -> PhysicsParameters:
    """One execution's physical parameters, drawn about the world's (:func:`true_physics`).

    The contact friction scale, the articulation's damping and its dry friction are each the
    true value times ``1 + u``, ``u`` uniform in ``±spread_pct / 100``, drawn from ``rng`` in
    that order (three draws, also for a carried object, so that the stream of draws does not
    depend on the task). The joint's axis and range and the object's mass stay the world's.

    Parameters
    ----------
    geometry : Geometry
        The true world.
    rng : numpy.random.Generator
        One per execution (e.g. ``numpy.random.default_rng([seed, execution])``).
    spread_pct : float
        In ``[0, 100)``; 0 returns the true parameters (and draws nothing).

    Returns
    -------
    PhysicsParameters
    """
    if not (math.isfinite(spread_pct) and 0.0 <= spread_pct < 100.0):
        raise ValueError(f"spread_pct must lie in [0, 100), got {spread_pct!r}")
    truth = true_physics(geometry)
    if spread_pct == 0.0:
        return truth
    s = spread_pct / 100.0
    friction, damping, dry = 1.0 + rng.uniform(-s, s, size=3)
    articulation = truth.articulation
    if articulation is not None:
        articulation = dataclasses.replace(
            articulation,
            damping=float(articulation.damping * damping),
            friction=float(articulation.friction * dry),
        )
    return PhysicsParameters(truth.mass, articulation, float(friction))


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


# -- drawing a world ----------------------------------------------------------------------------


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
#: the geometry class of each task
GEOMETRY_OF_TASK: dict[str, type] = {
    "cereal": CerealGeometry,
    "bowl": BowlGeometry,
    "door": DoorGeometry,
    "drawer": DrawerGeometry,
    "slide": SlideGeometry,
}


def sample_geometry(task: str, rng: np.random.Generator) -> Geometry:
    """The world of a task drawn from ``rng``: where the door, drawer or carried object stands,
    its size, and how far the demonstrator will move it.

    Parameters
    ----------
    task : {"cereal", "bowl", "door", "drawer", "slide"}
    rng : numpy.random.Generator

    Returns
    -------
    Geometry
        Of the class :data:`GEOMETRY_OF_TASK` names for ``task``.
    """
    if task not in _SAMPLERS:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    return _SAMPLERS[task](rng)
