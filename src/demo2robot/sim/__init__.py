"""Simulation: a simulated human demonstrator seen by a robot's trackers."""

from demo2robot.sim.demonstrator import (
    TASKS,
    TRUTH_RATE_HZ,
    BoxGeometry,
    Demonstration,
    DoorGeometry,
    DrawerGeometry,
    Gap,
    Geometry,
    TrackerOptions,
    moved,
    simulate,
    write_demonstration,
    write_demonstrations,
)

__all__ = [
    "TASKS",
    "TRUTH_RATE_HZ",
    "BoxGeometry",
    "Demonstration",
    "DoorGeometry",
    "DrawerGeometry",
    "Gap",
    "Geometry",
    "TrackerOptions",
    "moved",
    "simulate",
    "write_demonstration",
    "write_demonstrations",
]
