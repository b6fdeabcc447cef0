"""Benchmark: grasp adaption (paper §V-A) per stage, for three objects at mesh sizes from 12 to
about 20 000 triangles.

What is measured
----------------
For a box (20 x 6 x 25 cm), a bowl (a revolved profile, 16 cm across, 5 mm wall) and a handle
bar in front of a door panel, each triangulated ever more finely (the same surface), the wall
time of :func:`demo2robot.grasp.adapt_grasp` split into its stages, after one untimed warm-up
(numba compiles its kernels on first use):

* ``model``: building the object model (surface samples, k-d trees, the fcl BVH);
* ``grid``: evaluating the objective on the 2 cm grid and picking the collision-free starts;
* ``refine``: the SLSQP refinements and the exact collision checks of their results;
* ``total``: the sum.

Each object has 60 demonstrated grasps (3 mm and 2 degree noise) placed where a human hand
would be and a gripper could not stay: the palm inside the box, the fingers through the door
panel, the palm on the bowl's rim (the ``demo free`` column checks it). Target (PASS/FAIL): a
total of at most 1 s per object at every size (the paper's Matlab took 60-240 s); the grid
stage is vectorised (one compiled pass over all grid poses), not a Python loop per pose.

Run
---
::

    python benchmarks/bench_grasp.py            # all objects and sizes, best of 3
    python benchmarks/bench_grasp.py --repeat 5 --objects box
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from demo2robot.grasp import GraspResult, adapt_grasp, collides, load_gripper, object_from_mesh
from demo2robot.se3 import SE3

TARGET_SECONDS = 1.0
APPROACH_X = Rotation.from_euler("y", 90, degrees=True)  # TCP +z along the object's +x
FROM_ABOVE = Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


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


def handle(faces: int) -> trimesh.Trimesh:
    parts = []
    panel = trimesh.creation.box((0.02, 0.40, 0.60))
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


#: object: (mesh builder, demonstrated position, demonstrated orientation)
OBJECTS: dict[str, tuple[Callable[[int], trimesh.Trimesh], list[float], Rotation]] = {
    "box": (box, [-0.07, 0.012, 0.05], APPROACH_X),
    "bowl": (bowl, [0.0775, 0.0, -0.005], FROM_ABOVE),
    "handle": (handle, [-0.02, 0.005, 0.02], APPROACH_X),
}
SIZES = (12, 200, 1000, 5000, 20000)


def demonstrations(position: Sequence[float], rotation: Rotation, n: int = 60) -> SE3:
    rng = np.random.default_rng(0)
    p = np.asarray(position) + rng.normal(scale=0.003, size=(n, 3))
    r = rotation * Rotation.from_rotvec(rng.normal(scale=np.deg2rad(2.0), size=(n, 3)))
    return SE3.from_pos_quat(p, r.as_quat())


def run(name: str, faces: int, repeat: int) -> tuple[int, dict[str, float], GraspResult]:
    build, position, rotation = OBJECTS[name]
    mesh = build(faces)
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
        stages = {"model": t_model, **result.timings}
        stages["total"] = t_model + result.seconds
        if best is None or stages["total"] < best["total"]:
            best = stages
    assert best is not None and result is not None
    return len(mesh.faces), best, result


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", nargs="+", default=list(OBJECTS), choices=list(OBJECTS))
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    print(
        f"machine: {platform.platform()} | {platform.machine()} | "
        f"Python {platform.python_version()} | numpy {np.__version__} | "
        f"trimesh {trimesh.__version__} | {os.cpu_count()} CPUs"
    )
    run("box", 12, 1)  # warm-up: numba compiles or loads its kernels
    print(
        f"{'object':<8}{'faces':>7}{'samples':>9}{'grid poses':>11}{'model s':>9}{'grid s':>8}"
        f"{'refine s':>10}{'total s':>9}  psi     d_g     d_d     in  free  demo free"
    )
    worst = 0.0
    for name in args.objects:
        for faces in args.sizes:
            n_faces, t, r = run(name, faces, args.repeat)
            worst = max(worst, t["total"])
            build, position, rotation = OBJECTS[name]
            model = object_from_mesh(build(faces))
            samples = model.points.shape[0]
            mean_demo = SE3.from_pos_quat(position, rotation.as_quat())
            demo_collides = collides(model, load_gripper("pr2"), mean_demo)
            print(
                f"{name:<8}{n_faces:>7}{samples:>9}{r.grid_poses:>11}{t['model']:>9.3f}"
                f"{t['grid']:>8.3f}{t['refine']:>10.3f}{t['total']:>9.3f}  {r.psi:.4f}  "
                f"{r.d_g:.4f}  {r.d_d:.4f}  {'y' if r.object_in_gripper else 'n':>2}  "
                f"{'y' if r.collision_free else 'n':>4}  {'n' if demo_collides else 'y':>9}"
            )
    verdict = "PASS" if worst <= TARGET_SECONDS else "FAIL"
    print(f"\ntarget: [{verdict}] slowest total {worst:.3f} s <= {TARGET_SECONDS:.1f} s per object")
    return 0


if __name__ == "__main__":
    sys.exit(main())
