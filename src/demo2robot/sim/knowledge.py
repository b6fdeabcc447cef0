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

Today the mesh is the world's own (:func:`demo2robot.sim.meshes.object_mesh`, exact), and the
perceived pose is the true one times the mean of a second of the object tracker's noise.

This module must not reach the physics (:mod:`demo2robot.sim.physics`); what it returns is
plain data (a mesh, poses) that the robot's side is handed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from demo2robot.correct.problem import mean_pose
from demo2robot.se3 import SE3
from demo2robot.sim.meshes import object_mesh
from demo2robot.sim.tasks import Geometry
from demo2robot.sim.tracker import TrackerOptions, perturb


def given_mesh(geometry: Geometry) -> trimesh.Trimesh:
    """The mesh of the object that the robot is given, in the object's tracked frame (the
    frame ``object.tum`` tracks): what grasp adaption works on.

    Parameters
    ----------
    geometry : Geometry
        The true world.

    Returns
    -------
    trimesh.Trimesh
        Today the object's true surface, exactly (:func:`demo2robot.sim.meshes.object_mesh`).
    """
    return object_mesh(geometry)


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
