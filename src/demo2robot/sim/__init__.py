"""Simulation: a simulated human demonstrator seen by a robot's trackers, and the tasks' scenes.

The simulation is kept in rooms (``DESIGN.md``, "The simulation's rooms"), so that what the
robot knows differs from what the world is: :mod:`~demo2robot.sim.tasks` (the five worlds' true
geometry and physical parameters), :mod:`~demo2robot.sim.human` (how a person grasps and moves),
:mod:`~demo2robot.sim.tracker` (what the cameras report), :mod:`~demo2robot.sim.knowledge` (what
the robot is given: the object's mesh, its perceived start pose) and
:mod:`~demo2robot.sim.physics` (scenes and execution). :mod:`~demo2robot.sim.demonstrator` puts
the world, the person and the trackers together into a :class:`Demonstration`.
:class:`SimToReal` holds the magnitudes of the sim-to-real gaps that the rooms draw between the
world and the robot's view of it (:mod:`~demo2robot.sim.sim_to_real`).
"""

from demo2robot.sim.demonstrator import (
    TRUTH_RATE_HZ,
    Demonstration,
    DrawnGaps,
    simulate,
    write_demonstration,
    write_demonstrations,
)
from demo2robot.sim.sim_to_real import SimToReal
from demo2robot.sim.tasks import (
    TASKS,
    BowlGeometry,
    CerealGeometry,
    DoorGeometry,
    DrawerGeometry,
    Geometry,
    PhysicsParameters,
    SlideGeometry,
    drawn_physics,
    moved,
    true_physics,
)
from demo2robot.sim.tracker import Gap, TrackerOptions

__all__ = [
    "TASKS",
    "TRUTH_RATE_HZ",
    "BowlGeometry",
    "CerealGeometry",
    "Demonstration",
    "DoorGeometry",
    "DrawerGeometry",
    "DrawnGaps",
    "Gap",
    "Geometry",
    "PhysicsParameters",
    "SimToReal",
    "SlideGeometry",
    "TrackerOptions",
    "drawn_physics",
    "moved",
    "simulate",
    "true_physics",
    "write_demonstration",
    "write_demonstrations",
]
