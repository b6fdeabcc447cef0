"""Where a fixed arm should stand to follow a set of TCP trajectories.

A user setting up an arm for a task (and the experiments, placing the panda for each of their
tasks) asks where the base must go so that the task's motions are in reach, with room to
spare. :func:`choose_stand` scores candidate base poses by the arm's IK
(:func:`~demo2robot.arm.ik.solve_trajectory`, on every ``every``-th pose of each trajectory):
the fraction of the poses reached, then how far the joints keep from their limits (a motion
with joints near their limits leaves reach as soon as the object is moved a little).

Each candidate costs a solve per trajectory, up to a second where the trajectory is out of
reach from it: a search over a grid belongs before the work, not into every run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from demo2robot.arm.ik import IKOptions, solve_trajectory
from demo2robot.arm.model import Robot
from demo2robot.se3 import SE3

#: the IK effort per trajectory and candidate: fewer starts than a plan's (a candidate that
#: needs many is a poor stand anyway)
SEARCH_IK = IKOptions(first_pose_starts=8, restarts=2, raise_unreachable=False, explain=False)


@dataclass(frozen=True)
class StandScore:
    """How well the arm follows the trajectories from one base pose.

    Attributes
    ----------
    base_pose : SE3, length 1
        ``T_world_base``.
    reached : float
        Fraction of the poses reached, averaged over the trajectories (1 when all are).
    margin : float
        The joints' smallest distance to a position limit over the reached poses, as a
        fraction of the joint's range (0 at a limit, 0.5 at mid-range; 0 if none reached).
    """

    base_pose: SE3
    reached: float
    margin: float

    def key(self) -> tuple[float, float]:
        """Order of preference: more poses reached, then farther from the limits."""
        return (round(self.reached, 6), self.margin)


def score_stand(
    robot: Robot,
    trajectories: Sequence[tuple[ArrayLike, SE3]],
    base_pose: SE3,
    *,
    every: int = 4,
    options: IKOptions = SEARCH_IK,
) -> StandScore:
    """Score one base pose for ``trajectories`` (``(timestamps, T_world_tcp)`` each), solving
    every ``every``-th pose and the last."""
    if not trajectories:
        raise ValueError("no trajectories to stand for")
    if every < 1:
        raise ValueError(f"every must be at least 1, got {every}")
    arm = dataclasses.replace(robot, base_pose=base_pose)
    lo, hi = robot.position_limits.T
    reached, margins = [], []
    for stamps, poses in trajectories:
        t = np.asarray(stamps, dtype=np.float64)
        keep = np.unique(np.append(np.arange(0, len(t), every), len(t) - 1))
        ik = solve_trajectory(arm, t[keep], poses[keep], options)
        reached.append(float(ik.converged.mean()))
        q = ik.joints[ik.converged]
        if len(q):
            margins.append(float(np.min(np.minimum(q - lo, hi - q) / (hi - lo))))
    margin = min(margins) if len(margins) == len(trajectories) else 0.0
    return StandScore(base_pose, float(np.mean(reached)), margin)


def choose_stand(
    robot: Robot,
    trajectories: Sequence[tuple[ArrayLike, SE3]],
    candidates: SE3,
    *,
    every: int = 4,
    options: IKOptions = SEARCH_IK,
) -> tuple[SE3, list[StandScore]]:
    """The candidate base pose (``T_world_base``) from which the arm best follows all
    ``trajectories`` (``(timestamps, T_world_tcp)`` each) by :meth:`StandScore.key`, and
    every candidate's :func:`score_stand`, in the candidates' order."""
    if len(candidates) == 0:
        raise ValueError("no candidate base poses")
    scores = [
        score_stand(robot, trajectories, candidates[i], every=every, options=options)
        for i in range(len(candidates))
    ]
    best = max(range(len(scores)), key=lambda i: scores[i].key())
    return candidates[best], scores
