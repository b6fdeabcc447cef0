"""The paper's experiments (§VI) in MuJoCo physics, for the tasks that have a physics scene.

For each task, demonstrations of one object are simulated (the demonstrator of
:mod:`demo2robot.sim`), learnt in several ways, and each model is executed with the object
standing at varied poses:

* ``adapted``: the approach (trajectory correction and grasp adaption) against ``unadapted``,
  learnt from the interpolated hand trajectory with the hand pose as the grasp (experiment 1);
* ``cross_grasp``: the task executed with the hand-to-gripper offset of each task's
  adaption, and with their average (Table I);
* ``execution_error_mm``: models from corrected and from interpolated trajectories, both with
  grasp adaption; the distance of the executed TCP to the commanded path (Fig. 7).

Every method sees the same demonstrations, the same object poses and the same physics.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from demo2robot.correct.problem import mean_pose
from demo2robot.grasp import GripperSpec, load_gripper, object_from_mesh
from demo2robot.pipeline import LearnedTask, learn
from demo2robot.se3 import SE3
from demo2robot.sim import Geometry, moved, write_demonstrations
from demo2robot.sim.meshes import object_mesh
from demo2robot.sim.physics import build_scene, execute, path_distance, succeeded

#: the tasks with a physics scene so far
PHYSICS_TASKS = ("door", "drawer")


@dataclass(frozen=True)
class ExperimentOptions:
    """Sizes of the experiments.

    Attributes
    ----------
    demonstrations : int
        Demonstrations learnt per task.
    executions : int
        Executions per task and method, the object at a new pose each time.
    shift, turn : float
        Largest displacement (metres, in the floor plane) and turn (radians, about the
        vertical) of the object from where it was demonstrated.
    seed : int
    """

    demonstrations: int = 3
    executions: int = 5
    shift: float = 0.1
    turn: float = np.deg2rad(15.0)
    seed: int = 0


def placements(options: ExperimentOptions, about: np.ndarray) -> list[SE3]:
    """The object poses of the executions: turns about the vertical through ``about`` and
    shifts in the floor plane, seeded."""
    rng = np.random.default_rng([options.seed, 7])
    out = []
    for _ in range(options.executions):
        turn = Rotation.from_euler("z", rng.uniform(-options.turn, options.turn)).as_matrix()
        shift = np.append(rng.uniform(-options.shift, options.shift, 2), 0.0)
        out.append(SE3(turn[None], (about - turn @ about + shift)[None]))
    return out


@dataclass(frozen=True)
class Trial:
    """One execution."""

    success: bool
    grasped: bool
    collided: bool
    travel_fraction: float
    error_mean_mm: float
    error_max_mm: float


@dataclass
class TaskResults:
    """Every trial of one task, by method."""

    task: str
    trials: dict[str, list[Trial]] = field(default_factory=dict)
    #: ``adapted``: the adapted grasp as a hand-to-gripper offset ``T_hand_tcp``; ``hand``: the
    #: mean demonstrated ``T_object_hand``
    grasps: dict[str, SE3] = field(default_factory=dict)

    def record(self, method: str) -> dict[str, int]:
        t = self.trials.get(method, [])
        return {"trials": len(t), "successes": sum(x.success for x in t)}


def _run(
    learned: LearnedTask, geometry: Geometry, where: Sequence[SE3], gripper: GripperSpec
) -> list[Trial]:
    trials = []
    for placement in where:
        scene_geometry = moved(geometry, placement)
        traj = learned.model.generate(placement @ geometry.pose_at([0.0]))
        scene = build_scene(scene_geometry, gripper, traj.tcp[0])
        run = execute(scene, traj, gripper)
        err = path_distance(run.tcp, run.commanded.translation) * 1e3
        trials.append(
            Trial(
                success=succeeded(run, scene),
                grasped=run.grasped,
                collided=bool(run.collisions),
                travel_fraction=run.travel / scene.demonstrated_travel,
                error_mean_mm=float(err.mean()),
                error_max_mm=float(err.max()),
            )
        )
    return trials


def hand_to_tcp(learned: LearnedTask) -> SE3:
    """The fixed hand-to-gripper offset of a learnt grasp: ``mean(X_G)^-1 x_g*``."""
    assert learned.demonstrated is not None
    return mean_pose(learned.demonstrated).inv() @ learned.grasp.grasp


def run_experiments(
    tasks: Sequence[str] = PHYSICS_TASKS,
    options: ExperimentOptions | None = None,
    gripper: str | GripperSpec = "pr2",
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the experiments on ``tasks``; the ``results.json`` content."""
    opt = options or ExperimentOptions()
    spec = gripper if isinstance(gripper, GripperSpec) else load_gripper(gripper)
    say = progress or (lambda _: None)
    results: dict[str, TaskResults] = {}
    learnt: dict[str, tuple[Geometry, list[Path], Any, list[SE3]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for task in tasks:
            seeds = range(opt.seed, opt.seed + opt.demonstrations)
            geometry, folders = write_demonstrations(task, tmp, seeds)
            model = object_from_mesh(object_mesh(geometry))
            centre = geometry.pose_at([0.0]).translation[0]
            where = placements(opt, centre)
            learnt[task] = (geometry, folders, model, where)
            res = results[task] = TaskResults(task)
            for method, corrected, adapted in (
                ("adapted", True, True),
                ("unadapted", False, False),
                ("interpolated", False, True),
            ):
                say(f"{task}: {method}")
                learned = learn(folders, model, spec, corrected=corrected, adapted=adapted)
                res.trials[method] = _run(learned, geometry, where, spec)
                if method == "adapted":
                    assert learned.demonstrated is not None
                    res.grasps["adapted"] = hand_to_tcp(learned)
                    res.grasps["hand"] = mean_pose(learned.demonstrated)  # T_object_hand
        # Table I: every task with every task's hand-to-gripper offset, and their average
        offsets = {t: results[t].grasps["adapted"] for t in tasks}
        offsets["average"] = mean_pose(SE3.concatenate(list(offsets.values())))
        cross: dict[str, dict[str, bool]] = {}
        for task in tasks:
            geometry, folders, model, where = learnt[task]
            cross[task] = {}
            for source, offset in offsets.items():
                say(f"{task}: grasp of {source}")
                fixed = results[task].grasps["hand"] @ offset  # this task's hand, that offset
                learned = learn(folders, model, spec, grasp=fixed)
                trials = _run(learned, geometry, where[:1], spec)
                cross[task][source] = trials[0].success
    return {
        "tasks": list(tasks),
        "adapted": {t: results[t].record("adapted") for t in tasks},
        "unadapted": {t: results[t].record("unadapted") for t in tasks},
        "cross_grasp": cross,
        "execution_error_mm": {
            t: {
                m: {
                    "mean": float(np.mean([x.error_mean_mm for x in results[t].trials[key]])),
                    "max": float(np.max([x.error_max_mm for x in results[t].trials[key]])),
                }
                for m, key in (("corrected", "adapted"), ("interpolated", "interpolated"))
            }
            for t in tasks
        },
        "trials": {
            t: {m: [dataclasses.asdict(x) for x in v] for m, v in results[t].trials.items()}
            for t in tasks
        },
    }


#: the paper's results (§VI), for the report
PAPER = {
    "adapted": "5 of 5 per task (25 of 25)",
    "unadapted": "0 of 5 per task (0 of 25)",
    "cross_grasp": "no grasp works for every task; each task's own grasp works",
    "execution_error": "under 1 cm with correction; largest with interpolation on the Door",
}


def report_markdown(results: dict[str, Any]) -> str:
    """``REPORT/README.md``: the tables beside the paper's."""
    tasks = results["tasks"]
    lines = [
        "# demo2robot experiments (MuJoCo)",
        "",
        f"Tasks with a physics scene so far: {', '.join(tasks)}. "
        f"Took {results.get('seconds', float('nan')):.0f} s.",
        "",
        "## Success with and without the approach (paper: "
        f"{PAPER['adapted']} with, {PAPER['unadapted']} without)",
        "",
        "| task | with correction + grasp adaption | interpolated hand, no adaption |",
        "| --- | --- | --- |",
    ]
    for t in tasks:
        a, u = results["adapted"][t], results["unadapted"][t]
        share = [f"{r['successes']} / {r['trials']}" for r in (a, u)]
        lines.append(f"| {t} | {share[0]} | {share[1]} |")
    sources = list(next(iter(results["cross_grasp"].values())).keys()) if tasks else []
    lines += [
        "",
        f"## Table I: each task with each task's hand-to-gripper offset (paper: "
        f"{PAPER['cross_grasp']})",
        "",
        "| task | " + " | ".join(sources) + " |",
        "| --- |" + " --- |" * len(sources),
    ]
    for t in tasks:
        row = results["cross_grasp"][t]
        lines.append(f"| {t} | " + " | ".join("yes" if row[s] else "no" for s in sources) + " |")
    lines += [
        "",
        f"## Execution error, mm (paper: {PAPER['execution_error']})",
        "",
        "| task | corrected mean | corrected max | interpolated mean | interpolated max |",
        "| --- | --- | --- | --- | --- |",
    ]
    for t in tasks:
        e = results["execution_error_mm"][t]
        c, i = e["corrected"], e["interpolated"]
        lines.append(
            f"| {t} | {c['mean']:.1f} | {c['max']:.1f} | {i['mean']:.1f} | {i['max']:.1f} |"
        )
    return "\n".join(lines) + "\n"
