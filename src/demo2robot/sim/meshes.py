"""The simulated tasks' objects and furniture as primitives, and the objects as triangle meshes.

The world (:mod:`demo2robot.sim.tasks`) describes each scene by numbers; grasp adaption needs
the object's surface and physics needs its shape. Both are built from one list of primitives
per object (:func:`object_parts`), in its tracked object frame: the door panel and the
sliding door with a vertical handle bar on two posts, the drawer body with its horizontal bar, the
cereal box, the bowl (a flat bottom and a ring of wall plates). :func:`furniture` gives what the
carried objects stand on, in the world frame: the table, the shelf, the open drawer.

These are the world's true shapes; the robot is handed a mesh only through
:func:`demo2robot.sim.knowledge.given_mesh` (with sim-to-real gaps a scan of them: each
primitive's size a little off, its edges bevelled, built by :func:`parts_mesh`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from demo2robot.sim.tasks import (
    BowlGeometry,
    CerealGeometry,
    DoorGeometry,
    DrawerGeometry,
    Geometry,
    SlideGeometry,
)

FloatArray = NDArray[np.float64]

#: radius of the door's and the drawer's handle bars, metres
BAR_RADIUS = 0.01
#: side of the square posts that hold a bar, metres
POST_SIZE = 0.015
#: plates in the ring of a bowl's wall
BOWL_PLATES = 24
#: table top around a carried object's start: size (x, y) and thickness, metres
TABLE_SIZE = (0.36, 0.36, 0.04)
#: thickness of the open drawer's floor and walls, metres
DRAWER_BOARD = 0.015


@dataclass(frozen=True, eq=False)
class Box:
    """A box primitive: ``centre`` and ``half`` extents along the axes of ``rotation``."""

    name: str
    centre: FloatArray
    half: FloatArray
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))


@dataclass(frozen=True, eq=False)
class Rod:
    """A cylinder of ``radius`` from ``a`` to ``b``; in physics a capsule (a bar, whose rounded
    ends lie inside its posts) unless ``capsule`` is false (a flat disc)."""

    name: str
    a: FloatArray
    b: FloatArray
    radius: float
    capsule: bool = True


Primitive = Box | Rod


@dataclass(frozen=True, eq=False)
class Parts:
    """The primitives of an object, in its object frame.

    Attributes
    ----------
    name : str
        The object's name: ``cereal_box``, ``bowl``, ``door_panel``, ``drawer_body`` or
        ``slide_panel``; its main primitive has this name.
    primitives : list of Box or Rod
        Names starting with ``handle`` are the handle (bar and posts).
    """

    name: str
    primitives: list[Primitive]

    @property
    def graspable(self) -> tuple[str, ...]:
        """The primitives a gripper may touch before its grasp is made, and must hold: the
        handle (its bar and the posts it stands on, one rigid part), or the whole of an object
        without one."""
        names = tuple(p.name for p in self.primitives)
        handle = tuple(n for n in names if n.startswith("handle"))
        return handle or names


def _handle(
    centre: FloatArray,
    along: FloatArray,
    out: FloatArray,
    length: float,
    standoff: float,
    radius: float,
) -> list[Primitive]:
    """A bar of ``length`` centred at ``centre`` along the unit ``along``, on two posts that
    reach back ``standoff`` along ``-out`` to the face it stands on."""
    half = 0.5 * length * along
    parts: list[Primitive] = [Rod("handle_bar", centre - half, centre + half, radius)]
    for k, end in enumerate((-1.0, 1.0)):
        size = np.full(3, POST_SIZE / 2)
        size[int(np.argmax(np.abs(out)))] = standoff / 2
        at = centre + end * (0.5 * length - POST_SIZE) * along - 0.5 * standoff * out
        parts.append(Box(f"handle_post{k}", at, size))
    return parts


def _bowl(g: BowlGeometry) -> list[Primitive]:
    """A flat bottom, a ring of plates leaning out from it, and on those an upright ring of
    plates up to the rim."""
    h, w = g.height, g.wall
    bottom = Rod(
        "bowl",
        np.array([0.0, 0.0, -0.5 * h]),
        np.array([0.0, 0.0, -0.5 * h + w]),
        g.bottom_radius - 0.5 * w,
        capsule=False,
    )
    parts: list[Primitive] = [bottom]
    slope = h - g.rim_height  # the sloping part of the wall, from the bottom up
    lean = float(np.arctan2(g.radius - g.bottom_radius, slope))
    slant = float(np.hypot(g.radius - g.bottom_radius, slope))
    mid = 0.5 * (g.radius + g.bottom_radius) - 0.5 * w
    rim = g.radius - 0.5 * w
    chord = 2.0 * np.pi * g.radius / BOWL_PLATES * 1.05
    for k in range(BOWL_PLATES):
        azimuth = 2.0 * np.pi * k / BOWL_PLATES
        c, s = np.cos(azimuth), np.sin(azimuth)
        R = Rotation.from_euler("ZY", [azimuth, lean]).as_matrix()  # plate normal: outwards
        # the plate's lower inner edge on the bottom's plane, not below it
        lift = 0.5 * w * np.sin(lean)
        centre = np.array([mid * c, mid * s, -0.5 * h + 0.5 * slope + lift])
        parts.append(Box(f"bowl_wall{k}", centre, np.array([0.5 * w, 0.5 * chord, 0.5 * slant]), R))
        upright = Rotation.from_euler("Z", azimuth).as_matrix()
        centre = np.array([rim * c, rim * s, 0.5 * h - 0.5 * g.rim_height])
        half = np.array([0.5 * w, 0.5 * chord, 0.5 * g.rim_height])
        parts.append(Box(f"bowl_rim{k}", centre, half, upright))
    return parts


def object_parts(geometry: Geometry) -> Parts:
    """The primitives of a simulated task's object (see :class:`Parts`)."""
    up = np.array([0.0, 0.0, 1.0])
    if isinstance(geometry, DoorGeometry):
        g = geometry
        centre = np.array(
            [g.handle_radius - 0.5 * g.width, g.handle_standoff, g.handle_height - 0.5 * g.height]
        )
        panel = Box("door_panel", np.zeros(3), 0.5 * np.array([g.width, g.thickness, g.height]))
        standoff = g.handle_standoff - 0.5 * g.thickness
        out = np.array([0.0, 1.0, 0.0])
        return Parts(
            "door_panel", [panel, *_handle(centre, up, out, g.handle_length, standoff, BAR_RADIUS)]
        )
    if isinstance(geometry, SlideGeometry):
        s = geometry
        centre = np.array([s.handle_x, s.handle_standoff, s.handle_z])
        panel = Box("slide_panel", np.zeros(3), 0.5 * np.array([s.width, s.thickness, s.height]))
        standoff = s.handle_standoff - 0.5 * s.thickness
        out = np.array([0.0, 1.0, 0.0])
        bar = _handle(centre, up, out, s.handle_length, standoff, s.handle_radius)
        return Parts("slide_panel", [panel, *bar])
    if isinstance(geometry, DrawerGeometry):
        d = geometry
        body = Box("drawer_body", np.zeros(3), 0.5 * np.array([d.depth, d.width, d.height]))
        centre = np.array([0.5 * d.depth + d.handle_standoff, 0.0, 0.0])
        side, out = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
        bar = _handle(centre, side, out, d.handle_length, d.handle_standoff, BAR_RADIUS)
        return Parts("drawer_body", [body, *bar])
    if isinstance(geometry, CerealGeometry):
        half = 0.5 * np.asarray(geometry.size, dtype=np.float64)
        return Parts("cereal_box", [Box("cereal_box", np.zeros(3), half)])
    if isinstance(geometry, BowlGeometry):
        return Parts("bowl", _bowl(geometry))
    raise TypeError(f"no parts for {type(geometry).__name__}")


def _yawed(yaw: float) -> FloatArray:
    return np.asarray(Rotation.from_euler("z", yaw).as_matrix(), dtype=np.float64)


def furniture(geometry: Geometry) -> list[Box]:
    """What a carried object stands on, in the world frame: the table under its start and the
    shelf (cereal) or the open drawer (bowl) at its target. Empty for the other tasks, whose
    object is its own furniture."""
    if not isinstance(geometry, CerealGeometry | BowlGeometry):
        return []
    tx, ty, tt = TABLE_SIZE
    start = np.asarray(geometry.start_position)
    top = np.array([start[0], start[1], geometry.table_height - 0.5 * tt])
    out = [Box("table", top, np.array([tx / 2, ty / 2, tt / 2]), _yawed(geometry.start_yaw))]
    if isinstance(geometry, CerealGeometry):
        sx, sy, st = geometry.shelf_size
        board = np.asarray(geometry.shelf_position) - [0.0, 0.0, 0.5 * st]
        out.append(
            Box("shelf", board, np.array([sx / 2, sy / 2, st / 2]), _yawed(geometry.end_yaw))
        )
        return out
    R = _yawed(geometry.drawer_yaw)
    floor = np.asarray(geometry.drawer_position)
    lx, ly = geometry.drawer_inner
    b, wall = DRAWER_BOARD, geometry.drawer_wall_height
    out.append(
        Box("drawer_floor", floor - [0, 0, b / 2], np.array([lx / 2 + b, ly / 2 + b, b / 2]), R)
    )
    for k, (along, half) in enumerate(
        [
            ([lx / 2 + b / 2, 0.0], [b / 2, ly / 2 + b, wall / 2]),
            ([-lx / 2 - b / 2, 0.0], [b / 2, ly / 2 + b, wall / 2]),
            ([0.0, ly / 2 + b / 2], [lx / 2 + b, b / 2, wall / 2]),
            ([0.0, -ly / 2 - b / 2], [lx / 2 + b, b / 2, wall / 2]),
        ]
    ):
        centre = floor + R @ np.array([along[0], along[1], wall / 2])
        out.append(Box(f"drawer_wall{k}", centre, np.asarray(half, dtype=np.float64), R))
    return out


def target_region(geometry: Geometry, height_tolerance: float) -> Box | None:
    """Where a carried object must come to rest, in the world frame: a box about its
    demonstrated final pose as large as the shelf board (cereal) or the drawer's inside
    (bowl), ``height_tolerance`` above and below. None for the other tasks."""
    if not isinstance(geometry, CerealGeometry | BowlGeometry):
        return None
    end = geometry.end_pose().translation[0]
    if isinstance(geometry, CerealGeometry):
        reach, yaw = 0.5 * np.array(geometry.shelf_size[:2]), geometry.end_yaw
    else:
        reach, yaw = 0.5 * np.array(geometry.drawer_inner), geometry.drawer_yaw
    return Box("target", end, np.array([*reach, height_tolerance]), _yawed(yaw))


def _bevelled_box(primitive: Box, bevel: float) -> trimesh.Trimesh:
    """A box with all twelve edges chamfered by ``bevel`` (at most 0.4 of its smallest half
    extent): the convex hull of its corners each cut back along two axes."""
    h = primitive.half
    c = min(bevel, 0.4 * float(h.min()))
    signs = np.array(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0])).reshape(3, -1).T
    points = np.concatenate([signs * (h - c * (1.0 - np.eye(3)[k])) for k in range(3)])
    mesh = trimesh.convex.convex_hull(points @ primitive.rotation.T + primitive.centre)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def _bevelled_rod(primitive: Rod, bevel: float, sections: int = 32) -> trimesh.Trimesh:
    """A cylinder with both end edges chamfered by ``bevel`` (at most 0.4 of its radius and of
    half its length): the convex hull of four rings."""
    a, b = primitive.a, primitive.b
    length = float(np.linalg.norm(b - a))
    r = primitive.radius
    c = min(bevel, 0.4 * r, 0.2 * length)
    angle = 2.0 * np.pi * np.arange(sections) / sections
    ring = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(sections)])
    rings = [
        ring * (r - c) + [0.0, 0.0, -0.5 * length],
        ring * r + [0.0, 0.0, -0.5 * length + c],
        ring * r + [0.0, 0.0, 0.5 * length - c],
        ring * (r - c) + [0.0, 0.0, 0.5 * length],
    ]
    along = (b - a) / length
    T = trimesh.geometry.align_vectors(np.array([0.0, 0.0, 1.0]), along)
    points = np.concatenate(rings) @ T[:3, :3].T + 0.5 * (a + b)
    mesh = trimesh.convex.convex_hull(points)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def _mesh(primitive: Primitive, bevel: float = 0.0) -> trimesh.Trimesh:
    if bevel > 0.0:
        if isinstance(primitive, Rod):
            return _bevelled_rod(primitive, bevel)
        return _bevelled_box(primitive, bevel)
    if isinstance(primitive, Rod):
        a, b = primitive.a, primitive.b
        rod = trimesh.creation.cylinder(
            radius=primitive.radius, height=float(np.linalg.norm(b - a)), sections=32
        )
        along = (b - a) / np.linalg.norm(b - a)
        rod.apply_transform(trimesh.geometry.align_vectors(np.array([0.0, 0.0, 1.0]), along))
        rod.apply_translation(0.5 * (a + b))
        return rod
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = primitive.rotation, primitive.centre
    return trimesh.creation.box(2 * primitive.half, transform=T)


def parts_mesh(parts: Parts, bevel: float = 0.0) -> trimesh.Trimesh:
    """The primitives of ``parts`` as one mesh in their frame (metres), each with its edges
    chamfered by ``bevel`` (m; 0: sharp, as :func:`object_mesh`)."""
    meshes = [_mesh(p, bevel) for p in parts.primitives]
    if len(meshes) == 1:
        return meshes[0]
    mesh = trimesh.util.concatenate(meshes)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def object_mesh(geometry: Geometry) -> trimesh.Trimesh:
    """The object of a simulated task as a mesh in its object frame (metres): its true
    surface, sharp-edged."""
    return parts_mesh(object_parts(geometry))
