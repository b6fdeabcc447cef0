"""From a corrected human demonstration to a gripper (TCP) trajectory (paper §V-B).

During manipulation the TCP follows the object with the adapted grasp, ``x_r = x_o · x_g*``
(eq. 11). Reach and retreat carry no grasp constraint: the hand's own motion is kept, offset by
the hand-to-TCP transform at the transition (``T_hand_tcp = x_h^-1 · x_o · x_g*`` there), so
that the reach ends exactly at the grasp and the retreat starts exactly where the manipulation
ended, position and orientation. A stretch between two manipulations blends the offsets of
both its ends. The gripper is open in reach and retreat and closed in manipulation.

Without a corrected object track there is nothing to hold the grasp fixed against: the paper's
baselines (§VI) move the gripper with the hand, ``x_r = x_h · T_hand_tcp`` throughout
(:func:`follow_hand`), so that what the hand tracker missed and the interpolation filled in
reaches the robot as it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from demo2robot.se3 import SE3, interpolate
from demo2robot.segment import MANIPULATION, runs
from demo2robot.trajectory import Trajectory

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class RobotTrajectory:
    """A TCP trajectory with segment labels and the gripper state.

    Attributes
    ----------
    timestamps : ndarray, shape (n,)
    tcp : SE3, length n
        ``T_world_tcp``.
    labels : tuple of str, length n
        ``reach``, ``manipulation`` or ``retreat``.
    gripper_closed : ndarray of bool, shape (n,)
    """

    timestamps: FloatArray
    tcp: SE3
    labels: tuple[str, ...]
    gripper_closed: NDArray[np.bool_]

    def __post_init__(self) -> None:
        n = len(self.timestamps)
        if len(self.tcp) != n or len(self.labels) != n or len(self.gripper_closed) != n:
            raise ValueError("timestamps, tcp, labels and gripper_closed must have one length")

    def __len__(self) -> int:
        return len(self.timestamps)


def retarget(
    hand: Trajectory, obj: Trajectory, labels: Sequence[str], grasp: SE3
) -> RobotTrajectory:
    """The TCP trajectory of a corrected demonstration for the robot grasp ``grasp``.

    Parameters
    ----------
    hand, obj : Trajectory
        Corrected ``T_world_hand`` and ``T_world_object`` on one timeline.
    labels : sequence of str
        Segment label of every stamp; at least one manipulation.
    grasp : SE3, length 1
        ``x_g* = T_object_tcp``.

    Raises
    ------
    ValueError
        If the lengths disagree or there is no manipulation.
    """
    n = len(hand)
    if len(obj) != n or len(labels) != n:
        raise ValueError("hand, object and labels must be on one timeline")
    manipulation = np.asarray(labels) == MANIPULATION
    spans = runs(manipulation)
    if not spans:
        raise ValueError("no manipulation segment")
    H, O = hand.poses, obj.poses
    t = np.asarray(hand.timestamps, dtype=np.float64)
    rotation, translation = np.empty((n, 3, 3)), np.empty((n, 3))
    for a, b in spans:
        held = O[a:b] @ grasp
        rotation[a:b], translation[a:b] = held.rotation, held.translation
    starts = {a: b for a, b in spans}
    stops = {b: a for a, b in spans}
    for a, b in runs(~manipulation):
        # T_hand_tcp where the neighbouring manipulations end (before) and start (after)
        ends = [(t[a - 1], H[a - 1].inv() @ O[a - 1] @ grasp)] if a in stops else []
        if b in starts:
            ends.append((t[b], H[b].inv() @ O[b] @ grasp))
        times = np.array([e[0] for e in ends])
        offsets = SE3.concatenate([e[1] for e in ends])
        off = interpolate(times, offsets, np.clip(t[a:b], times[0], times[-1]))
        moved = H[a:b] @ off
        rotation[a:b], translation[a:b] = moved.rotation, moved.translation
    return RobotTrajectory(
        timestamps=t,
        tcp=SE3(rotation, translation),
        labels=tuple(str(label) for label in labels),
        gripper_closed=manipulation.copy(),
    )


def follow_hand(hand: Trajectory, labels: Sequence[str], hand_to_tcp: SE3) -> RobotTrajectory:
    """The TCP trajectory of a gripper moved with the hand: ``x_r = x_h · T_hand_tcp`` at every
    stamp, open in reach and retreat, closed in manipulation.

    Parameters
    ----------
    hand : Trajectory
        ``T_world_hand`` (e.g. time-matched and interpolated, not corrected).
    labels : sequence of str
        Segment label of every stamp; at least one manipulation.
    hand_to_tcp : SE3, length 1
        The fixed hand-to-gripper offset (identity: the gripper goes where the hand went).

    Raises
    ------
    ValueError
        If the lengths disagree or there is no manipulation.
    """
    if len(labels) != len(hand):
        raise ValueError("hand and labels must be on one timeline")
    manipulation = np.asarray(labels) == MANIPULATION
    if not manipulation.any():
        raise ValueError("no manipulation segment")
    return RobotTrajectory(
        timestamps=np.asarray(hand.timestamps, dtype=np.float64),
        tcp=hand.poses @ hand_to_tcp,
        labels=tuple(str(label) for label in labels),
        gripper_closed=manipulation.copy(),
    )
