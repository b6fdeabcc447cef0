"""Simulation: a simulated human demonstrator seen by a robot's trackers, and the tasks' scenes."""

from demo2robot.sim.demonstrator import (
    TASKS,
    TRUTH_RATE_HZ,
    BowlGeometry,
    CerealGeometry,
    Demonstration,
    DoorGeometry,
    DrawerGeometry,
    Gap,
    Geometry,
    SlideGeometry,
    TrackerOptions,
    moved,
    simulate,
    write_demonstration,
    write_demonstrations,
)

__all__ = [
    "TASKS",
    "TRUTH_RATE_HZ",
    "BowlGeometry",
    "CerealGeometry",
    "Demonstration",
    "DoorGeometry",
    "DrawerGeometry",
    "Gap",
    "Geometry",
    "SlideGeometry",
    "TrackerOptions",
    "moved",
    "simulate",
    "write_demonstration",
    "write_demonstrations",
]
