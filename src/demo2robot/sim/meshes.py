"""Triangle meshes of the simulated tasks' objects, in their tracked object frames.

The demonstrator (:mod:`demo2robot.sim.demonstrator`) describes each scene by numbers; grasp
adaption needs the object's surface. These meshes are built from the same numbers: the door
panel with its vertical handle bar on two posts, the drawer body with its horizontal bar, the
box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray

from demo2robot.sim.demonstrator import BoxGeometry, DoorGeometry, DrawerGeometry, Geometry

FloatArray = NDArray[np.float64]

#: radius of the handle bars, metres
BAR_RADIUS = 0.01
#: side of the square posts that hold a bar, metres
POST_SIZE = 0.015


@dataclass(frozen=True, eq=False)
class Parts:
    """The primitives of an object, in its object frame: what both its mesh and its physics
    scene are built from.

    Attributes
    ----------
    name : str
        Of the body box: ``door_panel``, ``drawer_body`` or ``box``.
    extents : ndarray, shape (3,)
        Size of the body box (the panel, the drawer, the box), centred on the origin.
    bar : tuple of ndarray, shape (3,) each, or None
        The end points of the handle bar's axis (radius :data:`BAR_RADIUS`).
    posts : list of (centre, half extents)
        The boxes that hold the bar, reaching back to the face it stands on.
    """

    name: str
    extents: FloatArray
    bar: tuple[FloatArray, FloatArray] | None = None
    posts: list[tuple[FloatArray, FloatArray]] = field(default_factory=list)


def _handle(
    parts: Parts,
    centre: FloatArray,
    along: FloatArray,
    out: FloatArray,
    length: float,
    standoff: float,
) -> Parts:
    """``parts`` with a bar of ``length`` centred at ``centre`` along the unit ``along``, on two
    posts that reach back ``standoff`` along ``-out``."""
    half = 0.5 * length * along
    posts = []
    for end in (-1.0, 1.0):
        size = np.full(3, POST_SIZE / 2)
        size[int(np.argmax(np.abs(out)))] = standoff / 2
        at = centre + end * (0.5 * length - POST_SIZE) * along - 0.5 * standoff * out
        posts.append((at, size))
    return Parts(parts.name, parts.extents, (centre - half, centre + half), posts)


def object_parts(geometry: Geometry) -> Parts:
    """The primitives of a simulated task's object (see :class:`Parts`)."""
    if isinstance(geometry, DoorGeometry):
        g = geometry
        centre = np.array(
            [g.handle_radius - 0.5 * g.width, g.handle_standoff, g.handle_height - 0.5 * g.height]
        )
        panel = Parts("door_panel", np.array([g.width, g.thickness, g.height]))
        up, out = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
        standoff = g.handle_standoff - 0.5 * g.thickness
        return _handle(panel, centre, up, out, g.handle_length, standoff)
    if isinstance(geometry, DrawerGeometry):
        d = geometry
        body = Parts("drawer_body", np.array([d.depth, d.width, d.height]))
        centre = np.array([0.5 * d.depth + d.handle_standoff, 0.0, 0.0])
        side, out = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
        return _handle(body, centre, side, out, d.handle_length, d.handle_standoff)
    if isinstance(geometry, BoxGeometry):
        return Parts("box", np.asarray(geometry.size, dtype=np.float64))
    raise TypeError(f"no parts for {type(geometry).__name__}")


def _joined(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    mesh = trimesh.util.concatenate(parts)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def object_mesh(geometry: Geometry) -> trimesh.Trimesh:
    """The object of a simulated task as a mesh in its object frame (metres)."""
    parts = object_parts(geometry)
    meshes = [trimesh.creation.box(parts.extents)]
    if parts.bar is not None:
        a, b = parts.bar
        bar = trimesh.creation.cylinder(
            radius=BAR_RADIUS, height=float(np.linalg.norm(b - a)), sections=32
        )
        along = (b - a) / np.linalg.norm(b - a)
        bar.apply_transform(trimesh.geometry.align_vectors(np.array([0.0, 0.0, 1.0]), along))
        bar.apply_translation(0.5 * (a + b))
        meshes.append(bar)
    for centre, half in parts.posts:
        post = trimesh.creation.box(2 * half)
        post.apply_translation(centre)
        meshes.append(post)
    return meshes[0] if len(meshes) == 1 else _joined(meshes)
