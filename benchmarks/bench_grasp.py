"""Benchmark: grasp adaption (paper §V-A) per stage, for five objects from 12 to about 50 000
triangles, in the process and as a whole ``demo2robot adapt-grasp`` command.

What is measured
----------------
In the process, after one untimed warm-up (the kernels are built or loaded on first use),
the best of ``--repeat`` runs of building the object model and
:func:`demo2robot.grasp.adapt_grasp`, split into stages:

* ``model``: building the object model (surface samples, k-d trees, the fcl BVH);
* ``grid``: evaluating the objective on the 2 cm grid and picking the collision-free starts;
* ``refine``: the SLSQP refinements and the exact collision checks of their results;
* ``search``: ``adapt_grasp``'s own wall time (``GraspResult.seconds``: grid and refine);
* ``total``: model and search.

The objects: a box (20 x 6 x 25 cm), a bowl (a revolved profile, 16 cm across, 5 mm wall) and a
handle bar (radius 1 cm, 5 cm before a 40 x 60 cm door panel, on two posts), each triangulated
ever more finely (the same surface, ``--sizes``); ``panel``, the same handle on a 1 m x 1 m
panel (2 m² of surface: the whole-object samples are capped and sparser than 3 mm); and
``scan``, the box subdivided to 49 152 triangles with every vertex moved by 0.5 mm (Gaussian
per axis, seeded), as a scanned mesh looks. Each has 60 demonstrated grasps (3 mm and 2 degree
noise) where a human hand would be and a gripper could not stay: the palm inside the box, the
fingers through the door panel, the palm on the bowl's rim (the ``demo free`` column checks it).

As a whole process, for ``--process`` objects (the largest ``--sizes`` mesh of the sized ones):
the wall time of ``demo2robot adapt-grasp DIR --mesh MESH -o OUT.json`` in a subprocess, from
a demonstration folder as ``demo2robot correct`` writes it (``hand.tum`` holding the
demonstrated ``T_object_hand``, ``object.tum`` the identity, ``segments.csv`` every frame
``manipulation``) and the mesh as a PLY file: the median of ``--process-runs`` runs after an
untimed one (warm: the kernels built, the files in the OS cache). Then one run with
``NUMBA_CACHE_DIR`` a new empty folder, so that the kernels are compiled again: the grasp
kernels' extension module (:data:`demo2robot.compiled.GRASP`) is built there, or numba's
just-in-time cache filled where it cannot be (the package's own caches are left alone): what a
first call after installing costs. Also the start-up alone (``python -c "import
demo2robot.cli"``), which every command pays.

Targets (PASS/FAIL; ``--check`` exits 1 on a FAIL): the search at most 0.5 s for every object
and size; the warm whole process at most 2 s. The paper's Matlab took 60-240 s. Printed
without a target: the earlier one, the total (model and search) at most 1 s; the first call
without the kernel cache.

Run
---
::

    python benchmarks/bench_grasp.py                  # everything (a few minutes)
    python benchmarks/bench_grasp.py --check          # exit 1 if a target fails
    python benchmarks/bench_grasp.py --repeat 5 --objects box scan --process
    python benchmarks/bench_grasp.py --objects panel --process panel --no-cold
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import trimesh
from machine import machine
from scipy.spatial.transform import Rotation

from demo2robot.grasp import GraspResult, adapt_grasp, collides, load_gripper, object_from_mesh
from demo2robot.io.tum import write_segments_csv, write_tum
from demo2robot.se3 import SE3
from demo2robot.trajectory import Trajectory

#: the total (model and search) per object, seconds: the earlier target, printed only
TARGET_TOTAL = 1.0
#: adapt_grasp's search per object, seconds
TARGET_SEARCH = 0.5
#: a warm ``demo2robot adapt-grasp`` process, seconds
TARGET_PROCESS = 2.0
APPROACH_X = Rotation.from_euler("y", 90, degrees=True)  # TCP +z along the object's +x
FROM_ABOVE = Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: triangles of the scan: the box subdivided until about this many
SCAN_FACES = 50_000
#: vertex noise of the scan, metres (standard deviation per axis)
SCAN_JITTER = 0.0005


def _subdivided(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    while len(mesh.faces) * 4 <= faces:
        mesh = mesh.subdivide()
    return mesh


def box(faces: int) -> trimesh.Trimesh:
    return _subdivided(trimesh.creation.box((0.20, 0.06, 0.25)), faces)


def bowl(faces: int) -> trimesh.Trimesh:
    profile = np.array(
        [[0.0, -0.04], [0.06, -0.04], [0.08, 0.03], [0.075, 0.03], [0.055, -0.035], [0.0, -0.035]]
    )
    # revolve makes 2 * (len(profile) - 1) triangles per section, less the degenerate axis ones
    sections = max(3, faces // (2 * (len(profile) - 1) - 2))
    return trimesh.creation.revolve(profile, sections=sections)


def handle(faces: int, panel_size: tuple[float, float] = (0.40, 0.60)) -> trimesh.Trimesh:
    """A bar (radius 1 cm, 20 cm long) 5 cm before a panel (2 cm thick, ``panel_size`` along
    y and z, its face the plane x = 0), on two posts."""
    panel = trimesh.creation.box((0.02, *panel_size))
    panel.apply_translation([0.01, 0.0, 0.0])
    sections = max(3, faces // 4)  # a cylinder has 4 triangles per section
    bar = trimesh.creation.cylinder(radius=0.01, height=0.20, sections=sections)
    bar.apply_translation([-0.05, 0.0, 0.0])
    parts = [panel, bar]
    for z in (-0.09, 0.09):
        post = trimesh.creation.box((0.05, 0.015, 0.015))
        post.apply_translation([-0.025, 0.0, z])
        parts.append(post)
    mesh = trimesh.util.concatenate(parts)
    return _subdivided(mesh, faces) if len(mesh.faces) * 4 <= faces else mesh


def panel(faces: int) -> trimesh.Trimesh:
    """The handle on a 1 m x 1 m panel; the bar of 64 sections whatever ``faces`` says."""
    return handle(256, panel_size=(1.0, 1.0))


def scan(faces: int) -> trimesh.Trimesh:
    """The box subdivided to about :data:`SCAN_FACES` triangles, its vertices jittered by
    :data:`SCAN_JITTER` (seeded); ``faces`` is not used."""
    mesh = box(SCAN_FACES)
    rng = np.random.default_rng(0)
    vertices = mesh.vertices + rng.normal(scale=SCAN_JITTER, size=mesh.vertices.shape)
    return trimesh.Trimesh(vertices, mesh.faces, process=False)


#: object: (mesh builder, demonstrated position, demonstrated orientation)
OBJECTS: dict[str, tuple[Callable[[int], trimesh.Trimesh], list[float], Rotation]] = {
    "box": (box, [-0.07, 0.012, 0.05], APPROACH_X),
    "bowl": (bowl, [0.0775, 0.0, -0.005], FROM_ABOVE),
    "handle": (handle, [-0.02, 0.005, 0.02], APPROACH_X),
    "panel": (panel, [-0.02, 0.005, 0.02], APPROACH_X),
    "scan": (scan, [-0.07, 0.012, 0.05], APPROACH_X),
}
#: objects of one mesh each (``--sizes`` does not apply), with the size their row shows
FIXED = {"panel": 256, "scan": SCAN_FACES}
SIZES = (12, 200, 1000, 5000, 20000)


@functools.cache
def mesh_of(name: str, faces: int) -> trimesh.Trimesh:
    """The object's mesh (built once; copy it before changing it)."""
    return OBJECTS[name][0](faces)


def demonstrations(position: Sequence[float], rotation: Rotation, n: int = 60) -> SE3:
    rng = np.random.default_rng(0)
    p = np.asarray(position) + rng.normal(scale=0.003, size=(n, 3))
    r = rotation * Rotation.from_rotvec(rng.normal(scale=np.deg2rad(2.0), size=(n, 3)))
    return SE3.from_pos_quat(p, r.as_quat())


def run(name: str, faces: int, repeat: int) -> tuple[int, dict[str, float], GraspResult]:
    _, position, rotation = OBJECTS[name]
    mesh = mesh_of(name, faces)
    gripper = load_gripper("pr2")
    demo = demonstrations(position, rotation)
    best: dict[str, float] | None = None
    result = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        model = object_from_mesh(mesh.copy())
        _ = model.collision_object, model.face_tree, model.sample_tree
        t_model = time.perf_counter() - t0
        result = adapt_grasp(demo, model, gripper)
        stages = {"model": t_model, **result.timings, "search": result.seconds}
        stages["total"] = t_model + result.seconds
        if best is None or stages["total"] < best["total"]:
            best = stages
    assert best is not None and result is not None
    return len(mesh.faces), best, result


def write_demonstration(folder: Path, demonstrated: SE3, rate: float = 30.0) -> None:
    """A folder as ``demo2robot correct`` writes it, holding the demonstrated grasps: the
    object at the identity, the hand at ``T_object_hand``, every frame ``manipulation``."""
    n = len(demonstrated)
    stamps = np.arange(n) / rate
    hand = Trajectory(stamps, demonstrated.translation, demonstrated.quat_xyzw)
    identity = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    obj = Trajectory(stamps, np.zeros((n, 3)), identity)
    folder.mkdir(parents=True, exist_ok=True)
    write_tum(folder / "hand.tum", hand)
    write_tum(folder / "object.tum", obj)
    observed = np.ones(n, dtype=bool)
    write_segments_csv(folder / "segments.csv", stamps, ["manipulation"] * n, observed, observed)


def command() -> list[str]:
    """How to start ``demo2robot``: the console script next to this Python (not a shim that
    would add its own start-up), else the one on the PATH, else ``python -m demo2robot``."""
    beside = Path(sys.executable).with_name("demo2robot")
    if beside.is_file():
        return [str(beside)]
    found = shutil.which("demo2robot")
    return [found] if found else [sys.executable, "-m", "demo2robot"]


def timed(args: Sequence[str], env: dict[str, str] | None = None) -> float:
    """Wall time of a subprocess, seconds; raises if it fails."""
    t0 = time.perf_counter()
    done = subprocess.run(args, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} exited {done.returncode}: {done.stderr.strip()}")
    return seconds


def process_case(name: str, faces: int, workdir: Path) -> tuple[int, list[str]]:
    """Write the object's demonstration folder and mesh; the faces and the command line."""
    _, position, rotation = OBJECTS[name]
    mesh = mesh_of(name, faces)
    folder = workdir / f"{name}-demo"
    write_demonstration(folder, demonstrations(position, rotation))
    mesh_path = workdir / f"{name}.ply"
    mesh.export(mesh_path)
    out = workdir / f"{name}-grasp.json"
    args = [*command(), "adapt-grasp", str(folder), "--mesh", str(mesh_path), "-o", str(out)]
    return len(mesh.faces), args


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    names = list(OBJECTS)
    parser.add_argument("--objects", nargs="*", default=names, choices=names)
    parser.add_argument(
        "--sizes", nargs="+", type=int, default=list(SIZES), help="triangles, box/bowl/handle"
    )
    parser.add_argument("--repeat", type=int, default=3, help="in-process runs, the best kept")
    parser.add_argument(
        "--process",
        nargs="*",
        default=["handle", "panel", "scan"],
        choices=names,
        help="objects timed as a whole adapt-grasp process (none: skip)",
    )
    parser.add_argument("--process-runs", type=int, default=3, help="warm runs, the median kept")
    parser.add_argument(
        "--no-cold", action="store_true", help="skip the run with an empty kernel cache"
    )
    parser.add_argument("--check", action="store_true", help="exit 1 if a target fails")
    args = parser.parse_args(argv)

    print("machine:", machine("numpy", "trimesh", "python-fcl"))
    verdicts: list[bool] = []
    if args.objects:
        run("box", 12, 1)  # warm-up: the kernels are built or loaded
        print(
            f"{'object':<8}{'faces':>7}{'samples':>9}{'grid poses':>11}{'model s':>9}"
            f"{'grid s':>8}{'refine s':>10}{'search s':>10}{'total s':>9}  psi     d_g     d_d"
            "     in  free  demo free"
        )
        worst_total = worst_search = 0.0
        for name in args.objects:
            for faces in [FIXED[name]] if name in FIXED else args.sizes:
                n_faces, t, r = run(name, faces, args.repeat)
                worst_total = max(worst_total, t["total"])
                worst_search = max(worst_search, t["search"])
                _, position, rotation = OBJECTS[name]
                model = object_from_mesh(mesh_of(name, faces).copy())
                mean_demo = SE3.from_pos_quat(position, rotation.as_quat())
                demo_collides = collides(model, load_gripper("pr2"), mean_demo)
                print(
                    f"{name:<8}{n_faces:>7}{len(model.points):>9}{r.grid_poses:>11}"
                    f"{t['model']:>9.3f}{t['grid']:>8.3f}{t['refine']:>10.3f}"
                    f"{t['search']:>10.3f}{t['total']:>9.3f}  {r.psi:.4f}  {r.d_g:.4f}  "
                    f"{r.d_d:.4f}  {'y' if r.object_in_gripper else 'n':>2}  "
                    f"{'y' if r.collision_free else 'n':>4}  {'n' if demo_collides else 'y':>9}"
                )
        ok = worst_search <= TARGET_SEARCH
        verdicts.append(ok)
        print(
            f"\ntarget: [{'PASS' if ok else 'FAIL'}] slowest search {worst_search:.3f} s <= "
            f"{TARGET_SEARCH:.1f} s per object"
        )
        print(
            f"target: [{'PASS' if worst_total <= TARGET_TOTAL else 'FAIL'}] slowest total "
            f"{worst_total:.3f} s <= {TARGET_TOTAL:.1f} s per object (the earlier target, model "
            "and search; not checked)"
        )

    if args.process:
        print(f"\nwhole process: {' '.join(command())} adapt-grasp DIR --mesh MESH.ply -o OUT.json")
        startup = [timed([sys.executable, "-c", "import demo2robot.cli"]) for _ in range(3)]
        startup_s = statistics.median(startup)
        print(f"start-up alone (python -c 'import demo2robot.cli'): {startup_s:.3f} s")
        print(f"{'object':<8}{'faces':>7}{'median s':>10}  {'runs s':<22}{'search s':>9}  in  free")
        worst = 0.0
        with tempfile.TemporaryDirectory(prefix="bench_grasp_") as tmp:
            workdir = Path(tmp)
            cases = []
            for name in args.process:
                faces = FIXED.get(name, max(args.sizes))
                n_faces, cmd = process_case(name, faces, workdir)
                timed(cmd)  # untimed: the kernel cache and the files warm
                runs = [timed(cmd) for _ in range(args.process_runs)]
                record = json.loads(Path(cmd[-1]).read_text())
                median = statistics.median(runs)
                cases.append((name, cmd, median))
                worst = max(worst, median)
                print(
                    f"{name:<8}{n_faces:>7}{median:>10.3f}  "
                    f"{' '.join(f'{s:.3f}' for s in runs):<22}{record['seconds']:>9.3f}  "
                    f"{'y' if record['object_in_gripper'] else 'n':>2}  "
                    f"{'y' if record['collision_free'] else 'n':>4}"
                )
            ok = worst <= TARGET_PROCESS
            verdicts.append(ok)
            if not args.no_cold:
                name, cmd, warm = cases[0]
                cache = workdir / "numba-cache"
                cache.mkdir()
                cold = timed(cmd, env={**os.environ, "NUMBA_CACHE_DIR": str(cache)})
                written = sum(1 for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc"))
                built = sum(1 for _ in cache.rglob("_compiled_*"))
                print(
                    f"first call without the kernel cache ({name}, NUMBA_CACHE_DIR empty): "
                    f"{cold:.3f} s ({cold - warm:+.3f} s on its warm median), {written} numba "
                    f"cache files and {built} compiled kernel modules written anew"
                )
        print(
            f"\ntarget: [{'PASS' if ok else 'FAIL'}] slowest warm whole process {worst:.3f} s <= "
            f"{TARGET_PROCESS:.1f} s"
        )
    return 1 if args.check and not all(verdicts) else 0


if __name__ == "__main__":
    sys.exit(main())
