"""Many demonstrations of many tasks at once (``demo2robot batch ROOT -o OUT``), on local
processes or a Dask cluster.

``ROOT`` holds one folder per task: its demonstration folders (``hand.tum``, ``object.tum``),
the object's mesh ``object.*`` and optionally a ``task.toml``::

    gripper = "pr2"            # a preset or a spec file (relative to the task's folder)
    [options]                  # the command line's options of correct and learn
    delta-p = 0.002
    hand-sigma = [0.005, 3.0]
    object-sigma = [0.002, 1.5]
    kernel = "huber"

The work comes in two kinds of unit, each a plain function of plain data so that a process
pool or a Dask worker runs it alike: :func:`correct_unit`, one demonstration's correction
(the files of ``demo2robot correct``), and :func:`task_unit`, a task's grasp adaption over its
corrected demonstrations (``demo2robot adapt-grasp``'s ``grasp.json``), each demonstration's
robot trajectory (eq. 11) and the task's motion model. A task's unit starts once its
corrections are done; the tasks overlap.

``OUT`` gets::

    OUT/TASK/DEMO/              the outputs of demo2robot correct, byte for byte
    OUT/TASK/DEMO/robot/        tcp.tum and segments.csv (T_world_tcp, the gripper)
    OUT/TASK/grasp.json         the adapted grasp, as adapt-grasp writes it
    OUT/TASK/model.json         the task's motion model, as learn writes it
    OUT/manifest.json           every demonstration's and task's status
    OUT/.batch/                 what each finished unit was made of, for resuming

A unit's outputs are put in place whole, then its record under ``OUT/.batch``: a run killed
midway loses no finished unit, and a rerun skips every unit whose inputs (the files' bytes)
and options are those it was made of.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import multiprocessing
import tomllib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from demo2robot.errors import InputError
from demo2robot.io.outputs import atomic_files, zero_durations
from demo2robot.threads import limited, usable_cpus

if TYPE_CHECKING:
    from demo2robot.motion import SegmentModel, SegmentSamples
    from demo2robot.pipeline import PipelineOptions

#: the file a task's folder may hold
TASK_FILE = "task.toml"
#: the mesh suffixes an ``object.*`` may have
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb")
#: the options ``[options]`` of a task.toml may set (the command line's names)
OPTION_NAMES = ("delta-p", "hand-sigma", "object-sigma", "kernel", "gripper")
#: the manifest's and the resume records' format
MANIFEST_VERSION = 1
#: the folder of a demonstration's robot trajectory
ROBOT_FOLDER = "robot"


@dataclass(frozen=True)
class TaskSettings:
    """A task's options, from its ``task.toml`` (the defaults without one).

    Attributes
    ----------
    gripper : str
        A preset name or a spec file's path.
    delta_p, hand_sigma, object_sigma, kernel
        ``demo2robot correct``'s options of the same names.
    """

    gripper: str = "pr2"
    delta_p: float = 0.002
    hand_sigma: tuple[float, float] = (0.005, 3.0)
    object_sigma: tuple[float, float] = (0.002, 1.5)
    kernel: str = "huber"

    def pipeline(self, threads: int | None = None) -> PipelineOptions:
        """The correction's options (``threads``: the solver's threads; the answer is the
        same for any).

        Raises
        ------
        InputError
            For a value that is not positive or known, naming the option.
        """
        from demo2robot.pipeline import correction_options

        return correction_options(
            self.delta_p, self.hand_sigma, self.object_sigma, self.kernel, threads, prefix=""
        )

    def record(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self).items()}


@dataclass(frozen=True)
class Demonstration:
    """One demonstration of a batch: ``folder`` holds ``hand.tum`` and ``object.tum``."""

    task: str
    name: str
    folder: Path


@dataclass(frozen=True)
class Task:
    """One task of a batch: its folder, mesh, settings and demonstrations (by name)."""

    name: str
    folder: Path
    mesh: Path | None
    settings: TaskSettings
    demonstrations: tuple[Demonstration, ...]


def _pair(value: Any, key: str, source: Path) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2):
        raise InputError(f"{key} must be two numbers (metres, degrees)", source)
    return value[0], value[1]


def read_task_file(path: Path) -> TaskSettings:
    """A ``task.toml``: ``gripper`` and an ``[options]`` table of :data:`OPTION_NAMES`.

    Raises
    ------
    InputError
        Naming the file: unreadable TOML, an unknown key, a value of the wrong kind.
    """
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not TOML: {exc}", path) from None
    unknown = set(data) - {"gripper", "options"}
    if unknown:
        raise InputError(f"unknown key {sorted(unknown)[0]!r} (gripper, [options])", path)
    options = data.get("options", {})
    if not isinstance(options, dict):
        raise InputError("options must be a table: [options]", path)
    unknown = set(options) - set(OPTION_NAMES)
    if unknown:
        raise InputError(
            f"unknown option {sorted(unknown)[0]!r} (one of {', '.join(OPTION_NAMES)})", path
        )
    if "gripper" in data and "gripper" in options:
        raise InputError("gripper is given twice (top level and [options])", path)
    values: dict[str, Any] = {}
    gripper = data.get("gripper", options.get("gripper", "pr2"))
    if not isinstance(gripper, str) or not gripper:
        raise InputError("gripper must be a preset name or a spec file", path)
    if gripper.endswith(".toml") and not Path(gripper).is_absolute():
        gripper = str(path.parent / gripper)
    values["gripper"] = gripper
    if "delta-p" in options:
        values["delta_p"] = options["delta-p"]
    for key in ("hand-sigma", "object-sigma"):
        if key in options:
            values[key.replace("-", "_")] = _pair(options[key], key, path)
    if "kernel" in options:
        values["kernel"] = options["kernel"]
    settings = TaskSettings(**values)
    try:
        settings.pipeline()
    except InputError as exc:
        raise InputError(exc.message, path) from None
    return settings


def _mesh_of(folder: Path) -> Path | None:
    found = sorted(p for p in folder.glob("object.*") if p.suffix.lower() in MESH_SUFFIXES)
    if len(found) > 1:
        raise InputError(f"more than one object mesh ({', '.join(p.name for p in found)})", folder)
    return found[0] if found else None


def find_tasks(root: str | Path) -> list[Task]:
    """The tasks of a batch root: every folder of ``root`` holding a demonstration folder,
    with its mesh and settings, all checked before any work.

    Raises
    ------
    InputError
        If ``root`` is not a folder or holds no task, or a task.toml is bad.
    """
    from demo2robot.grasp import load_gripper

    given, root = root, Path(root).absolute()  # the workers may start elsewhere
    if not root.is_dir():
        raise InputError("not a folder (expected one folder per task)", given)
    tasks = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        demos = tuple(
            Demonstration(folder.name, d.name, d)
            for d in sorted(folder.iterdir())
            if d.is_dir() and (d / "hand.tum").is_file() and (d / "object.tum").is_file()
        )
        if not demos:
            continue
        toml = folder / TASK_FILE
        settings = read_task_file(toml) if toml.is_file() else TaskSettings()
        load_gripper(settings.gripper)  # a bad gripper is a bad argument
        tasks.append(Task(folder.name, folder, _mesh_of(folder), settings, demos))
    if not tasks:
        raise InputError(
            "no task found: expected folders of demonstration folders (hand.tum, object.tum)",
            given,
        )
    return tasks


# -- the units of work ------------------------------------------------------------------------


def _digest(*parts: bytes | str) -> str:
    h = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("demo2robot")
    except PackageNotFoundError:
        return "unknown"


def _done(path: Path, key: str) -> dict[str, Any] | None:
    """The record of a finished unit with this key, or None."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("key") != key:
        return None
    return record


def _write_record(path: Path, record: dict[str, Any]) -> None:
    with atomic_files(path) as tmp:
        tmp[0].write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")


def _single_threaded(threads: int) -> Iterator[None]:
    """demo2robot's parallel loops (:mod:`demo2robot.threads`) and the BLAS's threads limited
    to ``threads`` while a unit runs."""
    from threadpoolctl import threadpool_limits

    with limited(threads), threadpool_limits(threads):
        yield


_limited = contextmanager(_single_threaded)


def correct_key(demo: Demonstration, settings: TaskSettings) -> str:
    """What a demonstration's correction is made of: its files' bytes and the options."""
    return _digest(
        "correct",
        _version(),
        json.dumps(settings.record(), sort_keys=True),
        (demo.folder / "hand.tum").read_bytes(),
        (demo.folder / "object.tum").read_bytes(),
    )


def correct_unit(
    demo: Demonstration, settings: TaskSettings, out: Path, state: Path, threads: int = 1
) -> dict[str, Any]:
    """Correct one demonstration into ``out`` (``demo2robot correct``'s files) unless done
    with the same key (:func:`correct_key`); its manifest record (``status`` ``ok``, with
    the ``key`` it was made of, or ``failed`` with ``error``, its outputs of an earlier run
    removed). Never raises for a bad demonstration."""
    base = {"task": demo.task, "name": demo.name}
    try:
        key = correct_key(demo, settings)
    except OSError as exc:
        return {**base, "status": "failed", "error": f"{demo.folder}: {exc.strerror or exc}"}
    done = _done(state, key)
    if done is not None and (out / "hand.tum").is_file():
        return {**done["record"], "key": key}
    import shutil
    import time

    from demo2robot.pipeline import correct_files, write_outputs

    t0 = time.perf_counter()
    try:
        with _limited(threads):
            corrected = correct_files(
                demo.folder / "hand.tum", demo.folder / "object.tum", settings.pipeline(threads)
            )
            write_outputs(corrected, out)
    except (InputError, ValueError) as exc:
        # what an earlier run made of other inputs is not this demonstration's any more
        state.unlink(missing_ok=True)
        shutil.rmtree(out, ignore_errors=True)
        return {**base, "status": "failed", "error": str(exc)}
    summary = corrected.result.summary
    record = {
        **base,
        "status": "ok",
        "stamps": len(corrected.hand),
        "manipulations": len(corrected.result.segments),
        "outliers": corrected.outliers(),
        "iterations": summary.iterations,
        "seconds": {"correct": time.perf_counter() - t0},
    }
    _write_record(state, {"key": key, "record": record})
    return {**record, "key": key}


def task_key(task: Task, corrected: Sequence[tuple[str, str]]) -> str:
    """What a task's unit is made of: its corrections' keys, mesh and settings."""
    mesh = task.mesh.read_bytes() if task.mesh is not None else b""
    gripper = Path(task.settings.gripper)
    spec = gripper.read_bytes() if gripper.suffix == ".toml" and gripper.is_file() else b""
    return _digest(
        "task",
        _version(),
        json.dumps(task.settings.record(), sort_keys=True),
        json.dumps(sorted(corrected)),
        mesh,
        spec,
    )


@dataclass(frozen=True, eq=False)
class Retargeted:
    """What :func:`retarget_unit` hands on to the fit: the task's manifest record so far
    (``status`` ``ok`` or ``failed``), and for a task to fit, its key, segments' samples and
    what its model holds besides the mixtures; ``done`` when an earlier run made the same."""

    record: dict[str, Any]
    key: str = ""
    samples: tuple[SegmentSamples, ...] = ()
    grasp: Any = None
    gripper: dict[str, Any] = field(default_factory=dict)
    clearance_m: float | None = None
    done: bool = False


def retarget_unit(
    task: Task,
    corrected: Sequence[tuple[str, str]],
    out: Path,
    state: Path,
    threads: int = 1,
    reproducible: bool = False,
) -> Retargeted:
    """A task's grasp adaption over its corrected demonstrations (``corrected``: (name, the
    correction's key) of those that succeeded, under ``out``), written as ``grasp.json``
    (``reproducible``: its wall time 0, as ``demo2robot --reproducible adapt-grasp``
    writes it), each one's robot trajectory, and its segments' samples for the fit; nothing
    if done with the same key (:func:`task_key`). Never raises for bad input."""
    base: dict[str, Any] = {"task": task.name, "demonstrations": [n for n, _ in corrected]}
    if task.mesh is None:
        error = f"{task.folder}: no object mesh (object.*)"
        return Retargeted({**base, "status": "failed", "error": error})
    if not corrected:
        return Retargeted({**base, "status": "failed", "error": "no demonstration was corrected"})
    try:
        key = task_key(task, corrected)
    except OSError as exc:
        error = f"{task.folder}: {exc.strerror or exc}"
        return Retargeted({**base, "status": "failed", "error": error})
    done = _done(state, key)
    if done is not None and (out / "model.json").is_file():
        return Retargeted(dict(done["record"]), key, done=True)
    import time

    from demo2robot.grasp import load_gripper, load_object
    from demo2robot.io.outputs import atomic_directory, write_grasp_json, write_robot_trajectory
    from demo2robot.io.tum import read_corrected
    from demo2robot.motion import segment_samples
    from demo2robot.pipeline import retarget_task

    t0 = time.perf_counter()
    try:
        with _limited(threads):
            spec = load_gripper(task.settings.gripper)
            tracks = [read_corrected(out / name) for name, _ in corrected]
            task_done = retarget_task(tracks, load_object(task.mesh), spec)
            samples = segment_samples(task_done.robot, task_done.object_frames)
        for (name, _), robot in zip(corrected, task_done.robot, strict=True):
            with atomic_directory(out / name / ROBOT_FOLDER) as tmp:
                write_robot_trajectory(
                    tmp, robot.timestamps, robot.tcp, robot.labels, robot.gripper_closed
                )
        grasp = {**task_done.grasp.record(), "gripper": spec.name}
        with atomic_files(out / "grasp.json") as tmp_files:
            write_grasp_json(tmp_files[0], zero_durations(grasp) if reproducible else grasp)
    except (InputError, ValueError) as exc:
        return Retargeted({**base, "status": "failed", "error": str(exc)})
    record = {
        **base,
        "status": "ok",
        "gripper": spec.name,
        "grasp": {k: grasp[k] for k in ("position", "quaternion_xyzw", "psi")},
        "seconds": {**task_done.seconds, "task": time.perf_counter() - t0},
    }
    return Retargeted(
        record,
        key,
        tuple(samples),
        task_done.grasp.grasp,
        spec.record(),
        task_done.grasp.clearance_m,
    )


def fit_unit(samples: SegmentSamples, threads: int = 1) -> SegmentModel:
    """One segment's mixture (:func:`demo2robot.motion.fit_segment`), ``threads`` threads."""
    from demo2robot.motion import fit_segment

    with _limited(threads):
        return fit_segment(samples)


def write_task_model(
    retargeted: Retargeted, segments: Sequence[SegmentModel], out: Path, state: Path
) -> dict[str, Any]:
    """A task's ``model.json`` from its segments' mixtures, then its record under
    ``OUT/.batch`` (the task done); the task's manifest record."""
    from demo2robot.motion import MotionModel, save_model

    model = MotionModel(
        tuple(segments), retargeted.grasp, retargeted.gripper, retargeted.clearance_m
    )
    save_model(out / "model.json", model)
    _write_record(state, {"key": retargeted.key, "record": retargeted.record})
    return retargeted.record


# -- running a batch --------------------------------------------------------------------------


@dataclass(frozen=True)
class BatchOptions:
    """How a batch runs.

    Attributes
    ----------
    workers : int or None
        Local processes (None: one per usable CPU); ignored with ``scheduler``.
    scheduler : str or None
        A Dask distributed scheduler's address (``tcp://host:8786``), or a
        ``distributed.Client`` to use as it is: the same units run on its workers.
    threads : int
        demo2robot's, the BLAS's and the solver's threads in each unit (1: a process or a Dask
        worker's thread per unit keeps the cores busy without oversubscribing them).
    reproducible : bool
        Wall times written as 0 in the manifest.
    """

    workers: int | None = None
    scheduler: Any = None
    threads: int = 1
    reproducible: bool = False


@dataclass
class BatchResult:
    """The manifest and what failed (``task/name: error`` each)."""

    manifest: dict[str, Any]
    failures: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures


@contextmanager
def executor(options: BatchOptions) -> Iterator[concurrent.futures.Executor]:
    """Where the units run: a Dask cluster's executor with a scheduler, else a pool of local
    processes (started fresh, not forked: the parent may hold threads)."""
    if options.scheduler is None:
        workers = options.workers or usable_cpus()
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
            yield pool
        return
    try:
        from distributed import Client
    except ImportError:
        raise InputError(
            "--scheduler needs Dask's distributed: pip install 'demo2robot[dask]'"
        ) from None
    if isinstance(options.scheduler, Client):
        yield options.scheduler.get_executor(pure=False)
        return
    try:
        client = Client(options.scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler {options.scheduler}: {exc}") from None
    with client:
        yield client.get_executor(pure=False)


def run_batch(
    root: str | Path,
    out: str | Path,
    options: BatchOptions | None = None,
    progress: Callable[[str, int, int, str | None], None] | None = None,
) -> BatchResult:
    """Run every task of ``root`` (:func:`find_tasks`) into ``out``; the manifest
    (``OUT/manifest.json``, written at the end) and the failures. ``progress(what, done,
    total, error)`` after each demonstration's correction and each task's model (``error``
    None, or why it failed).

    The units read and write ``root`` and ``out`` themselves: on a Dask cluster both must be
    paths every worker sees (a shared file system) and the workers need demo2robot
    installed. The local pool starts its processes fresh (``spawn``), so a script that calls
    this runs it under ``if __name__ == "__main__":``, as for any process pool.

    Raises
    ------
    InputError
        For a bad root, task.toml or output folder, before any work.
    """
    opt = options or BatchOptions()
    tasks = find_tasks(root)
    out = Path(out).absolute()  # the workers may start elsewhere
    if out.exists() and not out.is_dir():
        raise InputError("the output exists and is not a folder", out)
    state = out / ".batch"
    total = sum(len(t.demonstrations) + 1 for t in tasks)
    records: dict[tuple[str, str], dict[str, Any]] = {}
    task_records: dict[str, dict[str, Any]] = {}
    with executor(opt) as pool:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the output folder: {exc.strerror}", out) from None
        # what each pending future is: ("demo", task, demonstration), ("task", task, None),
        # or ("fit", task, the segment's index)
        pending: dict[concurrent.futures.Future[Any], tuple[str, Task, Any]] = {}
        for t in tasks:
            for d in t.demonstrations:
                args = (d, t.settings, out / t.name / d.name, state / t.name / f"{d.name}.json")
                pending[_submit(pool, correct_unit, *args, opt.threads)] = ("demo", t, d)
        waiting = {t.name: len(t.demonstrations) for t in tasks}
        retargeted: dict[str, Retargeted] = {}
        fitted: dict[str, dict[int, Any]] = {}

        def task_done(t: Task, record: dict[str, Any]) -> None:
            task_records[t.name] = record
            if progress is not None:
                progress(t.name, len(records) + len(task_records), total, record.get("error"))

        while pending:
            finished, _ = concurrent.futures.wait(
                pending, return_when=concurrent.futures.FIRST_COMPLETED
            )
            for future in finished:
                kind, t, what = pending.pop(future)
                if kind == "demo":
                    record = _result(future, {"task": t.name, "name": what.name})
                    records[(t.name, what.name)] = record
                    if progress is not None:
                        done = len(records) + len(task_records)
                        progress(f"{t.name}/{what.name}", done, total, record.get("error"))
                    waiting[t.name] -= 1
                    if waiting[t.name] == 0:  # every correction of the task is done
                        ok = [
                            (e.name, records[(t.name, e.name)]["key"])
                            for e in t.demonstrations
                            if records[(t.name, e.name)]["status"] == "ok"
                        ]
                        where = (out / t.name, state / t.name / "task.json")
                        unit = _submit(
                            pool, retarget_unit, t, ok, *where, opt.threads, opt.reproducible
                        )
                        pending[unit] = ("task", t, None)
                elif kind == "task":
                    try:
                        part = future.result()
                    except Exception as exc:
                        part = Retargeted(_failed({"task": t.name}, exc))
                    if part.done or part.record["status"] != "ok":
                        task_done(t, part.record)
                        continue
                    if not part.samples:
                        task_done(t, {**part.record, "status": "failed", "error": "no segment"})
                        continue
                    retargeted[t.name], fitted[t.name] = part, {}
                    for j, samples in enumerate(part.samples):
                        pending[_submit(pool, fit_unit, samples, opt.threads)] = ("fit", t, j)
                else:
                    part = retargeted[t.name]
                    try:
                        fitted[t.name][what] = future.result()
                    except Exception as exc:
                        fitted[t.name][what] = _failed({"task": t.name}, exc)
                    if len(fitted[t.name]) < len(part.samples):
                        continue
                    segments = [fitted[t.name][j] for j in range(len(part.samples))]
                    failed = [x for x in segments if isinstance(x, dict)]
                    if failed:
                        task_done(t, failed[0])
                    else:
                        where = (out / t.name, state / t.name / "task.json")
                        try:
                            task_done(t, write_task_model(part, segments, *where))
                        except (OSError, InputError) as exc:
                            task_done(t, _failed({"task": t.name}, exc))
    return _manifest(tasks, records, task_records, out, opt)


def _submit(
    pool: concurrent.futures.Executor, fn: Callable[..., Any], *args: Any
) -> concurrent.futures.Future[Any]:
    """``pool.submit(fn, *args)``, or, where the pool can take no more work (a worker was
    killed), a future that failed with the reason."""
    try:
        return pool.submit(fn, *args)
    except (RuntimeError, concurrent.futures.BrokenExecutor) as exc:
        failed: concurrent.futures.Future[Any] = concurrent.futures.Future()
        failed.set_exception(exc)
        return failed


def _failed(who: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    """The failed record of a unit that raised (a worker killed, out of memory, an error no
    check foresaw), saying what happened."""
    return {**who, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}


def _result(
    future: concurrent.futures.Future[dict[str, Any]], who: dict[str, Any]
) -> dict[str, Any]:
    """A unit's record, or :func:`_failed`'s if it raised."""
    try:
        return future.result()
    except Exception as exc:
        return _failed(who, exc)


def _manifest(
    tasks: Sequence[Task],
    records: dict[tuple[str, str], dict[str, Any]],
    task_records: dict[str, dict[str, Any]],
    out: Path,
    opt: BatchOptions,
) -> BatchResult:
    """The manifest in the tasks' and demonstrations' order, written atomically; a
    demonstration is ``ok`` when corrected and retargeted (its task's unit succeeded)."""
    demonstrations, failures = [], []
    for t in tasks:
        task_record = task_records[t.name]
        for d in t.demonstrations:
            record = dict(records[(t.name, d.name)])
            record.pop("key", None)
            if record["status"] == "ok" and task_record["status"] != "ok":
                record["status"] = "failed"
                record["error"] = f"task {t.name}: {task_record['error']}"
            elif record["status"] == "ok":
                record["robot"] = f"{t.name}/{d.name}/{ROBOT_FOLDER}"
            if record["status"] != "ok":
                failures.append(f"{t.name}/{d.name}: {record['error']}")
            demonstrations.append(zero_durations(record) if opt.reproducible else record)
    task_list = [
        zero_durations(task_records[t.name]) if opt.reproducible else task_records[t.name]
        for t in tasks
    ]
    for t, record in zip(tasks, task_list, strict=True):
        if record["status"] != "ok" and not any(f.startswith(f"{t.name}/") for f in failures):
            failures.append(f"{t.name}: {record['error']}")
    manifest = {
        "version": MANIFEST_VERSION,
        "demonstrations": demonstrations,
        "tasks": task_list,
    }
    _write_record(out / "manifest.json", manifest)
    return BatchResult(manifest, failures)


def lerobot_episodes(out: str | Path, tasks: Sequence[Task], manifest: dict[str, Any]) -> list[Any]:
    """The robot trajectories of a batch's output as LeRobot episodes
    (:class:`demo2robot.io.lerobot.Episode`), one per demonstration that is ``ok`` in the
    manifest, in its order: the TCP and the gripper's opening (the task's gripper's
    ``max_opening`` when open, 0 when closed) from ``DEMO/robot/``, the object's corrected
    pose from ``DEMO/object.tum`` (the same stamps), the task's name as the task."""
    import numpy as np

    from demo2robot.grasp import load_gripper
    from demo2robot.io.lerobot import Episode
    from demo2robot.io.outputs import read_robot_trajectory
    from demo2robot.io.tum import read_trajectory

    out = Path(out)
    grippers = {t.name: load_gripper(t.settings.gripper) for t in tasks}
    episodes = []
    for record in manifest["demonstrations"]:
        if record["status"] != "ok":
            continue
        folder = out / record["task"] / record["name"]
        tcp, _, closed = read_robot_trajectory(folder / ROBOT_FOLDER)
        obj = read_trajectory(folder / "object.tum")
        if len(obj) != len(tcp) or not np.allclose(obj.timestamps, tcp.timestamps, atol=1e-6):
            raise InputError("not on the timeline of robot/tcp.tum", folder / "object.tum")
        opening = np.where(closed, 0.0, grippers[record["task"]].max_opening)
        episodes.append(Episode(record["task"], tcp.timestamps, tcp.poses, opening, obj.poses))
    return episodes
