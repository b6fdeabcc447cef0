"""What the robot is given: the object's mesh and the object's start pose as it perceives them.

The fourth of the simulation's rooms (``DESIGN.md``, "The simulation's rooms"). The robot
learns from the tracker's files (:mod:`demo2robot.sim.tracker`) and from what this module hands
it, and nothing else: the mesh that grasp adaption works on (:func:`given_mesh`) and the
object's start pose before each execution as its own tracker sees it (:func:`perceived_poses`,
with the errors of :func:`perception_errors`). Where the world (:mod:`demo2robot.sim.tasks`)
holds the truth, this module holds the robot's view of it; any difference between the two (a
scanned mesh off by millimetres, bevelled edges, a biased pose) belongs here, as a function of
the true world and a seeded generator, so that the experiments test the robot against what it
could know.

Without sim-to-real gaps the mesh is the world's own (:func:`demo2robot.sim.meshes.object_mesh`,
exact); with them (:class:`~demo2robot.sim.sim_to_real.SimToReal`'s ``mesh_error_mm``) it is a
scan of it: every primitive's dimensions off by up to that much and its edges bevelled, while
the physics keeps the true primitives. The perceived pose is the true one times the mean of a
second of the object tracker's noise.

This module must not reach the physics (:mod:`demo2robot.sim.physics`); what it returns is
plain data (a mesh, poses) that the robot's side is handed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import trimesh

from demo2robot.correct.problem import mean_pose
from demo2robot.se3 import SE3
from demo2robot.sim.meshes import Parts, Primitive, Rod, object_mesh, object_parts, parts_mesh
from demo2robot.sim.sim_to_real import SimToReal
from demo2robot.sim.tasks import GEOMETRY_OF_TASK, TASKS, Geometry
from demo2robot.sim.tracker import TrackerOptions, perturb

#: the largest bevel of a scanned mesh's edges, metres
BEVEL_M = 0.002
#: no scanned dimension shrinks below this fraction of the true one
_SMALLEST = 0.5


def _scanned(p: Primitive, rng: np.random.Generator, error: float) -> Primitive:
    """A primitive as a scan has it: each dimension (a box's three edge lengths; a rod's
    diameter and length) off by ``u * error``, ``u`` uniform in [-1, 1], about the same
    centre; a rod's two ends each move by half of its length's error."""
    if isinstance(p, Rod):
        d_radius, d_a, d_b = rng.uniform(-0.5, 0.5, size=3) * error
        along = (p.b - p.a) / np.linalg.norm(p.b - p.a)
        radius = max(p.radius + d_radius, _SMALLEST * p.radius)
        return dataclasses.replace(p, a=p.a - d_a * along, b=p.b + d_b * along, radius=radius)
    half = np.maximum(p.half + rng.uniform(-0.5, 0.5, size=3) * error, _SMALLEST * p.half)
    return dataclasses.replace(p, half=half)


def scanned_parts(parts: Parts, rng: np.random.Generator, error_m: float) -> Parts:
    """``parts`` with every primitive's dimensions off by up to ``error_m`` (see
    :func:`given_mesh`), drawn from ``rng`` primitive by primitive."""
    return Parts(parts.name, [_scanned(p, rng, error_m) for p in parts.primitives])


def given_mesh(geometry: Geometry, gaps: SimToReal | None = None, seed: int = 0) -> trimesh.Trimesh:
    """The mesh of the object that the robot is given, in the object's tracked frame (the
    frame ``object.tum`` tracks): what grasp adaption works on.

    With ``gaps.mesh_error_mm`` > 0 it is a scan of the object: each primitive of
    :func:`demo2robot.sim.meshes.object_parts` has each of its dimensions off by up to
    ``mesh_error_mm`` (uniform; a box's edge lengths, a rod's diameter and length, about the
    same centre), and every primitive's edges are chamfered by one bevel drawn per object
    uniform in ``[0.5, 1] * min(BEVEL_M, mesh_error_mm)`` (capped at 0.4 of a primitive's
    smallest half size). The primitives of the physics are untouched.

    Parameters
    ----------
    geometry : Geometry
        The true world.
    gaps : SimToReal, optional
        By default none: the object's true surface, exactly
        (:func:`demo2robot.sim.meshes.object_mesh`).
    seed : int, default 0
        Seeds ``numpy.random.default_rng([seed, 23, task])`` (``task`` the task's index in
        :data:`~demo2robot.sim.tasks.TASKS`): the same object scanned with the same seed gives
        the same mesh.

    Returns
    -------
    trimesh.Trimesh
    """
    if gaps is None or not gaps.mesh_error_mm:
        return object_mesh(geometry)
    task = next(t for t, cls in GEOMETRY_OF_TASK.items() if isinstance(geometry, cls))
    rng = np.random.default_rng([seed, 23, TASKS.index(task)])
    error = 1e-3 * gaps.mesh_error_mm
    bevel = rng.uniform(0.5, 1.0) * min(BEVEL_M, error)
    return parts_mesh(scanned_parts(object_parts(geometry), rng, error), bevel)


def perception_errors(
    executions: int, look_frames: int, seed: int, tracker: TrackerOptions | None = None
) -> SE3:
    """How wrong the robot sees the object's start pose in each execution: the mean of
    ``look_frames`` measurements by the demonstrations' object tracker
    (:func:`demo2robot.sim.tracker.perturb`), seeded, the same for every method.

    Parameters
    ----------
    executions : int
        How many errors (one per execution).
    look_frames : int
        Tracker frames the robot averages (one second at 30 Hz: 30).
    seed : int
        Seeds ``numpy.random.default_rng([seed, 11])``.
    tracker : TrackerOptions, optional
        Whose object noise; ``TrackerOptions()`` by default.

    Returns
    -------
    SE3, length ``executions``
        ``T_true_perceived``: the perceived pose is the true one times this (right).
    """
    t = tracker or TrackerOptions()
    rng = np.random.default_rng([seed, 11])
    errors = [
        mean_pose(perturb(rng, SE3.identity(look_frames), t.object_noise_m, t.object_noise_rad))
        for _ in range(executions)
    ]
    return SE3.concatenate(errors)


def perceived_poses(true_poses: Sequence[SE3], errors: SE3) -> SE3:
    """The object's start poses as the robot perceives them: each true pose (length 1) times
    its error (:func:`perception_errors`), on the right.

    Parameters
    ----------
    true_poses : sequence of SE3
        ``T_world_object`` before each execution, length 1 each.
    errors : SE3, length at least ``len(true_poses)``

    Returns
    -------
    SE3, length ``len(true_poses)``
    """
    return SE3.concatenate([pose @ errors[i] for i, pose in enumerate(true_poses)])
