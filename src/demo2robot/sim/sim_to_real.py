"""How far the simulated real world differs from what the robot is given: the sim-to-real gaps.

Without gaps, the demonstrator, the physics scene and the mesh handed to grasp adaption are
all made of one true geometry, the hand marker sits on the palm with the gripper's own axes,
the trackers are unbiased and the hand holds the object rigidly. An experiment run like that
cannot fail for the reasons a real one does. :class:`SimToReal` holds the magnitudes of the
differences that the rooms (``DESIGN.md``, "The simulation's rooms") put between the world and
the robot's view of it; each room draws its own from its own seeded generators:

- ``marker_mount_deg``, ``marker_mount_jitter_deg``, ``marker_offset_mm``: the hand marker is
  mounted on the back of the hand turned by ``marker_mount_deg`` about an axis drawn per task
  and recording session, ``marker_offset_mm`` from the palm frame's origin, and re-mounted
  between demonstrations by up to ``marker_mount_jitter_deg`` (:mod:`demo2robot.sim.human`,
  :func:`~demo2robot.sim.human.sample_mount`). The tracker reports the marker, not the palm.
- ``mesh_error_mm``: each primitive of the mesh the robot is given is off by up to this much in
  each of its dimensions, and its edges are bevelled (:func:`demo2robot.sim.knowledge.given_mesh`).
- ``tracker_bias_mm``: each tracker stream of a demonstration is offset by a constant vector of
  up to this length (:func:`demo2robot.sim.tracker.draw_bias`).
- ``in_hand_slip_mm``: the hand slips this far on the object, smoothly, over the manipulation
  (:func:`demo2robot.sim.human.sample_slip`).
- ``physics_spread_pct``: each execution's contact friction, joint damping and dry friction are
  drawn within ±this per cent of the truth (:func:`demo2robot.sim.tasks.drawn_physics`).

This module imports nothing of the simulation, so that every room may use it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SimToReal:
    """The magnitudes of the sim-to-real gaps (the defaults: on; :meth:`none`: all off).

    Attributes
    ----------
    marker_mount_deg : float
        Angle (degrees) by which the hand marker's frame is turned from the palm's (the frame
        that holds the object, with the gripper's axes: +z the approach). Tens of degrees: a
        marker strapped on the back of a hand is not aligned with anything. Default 30.
    marker_mount_jitter_deg : float
        Largest change (degrees) of the mount between demonstrations (the marker is strapped on
        again, the glove sits differently). Default 3.
    marker_offset_mm : float
        Distance (mm) of the marker's origin from the palm frame's origin: the marker sits off
        the centre of the back of the hand, on a small stand. Default 20.
    mesh_error_mm : float
        Largest error (mm) of each dimension of each primitive of the given mesh (a scan);
        its edges are also bevelled by up to 2 mm when this is positive. Default 3.
    tracker_bias_mm : float
        Largest length (mm) of each tracker stream's constant position bias, drawn per
        demonstration and stream. Default 3.
    in_hand_slip_mm : float
        How far (mm) the hand slips on the object over a manipulation. Default 3.
    physics_spread_pct : float
        Spread (per cent, either way) of each execution's physical parameters about the
        world's: contact friction, the articulation's damping and dry friction. Default 30.
    """

    marker_mount_deg: float = 30.0
    marker_mount_jitter_deg: float = 3.0
    marker_offset_mm: float = 20.0
    mesh_error_mm: float = 3.0
    tracker_bias_mm: float = 3.0
    in_hand_slip_mm: float = 3.0
    physics_spread_pct: float = 30.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {value!r}")
        if self.marker_mount_deg > 180.0:
            raise ValueError(f"marker_mount_deg must be at most 180, got {self.marker_mount_deg!r}")
        if self.marker_mount_jitter_deg > 90.0:
            raise ValueError(
                f"marker_mount_jitter_deg must be at most 90, got {self.marker_mount_jitter_deg!r}"
            )
        if self.physics_spread_pct >= 100.0:
            raise ValueError(
                f"physics_spread_pct must be below 100, got {self.physics_spread_pct!r}"
            )

    @classmethod
    def none(cls) -> SimToReal:
        """No gaps: every magnitude 0 (the simulation as without :class:`SimToReal`)."""
        return cls(**{f.name: 0.0 for f in dataclasses.fields(cls)})

    @property
    def active(self) -> bool:
        """Whether any gap is switched on."""
        return any(getattr(self, f.name) for f in dataclasses.fields(self))

    def record(self) -> dict[str, float]:
        """The magnitudes by name, the unit in the name (``results.json``'s ``sim_to_real``)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


def active(gaps: SimToReal | None) -> SimToReal | None:
    """``gaps`` if any of them is on, else None (no gaps: the code paths of old)."""
    return gaps if gaps is not None and gaps.active else None
