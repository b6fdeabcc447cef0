"""Benchmark: inverse kinematics of the bundled example's generated motion on the 7-DoF arm.

What is measured
----------------
The bundled example is learnt as ``demo2robot demo`` learns it (three demonstrations of the
door, the PR2 gripper), and its motion is generated at two placements of the door:

* ``example``: the door where ``demo`` generates it (``generated/tcp.tum``), the built-in
  ``panda`` standing at :data:`EXAMPLE_BASE`, behind the door and 30 cm below its floor;
* ``moved``: the door at :data:`MOVED_DOOR` (where the tests put it), the panda at the origin;

and each is solved by :func:`demo2robot.arm.joint_trajectory` on the ``panda`` with its
published velocity limits and with every joint limited to 0.4 rad/s (a slow arm, retimed).
Per case: the IK's wall time per pose (whole solve over the poses, every start included;
best of ``--repeat``), its largest time for one pose, the starts it needed, the largest TCP
error of the forward kinematics of its joints (recomputed from the joints on a fresh model,
not the IK's own figures), and the slow-down of the retiming. Target (PASS/FAIL): every TCP
within 2 mm and 1 degree of its pose, the check ``generate --robot`` promises.

Run
---
::

    python benchmarks/bench_arm.py
    python benchmarks/bench_arm.py --repeat 5 --check     # exit 1 on FAIL
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from machine import machine
from scipy.spatial.transform import Rotation

from demo2robot.arm import joint_trajectory, load_robot, tcp_pose
from demo2robot.example import learn_example
from demo2robot.io import read_trajectory
from demo2robot.se3 import SE3

#: the panda's base for the example's own placement of the door (world frame)
EXAMPLE_BASE = SE3.from_pos_quat([-0.35, -0.03, -0.3], [0.0, 0.0, 0.0, 1.0])
#: the door's pose for the second motion, the panda at the origin
MOVED_DOOR = SE3.from_pos_quat(
    [0.1, 0.0, 0.45], Rotation.from_euler("z", 90, degrees=True).as_quat()
)
SLOW = 0.4  # rad/s, every joint
POSITION_TARGET, ANGLE_TARGET = 0.002, 1.0


@dataclass
class Case:
    name: str
    arm: str
    poses: int
    ms_per_pose: float
    ms_max: float
    starts: int
    position_error: float
    angle_error: float
    slowdown: float


def solve(name: str, arm: str, stamps: np.ndarray, tcp: SE3, base: SE3, repeat: int) -> Case:
    velocity = None if arm == "panda" else SLOW
    robot = load_robot("panda", base_pose=base, velocity_limits=velocity)
    best = None
    for _ in range(repeat):
        result = joint_trajectory(robot, stamps, tcp)
        if best is None or result.ik.total_seconds < best.ik.total_seconds:
            best = result
    assert best is not None
    fresh = load_robot("panda", base_pose=base)  # FK on a model the IK never touched
    T = tcp_pose(fresh, best.joints)
    dp = np.linalg.norm(T.translation - tcp.translation, axis=1)
    da = np.degrees((T.inv() @ tcp).rotation_angle())
    m = len(stamps)
    return Case(
        name,
        "panda" if velocity is None else f"panda at {SLOW} rad/s",
        m,
        1e3 * best.ik.total_seconds / m,
        1e3 * float(best.ik.seconds.max()),
        best.ik.starts,
        float(dp.max()),
        float(da.max()),
        best.slowdown,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--check", action="store_true", help="exit 1 if a target fails")
    args = parser.parse_args(argv)
    print("machine:", machine("numpy", "mujoco", "mink"))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run = learn_example(Path(tmp))
        print(f"learnt the bundled example in {time.perf_counter() - t0:.1f} s")
        example = read_trajectory(Path(tmp) / "generated" / "tcp.tum")
        moved = run.learned.model.generate(MOVED_DOOR)
    motions = [
        ("example", example.timestamps, example.poses, EXAMPLE_BASE),
        ("moved", moved.timestamps, moved.tcp, SE3.identity()),
    ]
    cases = [
        solve(name, arm, stamps, tcp, base, args.repeat)
        for name, stamps, tcp, base in motions
        for arm in ("panda", "slow")
    ]
    print(f"\nIK with mink, best of {args.repeat}:")
    print(
        f"  {'motion':<8} {'arm':<22} {'poses':>5} {'ms/pose':>8} {'max ms':>7} {'starts':>6} "
        f"{'TCP mm':>7} {'deg':>6} {'slowed':>7}"
    )
    for c in cases:
        print(
            f"  {c.name:<8} {c.arm:<22} {c.poses:>5} {c.ms_per_pose:>8.3f} {c.ms_max:>7.2f} "
            f"{c.starts:>6} {1e3 * c.position_error:>7.3f} {c.angle_error:>6.3f} "
            f"{c.slowdown:>6.2f}x"
        )
    worst_p = max(c.position_error for c in cases)
    worst_a = max(c.angle_error for c in cases)
    ok = worst_p <= POSITION_TARGET and worst_a <= ANGLE_TARGET
    print(
        f"\ntarget: [{'PASS' if ok else 'FAIL'}] largest TCP error {1e3 * worst_p:.3f} mm "
        f"<= {1e3 * POSITION_TARGET:.0f} mm and {worst_a:.3f} deg <= {ANGLE_TARGET:.0f} deg"
    )
    return 1 if args.check and not ok else 0


if __name__ == "__main__":
    sys.exit(main())
