"""The ``demo2robot`` command line: a thin layer over the library.

Known bad input ends a command with one line on stderr and exit code 2 (see ``DESIGN.md``).
The commands are click commands; their help reads as :mod:`demo2robot.clihelp` lays it out.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from demo2robot.clihelp import CONTEXT_SETTINGS, Group, argument, command_settings
from demo2robot.errors import InputError

if TYPE_CHECKING:  # each command imports the steps it runs, and nothing else
    from demo2robot.pipeline import CorrectedDemonstration, PipelineOptions

log = logging.getLogger("demo2robot")

F = TypeVar("F", bound=Callable[..., Any])

#: exit code for bad input (DESIGN.md)
EXIT_INPUT = 2

#: a path on the command line, as a :class:`~pathlib.Path`: click only refuses one that exists
#: and cannot be read; whether it must exist, and what it holds, the command checks (exit 2)
PATH = click.Path(path_type=Path)

#: a pose on the command line: seven numbers, X Y Z QX QY QZ QW (:func:`_pose_option`)
POSE = (float,) * 7


def _guard(fn: F) -> F:
    """Turn :class:`InputError` into one line on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            click.echo(f"demo2robot: error: {exc}", err=True)
            raise click.exceptions.Exit(EXIT_INPUT) from None

    return wrapper  # type: ignore[return-value]


#: set by ``--reproducible``: wall-clock durations in output files are written as 0
_REPRODUCIBLE = {"on": False}


def _show_version(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    if value and not ctx.resilient_parsing:
        from importlib.metadata import version

        click.echo(f"demo2robot {version('demo2robot')}")
        ctx.exit()


def _completion(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    """``--install-completion`` and ``--show-completion`` (:mod:`demo2robot.clicompletion`)."""
    if value and not ctx.resilient_parsing:
        from demo2robot import clicompletion

        if param.name == "install_completion":
            clicompletion.install(ctx)
        else:
            clicompletion.show(ctx)
        ctx.exit()


@click.group(
    "demo2robot",
    cls=Group,
    help="Robot learning of manipulation actions from observed human demonstrations.",
    no_args_is_help=True,
    context_settings=CONTEXT_SETTINGS,
)
@click.option(
    "--version",
    is_flag=True,
    is_eager=True,
    expose_value=False,
    callback=_show_version,
    help="Print the version and exit.",
)
@click.option(
    "--verbose",
    "-v",
    count=True,
    show_default=False,
    help="More logging (-v info, -vv debug).",
)
@click.option(
    "--reproducible",
    is_flag=True,
    help="Write the wall-clock durations that grasp.json and results.json carry as 0, "
    "so that the same inputs and options give byte-identical files.",
)
@click.option(
    "--install-completion",
    is_flag=True,
    expose_value=False,
    callback=_completion,
    help="Install completion for the current shell.",
)
@click.option(
    "--show-completion",
    is_flag=True,
    expose_value=False,
    callback=_completion,
    help="Show completion for the current shell, to copy it or customize the installation.",
)
def app(verbose: int, reproducible: bool) -> None:
    """The options before a command's name: how much to log, and ``--reproducible``."""
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", force=True)
    # the one-off build of a set of compiled kernels (10-20 s) is said at any verbosity:
    # a user whose first long correction or grasp search takes that much longer sees why
    logging.getLogger("demo2robot.compiled").setLevel(min(level, logging.INFO))
    _REPRODUCIBLE["on"] = reproducible


def _durations(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with its ``seconds`` and ``timings`` zeroed under ``--reproducible``."""
    from demo2robot.io.outputs import zero_durations

    return zero_durations(record) if _REPRODUCIBLE["on"] else record


def _output(help: str, **attrs: Any) -> Callable[[F], F]:
    """The ``--output``/``-o`` option (the parameter ``out``) of a command."""
    return click.option("--output", "-o", "out", type=PATH, help=help, **attrs)


def _reading_options(fn: F) -> F:
    """``--format``, ``--times``, ``--rate`` and ``--strict-stamps``: how a command reads its
    trajectory files (:func:`_reading`)."""
    options = (
        click.option(
            "--format",
            "fmt",
            help="Read the trajectory files as this format: tum, csv, euroc, rostopic or kitti "
            "(default: found from each file's header).",
        ),
        click.option(
            "--times",
            type=PATH,
            help="For KITTI poses: their times.txt, one stamp in seconds a line.",
        ),
        click.option("--rate", type=float, help="For KITTI poses: Hz, the k-th pose at k / rate."),
        click.option(
            "--strict-stamps",
            is_flag=True,
            help="Refuse a repeated timestamp (exit 2) instead of dropping the later pose with a "
            "warning.",
        ),
    )
    for option in reversed(options):  # the first one given is the first one shown
        fn = option(fn)
    return fn


def _reading(fmt: str | None, times: Path | None, rate: float | None, strict: bool) -> Any:
    """How the command reads its trajectory files (:class:`demo2robot.io.Reading`)."""
    from demo2robot.io import Reading

    return Reading(fmt, times, rate, strict)


def _options(
    delta_p: float,
    hand_sigma: tuple[float, float],
    object_sigma: tuple[float, float],
    kernel: str = "huber",
) -> PipelineOptions:
    from demo2robot.pipeline import correction_options

    return correction_options(delta_p, hand_sigma, object_sigma, kernel)


def _report(demo: CorrectedDemonstration, out: Path) -> None:
    s = demo.result.summary
    n_seg = len(demo.result.segments)
    found = demo.outliers()
    outliers = (
        f"{found['hand']} hand and {found['object']} object outliers not used; "
        if demo.result.kernel != "none"
        else ""
    )
    click.echo(
        f"{len(demo.hand)} stamps, {n_seg} manipulation segment{'s' * (n_seg != 1)}; "
        f"{outliers}LM ({demo.result.kernel}) {s.iterations} iterations, cost "
        f"{s.initial_cost:.6g} -> {s.final_cost:.6g} ({s.seconds * 1e3:.0f} ms); wrote {out}"
    )


@app.command("info", **command_settings("info"))
@argument(
    "files",
    nargs=-1,
    required=True,
    type=PATH,
    metavar="FILE",
    help="Trajectory files or ROS bags.",
)
@click.option(
    "--json", "json_lines", is_flag=True, help="JSON Lines: one object per file, per line."
)
@_reading_options
@_guard
def info_cmd(
    files: tuple[Path, ...],
    json_lines: bool,
    fmt: str | None,
    times: Path | None,
    rate: float | None,
    strict_stamps: bool,
) -> None:
    """Show what trajectory files and bags hold: format, poses, span, rate, gaps, duplicates.

    For each FILE: the format found, the number of poses, the first and last stamp, the
    duration and the median rate, the gaps longer than three periods and the repeated stamps
    dropped; for a bag, its sources as import --list shows them, each with its poses. Every
    file is read before anything is printed.
    """
    from demo2robot.io.info import describe, format_info

    records = [
        describe(f, format=fmt, times=times, rate=rate, strict_stamps=strict_stamps) for f in files
    ]
    for record in records:
        click.echo(json.dumps(record) if json_lines else format_info(record))


@app.command("correct", **command_settings("correct"))
@argument("hand", type=PATH, help="Raw hand trajectory (TUM, CSV, EuRoC, rostopic CSV or KITTI).")
@argument("obj", type=PATH, metavar="OBJECT", help="Raw object trajectory.")
@_output("Output folder.", required=True)
@click.option(
    "--delta-p",
    type=float,
    default=0.002,
    help="Segmentation threshold on v_hand.v_object (m²/s²).",
)
@click.option(
    "--hand-sigma",
    type=(float, float),
    default=(0.005, 3.0),
    help="Hand tracker accuracy: metres and degrees.",
)
@click.option(
    "--object-sigma",
    type=(float, float),
    default=(0.002, 1.5),
    help="Object tracker accuracy: metres and degrees.",
)
@click.option(
    "--kernel",
    default="huber",
    help="Robust kernel on the observations: huber, cauchy, or none (the paper's plain "
    "least squares, no outlier screening).",
)
@click.option("--figure/--no-figure", default=False, help="Also write correction.png.")
@_reading_options
@_guard
def correct_cmd(
    hand: Path,
    obj: Path,
    out: Path,
    delta_p: float,
    hand_sigma: tuple[float, float],
    object_sigma: tuple[float, float],
    kernel: str,
    figure: bool,
    fmt: str | None,
    times: Path | None,
    rate: float | None,
    strict_stamps: bool,
) -> None:
    """Time-match, segment and correct a hand/object pair (paper §IV).

    Writes OUT/hand.tum, OUT/object.tum (one timeline), OUT/segments.csv and OUT/grasp.json,
    all or nothing.
    """
    from demo2robot.pipeline import correct_files, write_outputs

    opts = _options(delta_p, hand_sigma, object_sigma, kernel)
    demo = correct_files(hand, obj, opts, _reading(fmt, times, rate, strict_stamps))
    writers = [functools.partial(_write_figure, demo, opts.segment.delta_p, None)] if figure else []
    _report(demo, write_outputs(demo, out, writers))


def _write_figure(
    demo: CorrectedDemonstration, delta_p: float, truth: tuple[Any, Any] | None, folder: Path
) -> None:
    from demo2robot.plots import correction_figure

    fig = correction_figure(
        demo.hand,
        demo.obj,
        demo.result.hand,
        demo.result.obj,
        demo.segmentation,
        delta_p,
        *(truth or (None, None)),
    )
    fig.savefig(folder / "correction.png", dpi=120)


@app.command("demo", **command_settings("demo"))
@_output("Output folder.", default=Path("demo2robot-out"))
@click.option(
    "--folder",
    type=PATH,
    help="A demonstration folder (hand.tum, object.tum); default: bundled.",
)
@_reading_options
@_guard
def demo_cmd(
    out: Path,
    folder: Path | None,
    fmt: str | None,
    times: Path | None,
    rate: float | None,
    strict_stamps: bool,
) -> None:
    """Run the whole chain on the bundled door example, or correct a demonstration folder.

    Writes the outputs of `correct` and correction.png; with ground truth beside the input
    (truth_hand.tum, truth_object.tum, as `simulate` writes them) it also reports the errors.
    On the bundled example it goes on: two more demonstrations of the same door are simulated,
    all three learnt (model.json, learn.png; demonstrations/ and door.stl to rerun `learn`),
    and the model generated for the door moved and turned (generated/), compared with the
    door's true arc.
    """
    from demo2robot.evaluation import compare_to_truth, read_truth
    from demo2robot.example import ExampleRun, example_folder, learn_example
    from demo2robot.pipeline import correct_files, write_outputs
    from demo2robot.segment import SegmentOptions

    src = folder or example_folder()
    reading = _reading(fmt, times, rate, strict_stamps)
    demo = correct_files(src / "hand.tum", src / "object.tum", reading=reading)
    truth = read_truth(src)
    delta_p = SegmentOptions().delta_p
    truth_pair = (truth.hand, truth.obj) if truth is not None else None
    writers: list[Callable[[Path], None]] = [
        functools.partial(_write_figure, demo, delta_p, truth_pair)
    ]
    runs: list[ExampleRun] = []
    if folder is None:

        def chain(tmp: Path) -> None:
            from demo2robot.grasp import load_object
            from demo2robot.plots import learn_figure

            runs.append(learn_example(tmp))
            points = load_object(tmp / "door.stl").points
            fig = learn_figure(points, runs[0].learned, "door: 3 demonstrations")
            fig.savefig(tmp / "learn.png", dpi=120)

        writers.append(chain)
    _report(demo, write_outputs(demo, out, writers))
    if truth is not None:
        click.echo(compare_to_truth(demo, truth).format())
    for run in runs:
        g = run.learned.grasp
        click.echo(
            f"grasp adaption: psi {g.psi:.4f}, in gripper {g.object_in_gripper}, collision free "
            f"{g.collision_free} ({g.seconds:.2f} s); learnt "
            + ", ".join(f"{s.label} {s.duration:.2f} s" for s in run.learned.model.segments)
        )
        click.echo(run.arc.format())


@app.command("simulate", **command_settings("simulate"))
@argument("task", help="door, drawer or box.")
@_output("Demonstration folder to write.", required=True)
@click.option("--seed", type=int, default=0, help="Random seed.")
@click.option("--hand-gap", type=float, help="Occlude the hand this long (s) mid-manipulation.")
@_guard
def simulate_cmd(task: str, out: Path, seed: int, hand_gap: float | None) -> None:
    """Write a simulated demonstration (raw tracker streams and the ground truth)."""
    from demo2robot.io.outputs import atomic_directory
    from demo2robot.sim import TASKS, simulate, write_demonstration

    if task not in TASKS:
        raise InputError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    try:
        demo = simulate(task, seed, hand_gap_in_manipulation=hand_gap)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    with atomic_directory(out) as tmp:
        write_demonstration(demo, tmp)
    click.echo(f"wrote {task} demonstration (seed {seed}) to {out}")


_gripper_option = click.option(
    "--gripper", default="pr2", help="A preset (pr2, panda) or a gripper spec TOML file."
)
_mesh_option = click.option(
    "--mesh", type=PATH, required=True, help="Object mesh in the object's tracked frame."
)
_plot_option = click.option("--plot", type=PATH, help="Also write this figure (PNG).")


@app.command("adapt-grasp", **command_settings("adapt-grasp"))
@argument(
    "folders",
    nargs=-1,
    required=True,
    type=PATH,
    metavar="DIR...",
    help="Outputs of `correct`, one object.",
)
@_mesh_option
@_output("GRASP.json to write.", required=True)
@_gripper_option
@click.option("-w", type=float, default=0.5, help="Grasp quality against closeness (eq. 9).")
@click.option("--beta", type=float, default=10.0, help="Rotation against translation (eq. 5).")
@click.option("--grid-step", type=float, default=0.02, help="Grid spacing, metres.")
@click.option(
    "--candidates",
    type=PATH,
    help="Grasps from a planner (JSON); quality = distance to the closest.",
)
@_plot_option
@_guard
def adapt_grasp_cmd(
    folders: tuple[Path, ...],
    mesh: Path,
    out: Path,
    gripper: str,
    w: float,
    beta: float,
    grid_step: float,
    candidates: Path | None,
    plot: Path | None,
) -> None:
    """Adapt the demonstrated grasp to the robot's gripper (paper §V-A).

    Writes GRASP.json: the grasp T_object_tcp (position, quaternion_xyzw) with psi, d_g, d_d,
    object_in_gripper, collision_free and seconds. Exit 2 if no collision-free grasp holding
    the object lies near the demonstrations.
    """
    from demo2robot.grasp import (
        GraspOptions,
        adapt_grasp,
        load_demonstrated_grasps,
        load_gripper,
        load_object,
    )
    from demo2robot.io.outputs import atomic_files, read_grasps_json, write_grasp_json

    try:
        options = GraspOptions(w=w, beta=beta, grid_step=grid_step)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    spec = load_gripper(gripper)
    model = load_object(mesh)
    demonstrated = load_demonstrated_grasps(folders)
    planned = read_grasps_json(candidates) if candidates is not None else None
    result = adapt_grasp(demonstrated, model, spec, options, planned)
    outputs = [out] if plot is None else [out, plot]
    with atomic_files(*outputs) as tmp:
        write_grasp_json(tmp[0], _durations({**result.record(), "gripper": spec.name}))
        if plot is not None:
            from demo2robot.plots import grasp_figure

            fig = grasp_figure(
                model.points,
                demonstrated,
                result.grasp,
                spec.boxes(),
                result.starts,
                f"{model.name}: psi {result.psi:.4f}, d_g {result.d_g:.4f}, d_d {result.d_d:.4f}",
            )
            fig.savefig(tmp[1], dpi=120, format="png")
    p, q = result.grasp.translation[0], result.grasp.quat_xyzw[0]
    click.echo(
        f"{len(demonstrated)} demonstrated grasps, {result.grid_poses} grid poses; grasp at "
        f"[{p[0]:.4f} {p[1]:.4f} {p[2]:.4f}] q [{q[0]:.3f} {q[1]:.3f} {q[2]:.3f} {q[3]:.3f}], "
        f"psi {result.psi:.4f}, in gripper {result.object_in_gripper}, collision free "
        f"{result.collision_free} ({result.seconds:.2f} s); wrote {out}"
    )


@app.command("sample-grasps", **command_settings("sample-grasps"))
@click.option("--mesh", type=PATH, required=True, help="Object mesh.")
@_output("GRASPS.json to write.", required=True)
@_gripper_option
@click.option("--count", type=int, default=100, help="Grasps wanted.")
@click.option("--seed", type=int, default=0, help="Random seed.")
@_guard
def sample_grasps_cmd(mesh: Path, out: Path, gripper: str, count: int, seed: int) -> None:
    """Sample collision-free antipodal grasps on a mesh (for adapt-grasp --candidates)."""
    from demo2robot.grasp import load_gripper, load_object, sample_antipodal
    from demo2robot.io.outputs import atomic_files, grasp_record, write_grasp_json

    if count < 1:
        raise InputError(f"--count must be at least 1, got {count}")
    spec = load_gripper(gripper)
    model = load_object(mesh)
    grasps = sample_antipodal(model, spec, count=count, seed=seed)
    if len(grasps) == 0:
        raise InputError(f"no antipodal grasp fits the gripper ({spec.name})", mesh)
    with atomic_files(out) as tmp:
        records = [grasp_record(grasps[i]) for i in range(len(grasps))]
        write_grasp_json(tmp[0], {"gripper": spec.name, "grasps": records})
    click.echo(f"{len(grasps)} grasps; wrote {out}")


@app.command("learn", **command_settings("learn"))
@argument(
    "demos",
    nargs=-1,
    required=True,
    type=PATH,
    metavar="DEMO...",
    help="Raw demonstration folders.",
)
@_mesh_option
@_output("Model file to write (JSON).", required=True)
@_gripper_option
@_plot_option
@_guard
def learn_cmd(
    demos: tuple[Path, ...], mesh: Path, out: Path, gripper: str, plot: Path | None
) -> None:
    """Learn a motion model from raw demonstrations (correct, adapt the grasp, retarget, fit).

    Each DEMO folder holds hand.tum and object.tum; all show the same task with the same
    object. Writes MODEL (JSON), all or nothing.
    """
    from rich.progress import Progress

    from demo2robot.grasp import load_gripper, load_object
    from demo2robot.io.outputs import atomic_files
    from demo2robot.motion import write_model
    from demo2robot.pipeline import demonstration_folders, learn

    demonstration_folders(demos)  # every input checked before the progress bar starts
    spec = load_gripper(gripper)
    model = load_object(mesh)
    with Progress(transient=True) as bar:
        task = bar.add_task("correcting demonstrations", total=len(demos))
        learned = learn(
            demos, model, spec, progress=lambda i, folder: bar.update(task, completed=i + 1)
        )
    outputs = [out] if plot is None else [out, plot]
    with atomic_files(*outputs) as tmp:
        write_model(tmp[0], learned.model)
        if plot is not None:
            from demo2robot.plots import learn_figure

            fig = learn_figure(model.points, learned, f"{model.name}: {len(demos)} demonstrations")
            fig.savefig(tmp[1], dpi=120, format="png")
    segments = learned.model.segments
    seg = ", ".join(f"{s.label} {s.duration:.2f} s ({len(s.priors)} Gaussians)" for s in segments)
    took = ", ".join(f"{k} {v:.2f} s" for k, v in learned.seconds.items())
    click.echo(f"{len(demos)} demonstrations; segments {seg}; {took}; wrote {out}")


@app.command("generate", **command_settings("generate"))
@argument("model_path", type=PATH, metavar="MODEL", help="A model from `learn`.")
@click.option(
    "--object-pose",
    type=POSE,
    required=True,
    help="The object's pose before manipulation: X Y Z QX QY QZ QW.",
)
@_output("Output folder.", required=True)
@click.option("--rate", type=float, default=30.0, help="Poses per second.")
@click.option("--robot", help="Also joint trajectories for an arm: panda, or an MJCF or URDF file.")
@click.option(
    "--flange",
    help="The robot file's frame the gripper is mounted on (body, site, link).",
)
@click.option(
    "--base-pose",
    type=POSE,
    help="The arm's base in the world: X Y Z QX QY QZ QW (default: origin).",
)
@click.option(
    "--velocity-limit",
    type=float,
    help="rad/s for every joint of an MJCF arm (it has none of its own).",
)
@_guard
def generate_cmd(
    model_path: Path,
    object_pose: tuple[float, float, float, float, float, float, float],
    out: Path,
    rate: float,
    robot: str | None,
    flange: str | None,
    base_pose: tuple[float, float, float, float, float, float, float] | None,
    velocity_limit: float | None,
) -> None:
    """Generate the robot's TCP trajectory for an object standing at OBJECT_POSE.

    Writes OUT/tcp.tum (TCP poses in the world frame) and OUT/segments.csv
    (timestamp,segment,gripper with open/closed). With --robot also OUT/joints.csv (one
    column per joint, radians, and the gripper) and OUT/robot.json, the trajectory slowed
    where a joint would exceed its velocity limit; a pose out of the arm's reach exits 2.
    """
    from demo2robot.io.outputs import atomic_directory, write_robot_trajectory
    from demo2robot.motion import load_model

    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"--rate must be positive, got {rate}")
    if robot is None and (flange, base_pose, velocity_limit) != (None, None, None):
        raise InputError("--flange, --base-pose and --velocity-limit need --robot")
    model = load_model(model_path)
    traj = model.generate(_pose_option(object_pose, "--object-pose"), rate)
    record, joints = None, None
    if robot is not None:
        record, joints = _joint_trajectory(model, traj, robot, flange, base_pose, velocity_limit)
    stamps = traj.timestamps if joints is None else joints.timestamps
    with atomic_directory(out) as tmp:
        write_robot_trajectory(tmp, stamps, traj.tcp, traj.labels, traj.gripper_closed)
        if record is not None and joints is not None:
            from demo2robot.io.outputs import write_grasp_json, write_joints_csv

            names = record["joints"]
            write_joints_csv(tmp / "joints.csv", stamps, names, joints.joints, traj.gripper_closed)
            write_grasp_json(tmp / "robot.json", record)
    slowed = ""
    if joints is not None and joints.slowdown > 1.0:
        slowed = f", slowed {joints.slowdown:.3g}x for the joints"
    click.echo(f"{len(traj)} poses over {stamps[-1] - stamps[0]:.2f} s{slowed}; wrote {out}")


def _pose_option(values: tuple[float, ...], name: str) -> Any:
    """A pose option (X Y Z QX QY QZ QW) as an SE3, or exit 2."""
    import numpy as np

    from demo2robot.se3 import SE3

    v = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(v)) or np.linalg.norm(v[3:]) < 1e-9:
        raise InputError(f"{name} needs a finite position and a non-zero quaternion")
    return SE3.from_pos_quat(v[:3], v[3:] / np.linalg.norm(v[3:]))


def _joint_trajectory(
    model: Any,
    traj: Any,
    robot: str,
    flange: str | None,
    base_pose: tuple[float, ...] | None,
    velocity_limit: float | None,
) -> tuple[dict[str, Any], Any]:
    """A generated trajectory on an arm: the robot.json record and the arm's
    :class:`~demo2robot.arm.JointTrajectory`."""
    from demo2robot.arm import joint_trajectory, load_robot
    from demo2robot.grasp.gripper import parse_gripper
    from demo2robot.io.outputs import robot_record

    if velocity_limit is not None and not (math.isfinite(velocity_limit) and velocity_limit > 0):
        raise InputError(f"--velocity-limit must be positive, got {velocity_limit}")
    spec = parse_gripper(model.gripper, "the model's gripper")
    arm = load_robot(
        robot if robot == "panda" else Path(robot),
        flange=flange,
        gripper=spec,
        base_pose=None if base_pose is None else _pose_option(base_pose, "--base-pose"),
        velocity_limits=velocity_limit,
    )
    joints = joint_trajectory(arm, traj.timestamps, traj.tcp)
    record = robot_record(
        "panda" if robot == "panda" else Path(robot).stem,
        arm.base_pose,
        arm.joint_names,
        arm.position_limits,
        arm.velocity_limits,
        arm.tcp_in_flange,
        spec.record(),
        robot,
    )
    return record, joints


@app.command("demonstrate", **command_settings("demonstrate"))
@click.option("--task", required=True, help="cereal, bowl, door, drawer or slide.")
@_output("Folder of demonstrations.", required=True)
@click.option("-n", "count", type=int, default=5, help="How many demonstrations.")
@click.option("--seed", type=int, default=0, help="Random seed of the first; the rest follow.")
@click.option(
    "--hand-gap",
    type=float,
    default=1.0,
    help="Seconds of each manipulation the hand is occluded (0: none).",
)
@_guard
def demonstrate_cmd(task: str, out: Path, count: int, seed: int, hand_gap: float) -> None:
    """Write N simulated demonstrations of one object, with its mesh: the data the
    experiments learn from.

    The object is the first seed's; each demonstration is a folder of raw tracker files with
    the truth beside them."""
    from demo2robot.io.outputs import atomic_directory
    from demo2robot.sim import TASKS, simulate, write_demonstrations
    from demo2robot.sim.knowledge import given_mesh

    if task not in TASKS:
        raise InputError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    if count < 1:
        raise InputError(f"-n must be at least 1, got {count}")
    if not hand_gap >= 0:
        raise InputError(f"--hand-gap must be at least 0, got {hand_gap}")
    seeds = range(seed, seed + count)
    geometry = simulate(task, seed).geometry
    for k in seeds:  # every demonstration must have room for the gap, checked before writing
        try:
            simulate(task, k, geometry=geometry, hand_gap_in_manipulation=hand_gap or None)
        except ValueError as exc:
            raise InputError(f"--hand-gap {hand_gap:g} s does not fit seed {k}: {exc}") from None
    with atomic_directory(out) as tmp:
        write_demonstrations(task, tmp, seeds, hand_gap=hand_gap or None)
        given_mesh(geometry).export(tmp / f"{task}.stl")
    click.echo(f"wrote {count} {task} demonstrations of one object and {task}.stl to {out}")


@app.command("import", **command_settings("import"))
@argument(
    "bag",
    type=PATH,
    help="A ROS 1 .bag, a ROS 2 bag folder (SQLite or MCAP), or a bare .mcap file.",
)
@click.option("--hand", help="Hand source: a pose topic or tf:PARENT:CHILD.")
@click.option("--object", "obj", help="Object source: a pose topic or tf:PARENT:CHILD.")
@click.option("--frame", help="Common frame (default: the frame of both sources).")
@_output("Demonstration folder to write.")
@click.option(
    "--list", "list_sources", is_flag=True, help="Print the bag's pose topics and tf frames."
)
@_guard
def import_cmd(
    bag: Path,
    hand: str | None,
    obj: str | None,
    frame: str | None,
    out: Path | None,
    list_sources: bool,
) -> None:
    """Read a recorded demonstration from a ROS bag into a demonstration folder.

    Writes hand.tum and object.tum, stamped with the messages' header stamps, in one frame.
    No ROS needed.
    """
    from demo2robot.io.outputs import atomic_directory
    from demo2robot.io.rosbag import import_bag, list_bag
    from demo2robot.io.tum import write_tum

    if list_sources:
        contents = list_bag(bag)
        click.echo("pose topics:" if contents.topics else "pose topics: none")
        for topic, msgtype, count in contents.topics:
            click.echo(f"  {topic}  {msgtype}  {count} messages")
        click.echo("tf frames (use as tf:PARENT:CHILD):" if contents.frames else "tf frames: none")
        for parent, child, count, static in contents.frames:
            kind = "static" if static else f"{count} transforms"
            click.echo(f"  {parent} -> {child}  ({kind})")
        return
    if hand is None or obj is None or out is None:
        raise InputError("give --hand, --object and -o (or --list to see the sources)", bag)
    hand_traj, obj_traj, used = import_bag(bag, hand, obj, frame)
    with atomic_directory(out) as tmp:
        write_tum(tmp / "hand.tum", hand_traj, f"hand from {hand} in frame {used}")
        write_tum(tmp / "object.tum", obj_traj, f"object from {obj} in frame {used}")
    click.echo(
        f"{len(hand_traj)} hand and {len(obj_traj)} object poses in frame {used!r}; wrote {out}"
    )


@app.command("import-dataset", **command_settings("import-dataset"))
@argument("fmt", metavar="FORMAT", help="hot3d, dexycb, ho3d or arctic.")
@argument("path", type=PATH, help="Your copy of the dataset (or one sequence).")
@_output("ROOT to write into (or add to), for batch.", required=True)
@click.option(
    "--camera",
    help="The camera whose extrinsics give the world frame (default: the first).",
)
@click.option(
    "--mano-model",
    type=PATH,
    help="Your MANO model file (MANO_RIGHT.pkl) or its folder: needed where a sequence "
    "gives MANO parameters and no 3D wrist joint.",
)
@_guard
def import_dataset_cmd(
    fmt: str, path: Path, out: Path, camera: str | None, mano_model: Path | None
) -> None:
    """Read your copy of a public hand-object dataset into demonstration folders for batch.

    Writes ROOT/OBJECT/SEQ_HAND (hand.tum, object.tum, source.json) and the object's mesh
    ROOT/OBJECT/object.*, all in one world frame; frames the dataset marks invalid are gaps.
    Nothing is downloaded."""
    from demo2robot.datasets import ImportOptions, import_dataset

    options = ImportOptions(camera=camera, mano_model=mano_model)
    written = import_dataset(fmt, path, out, options)
    tasks = sorted({seq.object_name for seq, _ in written})
    click.echo(
        f"{len(written)} demonstrations of {len(tasks)} objects ({', '.join(tasks)}); wrote {out}"
    )


@app.command("batch", **command_settings("batch"))
@argument(
    "root",
    type=PATH,
    help="One folder per task: demonstration folders, the mesh object.*, task.toml.",
)
@_output("Output folder.", required=True)
@click.option(
    "--scheduler",
    help="A Dask scheduler's address (tcp://HOST:8786) to run the work on.",
)
@click.option("--workers", type=int, help="Local processes (default: one per usable CPU).")
@click.option(
    "--lerobot",
    type=PATH,
    help="Also write the robot trajectories as a LeRobot dataset (v3.0) here.",
)
@click.option("--fps", type=int, default=30, help="The LeRobot dataset's frame rate.")
@_guard
def batch_cmd(
    root: Path,
    out: Path,
    scheduler: str | None,
    workers: int | None,
    lerobot: Path | None,
    fps: int,
) -> None:
    """Learn many tasks at once, on all local cores or a Dask cluster.

    Corrects every demonstration of every task, adapts each task's grasp, retargets each
    demonstration and fits each task's model.

    Writes OUT/TASK/DEMO/ (the outputs of correct, and robot/ with the robot trajectory),
    OUT/TASK/grasp.json, OUT/TASK/model.json and OUT/manifest.json. A bad demonstration
    fails alone (one line on stderr, its status in the manifest; exit code 1); a rerun skips
    what is done with the same inputs and options.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from demo2robot.batch import BatchOptions, find_tasks, run_batch

    if workers is not None and workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    if fps < 1:
        raise InputError(f"--fps must be positive, got {fps}")
    if lerobot is not None:
        from demo2robot.io.lerobot import require_pyarrow

        require_pyarrow()
    tasks = find_tasks(root)  # every task.toml checked before the bar starts
    total = sum(len(t.demonstrations) + 1 for t in tasks)
    options = BatchOptions(workers=workers, scheduler=scheduler, reproducible=_REPRODUCIBLE["on"])
    columns = (*Progress.get_default_columns()[:1], BarColumn(), MofNCompleteColumn())
    console = Console(stderr=True)
    with Progress(*columns, TimeElapsedColumn(), console=console, transient=True) as bar:
        job = bar.add_task("demonstrations", total=total)

        def show(what: str, done: int, _total: int, error: str | None) -> None:
            bar.update(job, completed=done, description=what)
            if error is not None:
                line = f"demo2robot: {what} failed: {error}"
                bar.console.print(line, markup=False, highlight=False, soft_wrap=True)

        result = run_batch(root, out, options, show)
    demos = result.manifest["demonstrations"]
    ok = sum(d["status"] == "ok" for d in demos)
    line = f"{ok} of {len(demos)} demonstrations done, {len(tasks)} tasks; wrote {out}"
    if lerobot is not None:
        from demo2robot.batch import lerobot_episodes
        from demo2robot.io.lerobot import write_lerobot

        episodes = lerobot_episodes(out, tasks, result.manifest)
        if episodes:
            summary = write_lerobot(lerobot, episodes, fps=fps)
            line += f" and {lerobot} ({summary.episodes} episodes, {summary.frames} frames)"
        else:
            line += f"; no demonstration to write into {lerobot}"
    click.echo(line)
    if not result.ok:
        raise click.exceptions.Exit(1)


@app.command("export", **command_settings("export"))
@argument(
    "generated",
    type=PATH,
    help="Output folder of demo2robot generate (tcp.tum, segments.csv).",
)
@click.option(
    "--to",
    type=PATH,
    required=True,
    help="Bag to write: NAME.bag for ROS 1, else a ROS 2 bag folder.",
)
@click.option("--storage", default="sqlite3", help="ROS 2 storage: sqlite3 or mcap.")
@click.option("--frame", default="world", help="frame_id of the poses.")
@click.option(
    "--start",
    type=float,
    default=0.0,
    help="Time (s) of the trajectory's first pose in the bag.",
)
@_guard
def export_cmd(generated: Path, to: Path, storage: str, frame: str, start: float) -> None:
    """Write a generated robot trajectory as a ROS bag.

    Topics: /demo2robot/path (nav_msgs/Path), /demo2robot/tcp (geometry_msgs/PoseStamped,
    one per pose, to replay) and /demo2robot/gripper (std_msgs/String, open or closed, at
    every change); with a joints.csv (generate --robot) also /demo2robot/joint_trajectory
    (trajectory_msgs/JointTrajectory)."""
    import os
    import tempfile

    import numpy as np

    from demo2robot.io.outputs import read_joints_csv, read_robot_trajectory
    from demo2robot.io.rosbag import write_trajectory_bag

    if storage not in ("sqlite3", "mcap"):
        raise InputError(f"--storage must be sqlite3 or mcap, got {storage!r}")
    if not (math.isfinite(start) and start >= 0):
        raise InputError(f"--start must be a time of at least 0 s, got {start}")
    if to.exists():
        raise InputError("exists already; a bag is never overwritten", to)
    tcp, _, closed = read_robot_trajectory(generated)
    joints = None
    if (generated / "joints.csv").is_file():
        stamps, names, positions, _ = read_joints_csv(generated / "joints.csv")
        if len(stamps) != len(tcp) or np.abs(stamps - tcp.timestamps).max() > 1e-6:
            raise InputError("not on the timeline of tcp.tum", generated / "joints.csv")
        joints = (names, positions)
    parent = to.parent if str(to.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".{to.name}.", dir=parent) as tmp:
            staged = Path(tmp) / to.name
            times = tcp.timestamps - tcp.timestamps[0] + start
            write_trajectory_bag(staged, times, tcp.poses, closed, frame, storage, joints)
            if to.exists():  # made by someone else meanwhile
                raise InputError("exists already; a bag is never overwritten", to)
            os.replace(staged, to)
    except OSError as exc:
        raise InputError(f"cannot write the bag: {exc.strerror or exc}", to) from None
    commands = int(np.count_nonzero(np.diff(closed.astype(int)))) + 1
    click.echo(f"{len(tcp)} poses, {commands} gripper commands; wrote {to}")


@app.command("view", **command_settings("view"))
@argument(
    "path",
    type=PATH,
    help="A demonstration folder, an output of correct or generate, or a grasp.json "
    "of adapt-grasp.",
)
@_output("VIEW.html to write.", required=True)
@click.option(
    "--mesh",
    type=PATH,
    help="The object's mesh in its tracked frame (needed for a grasp).",
)
@click.option(
    "--gripper",
    help="A preset (pr2, panda) or a gripper spec TOML file (default: the one "
    "robot.json or grasp.json names, else pr2).",
)
@click.option(
    "--demos",
    type=PATH,
    multiple=True,
    help="For a grasp: an output of correct it was adapted from (repeat).",
)
@_guard
def view_cmd(
    path: Path, out: Path, mesh: Path | None, gripper: str | None, demos: tuple[Path, ...]
) -> None:
    """Write an interactive 3D view of PATH: one HTML file that opens offline in any browser.

    A time bar plays the motion. What it shows depends on PATH: a
    demonstration (hand, object, segments, samples, grasp; --mesh moves the object's mesh
    along), a generated motion (the TCP path, the gripper opening and closing), or an
    adapted grasp with --mesh and --demos (the object, the demonstrated hand poses, the
    gripper at the grasp). A generate output with joints.csv also shows the arm
    (robot.json's model). Long motions are subsampled to at most 30 steps per second."""
    import os
    import time

    from demo2robot.io.outputs import atomic_files
    from demo2robot.view import view_path

    start = time.perf_counter()
    html = view_path(path, mesh=mesh, gripper=gripper, demos=demos or ())
    data = html.encode("utf-8")
    umask = os.umask(0)
    os.umask(umask)
    with atomic_files(out) as tmp:
        try:
            tmp[0].write_bytes(data)
            os.chmod(tmp[0], 0o666 & ~umask)  # a page to share, not the temporary file's 0600
        except OSError as exc:
            raise InputError(f"cannot write the view: {exc.strerror or exc}", out) from None
    seconds = time.perf_counter() - start
    click.echo(f"wrote {out} ({len(data) / 1e6:.2f} MB) in {seconds:.2f} s")


@app.command("experiment", **command_settings("experiment"))
@_output("Report folder.", default=Path("report"))
@click.option(
    "--quick/--no-quick",
    default=False,
    help="Bowl and slide only, two demonstrations, one execution.",
)
@click.option("--tasks", help="Comma-separated tasks (default: all five).")
@click.option("--seed", type=int, default=0, help="Random seed.")
@click.option(
    "--snapshots/--no-snapshots",
    default=True,
    help="Render pictures of the executions (needs EGL).",
)
@click.option(
    "--restart/--no-restart", default=False, help="Discard the progress of an interrupted run."
)
@click.option(
    "--gaps/--no-gaps",
    default=True,
    help="The sim-to-real gaps between the world and what the robot is given "
    "(marker mount, mesh error, tracker bias, slip, physics spread).",
)
@click.option(
    "--tcp-baseline/--no-tcp-baseline",
    default=False,
    help="Also the baseline with the TCP, not the flange, at the hand.",
)
@_guard
def experiment_cmd(
    out: Path,
    quick: bool,
    tasks: str | None,
    seed: int,
    snapshots: bool,
    restart: bool,
    gaps: bool,
    tcp_baseline: bool,
) -> None:
    """Re-run the paper's experiments in MuJoCo physics on the 7-DoF panda: success with and
    without the approach, Table I, Fig. 7.

    Writes REPORT/results.json, REPORT/README.md, the figures (PNG) and a 3D view per task
    (view_TASK.html: a demonstration, an execution of the approach and one of the baseline,
    side by side; opens offline in any browser), all or nothing; an
    existing REPORT folder is replaced. Finished parts are kept in a folder beside REPORT
    (.REPORT.progress) until the report is complete, so that an interrupted run, started
    again with the same options, resumes.
    """
    import shutil

    from demo2robot.sim.gl import use_offscreen_gl

    use_offscreen_gl()  # before anything imports mujoco
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from demo2robot.experiments import (
        ExperimentOptions,
        error_curves_figure,
        report_markdown,
        run_experiments,
        total_executions,
        view_name,
    )
    from demo2robot.io.outputs import atomic_directory, output_directory
    from demo2robot.sim.render import rendering_available
    from demo2robot.sim.sim_to_real import SimToReal

    chosen = tuple(t.strip() for t in tasks.split(",")) if tasks else None
    base = (
        ExperimentOptions(tasks=("bowl", "slide"), demonstrations=2, executions=1)
        if quick
        else ExperimentOptions()
    )
    try:
        options = dataclasses.replace(
            base,
            seed=seed,
            tasks=chosen or base.tasks,
            gaps=base.gaps if gaps else SimToReal.none(),
            tcp_baseline=tcp_baseline,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from None
    out = output_directory(out)  # a bad -o now, not after the work
    note = ""
    if snapshots:
        can, why = rendering_available()
        if not can:
            note = f"Snapshots of the executions (Fig. 5) were skipped: {why}."
        options = dataclasses.replace(options, snapshots=can)
    work = out.parent / f".{out.name}.progress"
    try:
        if restart and work.exists():
            shutil.rmtree(work)
        columns = (*Progress.get_default_columns()[:1], BarColumn(), MofNCompleteColumn())
        with Progress(*columns, TimeElapsedColumn(), transient=True) as bar:
            job = bar.add_task("experiments", total=total_executions(options))

            def show(what: str, done: int) -> None:
                if what:
                    bar.update(job, description=what)
                bar.update(job, completed=done)

            results = run_experiments(options, progress=show, work=work)
        with atomic_directory(out) as tmp:
            if results["execution_error_mm"]:
                error_curves_figure(results).savefig(work / "fig7.png", dpi=110)
            figures = sorted(p.name for p in work.glob("fig*.png"))
            views = [view_name(t) for t in options.tasks if (work / view_name(t)).exists()]
            for name in figures + views:
                shutil.copy2(work / name, tmp / name)
            (tmp / "results.json").write_text(json.dumps(_durations(results), indent=1) + "\n")
            readme = report_markdown(_durations(results), figures, note, views)
            (tmp / "README.md").write_text(readme)
        shutil.rmtree(work)
    except OSError as exc:
        raise InputError(f"cannot write the report: {exc.strerror or exc}", out) from None
    click.echo(report_markdown(results, (), note))
    click.echo(f"wrote {out}")


def main() -> None:
    """Console entry point."""
    app.main(prog_name="demo2robot")


if __name__ == "__main__":  # pragma: no cover
    main()
