"""Triangle meshes of the simulated tasks' objects, in their tracked object frames.

The demonstrator (:mod:`demo2robot.sim.demonstrator`) describes each scene by numbers; grasp
adaption needs the object's surface. These meshes are built from the same numbers: the door
panel with its vertical handle bar on two posts, the drawer body with its horizontal bar, the
box.
"""

from __future__ import annotations

import numpy as np
import trimesh

from demo2robot.sim.demonstrator import BoxGeometry, DoorGeometry, DrawerGeometry, Geometry

#: radius of the handle bars, metres
BAR_RADIUS = 0.01
#: side of the square posts that hold a bar, metres
POST_SIZE = 0.015


def _bar_on_posts(
    centre: np.ndarray, along: np.ndarray, out: np.ndarray, length: float, standoff: float
) -> list[trimesh.Trimesh]:
    """A bar of ``length`` centred at ``centre`` along the unit ``along``, on two posts that
    reach back ``standoff`` along ``-out`` to the face it stands on."""
    bar = trimesh.creation.cylinder(radius=BAR_RADIUS, height=length, sections=32)
    z = np.array([0.0, 0.0, 1.0])
    bar.apply_transform(trimesh.geometry.align_vectors(z, along))
    bar.apply_translation(centre)
    parts = [bar]
    for end in (-1.0, 1.0):
        post = trimesh.creation.box(np.full(3, POST_SIZE))
        # stretch the post along `out` to span the standoff
        scale = np.eye(4)
        axis = int(np.argmax(np.abs(out)))
        scale[axis, axis] = standoff / POST_SIZE
        post.apply_transform(scale)
        at = centre + end * (0.5 * length - POST_SIZE) * along - 0.5 * standoff * out
        post.apply_translation(at)
        parts.append(post)
    return parts


def _joined(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    mesh = trimesh.util.concatenate(parts)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def object_mesh(geometry: Geometry) -> trimesh.Trimesh:
    """The object of a simulated task as a mesh in its object frame (metres)."""
    if isinstance(geometry, DoorGeometry):
        g = geometry
        panel = trimesh.creation.box((g.width, g.thickness, g.height))
        centre = np.array(
            [g.handle_radius - 0.5 * g.width, g.handle_standoff, g.handle_height - 0.5 * g.height]
        )
        standoff = g.handle_standoff - 0.5 * g.thickness
        bar = _bar_on_posts(
            centre, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), g.handle_length, standoff
        )
        return _joined([panel, *bar])
    if isinstance(geometry, DrawerGeometry):
        d = geometry
        body = trimesh.creation.box((d.depth, d.width, d.height))
        centre = np.array([0.5 * d.depth + d.handle_standoff, 0.0, 0.0])
        bar = _bar_on_posts(
            centre,
            np.array([0.0, 1.0, 0.0]),
            np.array([1.0, 0.0, 0.0]),
            d.handle_length,
            d.handle_standoff,
        )
        return _joined([body, *bar])
    if isinstance(geometry, BoxGeometry):
        return trimesh.creation.box(geometry.size)
    raise TypeError(f"no mesh for {type(geometry).__name__}")
