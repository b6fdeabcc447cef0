"""Object meshes for grasp adaption: loading, dense surface samples, exact collision.

A mesh is given in the object's tracked frame (the frame that ``object.tum`` follows). The
paper tests the mesh's vertices; a box has eight, so the surface is sampled by area instead (a
fixed number of points per square metre, seeded), and the in-gripper test and ``p_c`` depend
on the surface, not on how it was triangulated.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import fcl
import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from demo2robot.errors import InputError

FloatArray = NDArray[np.float64]

#: default distance between surface samples, metres
DEFAULT_SPACING = 0.003
#: upper bound on the number of surface samples
MAX_POINTS = 60_000


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A mesh with its surface samples, face centres and an exact collision model.

    Attributes
    ----------
    mesh : trimesh.Trimesh
    points : ndarray, shape (m, 3)
        Surface samples, about ``spacing`` apart, in the object frame.
    normals : ndarray, shape (m, 3)
        Outward unit normals of the faces the samples lie on.
    face_centres : ndarray, shape (f, 3)
        Triangle centroids (``p_o`` of eq. 10 is the closest one to the TCP).
    spacing : float
        Nominal distance between samples, metres.
    name : str
    """

    mesh: trimesh.Trimesh
    points: FloatArray
    normals: FloatArray
    face_centres: FloatArray
    spacing: float
    name: str = ""

    @cached_property
    def collision_object(self) -> fcl.CollisionObject:
        """The mesh as an fcl BVH (built once)."""
        bvh = fcl.BVHModel()
        vertices = np.asarray(self.mesh.vertices, dtype=np.float64)
        faces = np.asarray(self.mesh.faces, dtype=np.int32)
        bvh.beginModel(len(vertices), len(faces))
        bvh.addSubModel(vertices, faces)
        bvh.endModel()
        return fcl.CollisionObject(bvh, fcl.Transform())

    @cached_property
    def face_tree(self) -> cKDTree:
        """A k-d tree of :attr:`face_centres`."""
        return cKDTree(self.face_centres)

    @cached_property
    def sample_tree(self) -> cKDTree:
        """A k-d tree of :attr:`points`."""
        return cKDTree(self.points)

    def inside(self, query: FloatArray) -> NDArray[np.bool_]:
        """Whether points (q, 3) lie inside the object, by the side of the closest sample's
        face they are on; reliable a sample spacing or more from the surface. For a mesh that
        does not enclose a volume (not watertight), nothing is inside."""
        query = np.asarray(query, dtype=np.float64).reshape(-1, 3)
        if not self.mesh.is_watertight:
            return np.zeros(len(query), dtype=bool)
        _, idx = self.sample_tree.query(query)
        side = np.einsum("ij,ij->i", query - self.points[idx], self.normals[idx])
        return np.asarray(side < 0.0)

    @property
    def extent(self) -> FloatArray:
        """Axis-aligned size of the mesh, shape (3,)."""
        return np.asarray(self.mesh.extents, dtype=np.float64)


def object_from_mesh(
    mesh: trimesh.Trimesh,
    spacing: float = DEFAULT_SPACING,
    max_points: int = MAX_POINTS,
    seed: int = 0,
    name: str = "",
) -> ObjectModel:
    """An :class:`ObjectModel` of a triangle mesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        In the object's frame, metres.
    spacing : float
        Target distance between surface samples; ``area / spacing**2`` points, at most
        ``max_points`` (then the spacing grows).
    seed : int
        Seed of the area-weighted sampling, so that a mesh always gives the same samples.

    Raises
    ------
    ValueError
        If the mesh has no faces, non-finite vertices or no area.
    """
    if spacing <= 0:
        raise ValueError(f"spacing must be positive, got {spacing}")
    if len(mesh.faces) == 0:
        raise ValueError("the mesh has no faces")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(vertices)):
        raise ValueError("the mesh has non-finite vertex coordinates")
    area = float(mesh.area)
    if not area > 0:
        raise ValueError("the mesh has no surface area")
    count = int(np.clip(np.ceil(area / spacing**2), 1, max_points))
    if mesh.is_watertight and mesh.volume < 0:
        mesh = mesh.copy()
        mesh.invert()  # faces wound inwards: make the normals point out
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return ObjectModel(
        mesh=mesh,
        points=np.ascontiguousarray(points, dtype=np.float64),
        normals=np.ascontiguousarray(mesh.face_normals[faces], dtype=np.float64),
        face_centres=np.ascontiguousarray(mesh.triangles_center, dtype=np.float64),
        spacing=float(np.sqrt(area / count)),
        name=name,
    )


def load_object(
    path: str | Path, spacing: float = DEFAULT_SPACING, max_points: int = MAX_POINTS, seed: int = 0
) -> ObjectModel:
    """Load a mesh file (any format trimesh reads: OBJ, STL, PLY, OFF, GLB, ...).

    Raises
    ------
    InputError
        If the file is missing, unreadable, or holds no usable triangle mesh.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such mesh file", path)
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many kinds for bad files
        raise InputError(f"cannot read the mesh: {exc}", path) from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError("the file holds no triangle mesh", path)
    try:
        return object_from_mesh(mesh, spacing, max_points, seed, name=path.stem)
    except ValueError as exc:
        raise InputError(str(exc), path) from None
