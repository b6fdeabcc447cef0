"""The bundled example, end to end: what ``demo2robot demo`` runs.

The bundled door demonstration (simulated, seed 0, the hand hidden for 1.2 s mid-opening) and
two more demonstrations of the same door (seeds 1 and 2, simulated here) are learnt with the
door's mesh and the PR2 gripper; the model is generated for the door moved and turned, and the
generated opening is compared with the door's true arc.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from scipy.spatial.transform import Rotation

from demo2robot.evaluation import ArcCheck, door_arc_check
from demo2robot.io.outputs import write_robot_trajectory
from demo2robot.motion import write_model
from demo2robot.pipeline import LearnedTask, learn
from demo2robot.se3 import SE3
from demo2robot.sim import DoorGeometry, simulate, write_demonstration
from demo2robot.sim.knowledge import given_mesh

#: the seed the bundled demonstration was simulated with, and those of the extra ones
EXAMPLE_SEED, EXTRA_SEEDS = 0, (1, 2)
#: where the door stands for generation, relative to the demonstrated scene
PLACEMENT = SE3.from_pos_quat(
    [0.15, -0.2, 0.05], Rotation.from_euler("z", 25, degrees=True).as_quat()
)


def example_folder() -> Path:
    """The bundled example demonstration (a simulated door, with ground truth)."""
    return Path(str(resources.files("demo2robot") / "data" / "example_door"))


@dataclass(frozen=True, eq=False)
class ExampleRun:
    """What the example produced beyond the correction of the bundled demonstration."""

    learned: LearnedTask
    arc: ArcCheck


def learn_example(folder: Path) -> ExampleRun:
    """Learn the door of the bundled example and generate it elsewhere, writing into
    ``folder``: ``demonstrations/`` (the three raw demonstrations), ``door.stl`` (the mesh),
    ``model.json`` and ``generated/`` (``tcp.tum``, ``segments.csv``)."""
    geometry = simulate("door", EXAMPLE_SEED).geometry
    assert isinstance(geometry, DoorGeometry)
    demos = folder / "demonstrations"
    dirs = [demos / f"door{EXAMPLE_SEED}"]
    shutil.copytree(example_folder(), dirs[0])
    for seed in EXTRA_SEEDS:
        dirs.append(demos / f"door{seed}")
        dirs[-1].mkdir(parents=True)
        write_demonstration(simulate("door", seed, geometry=geometry), dirs[-1])
    mesh = given_mesh(geometry)
    mesh.export(folder / "door.stl")
    learned = learn(dirs, folder / "door.stl", "pr2")
    write_model(folder / "model.json", learned.model)
    traj = learned.model.generate(PLACEMENT @ geometry.pose_at([0.0]))
    (folder / "generated").mkdir()
    write_robot_trajectory(
        folder / "generated", traj.timestamps, traj.tcp, traj.labels, traj.gripper_closed
    )
    arc = door_arc_check(geometry, PLACEMENT, traj.tcp, traj.labels, learned.grasp.grasp)
    return ExampleRun(learned, arc)
