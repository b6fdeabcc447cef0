"""Trajectory correction (paper §IV-C): a hyper-graph least-squares problem on SE(3).

:func:`build_problem` turns a time-matched, segmented hand/object pair into the graph of Fig. 3,
:func:`demo2robot.correct.solver.solve` finds its optimum, and :func:`correct` does both and
returns corrected trajectories and the grasp estimates.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from demo2robot.correct.problem import (
    ChainEdges,
    CorrectionProblem,
    GraspEdges,
    UnaryEdges,
    mean_pose,
    smoothness_sqrt_info,
    sqrt_information,
)
from demo2robot.correct.robust import KERNELS, RobustOptions, solve_robust
from demo2robot.correct.solver import SolverOptions, SolverSummary, State, evaluate_cost, solve
from demo2robot.outliers import drop_samples
from demo2robot.se3 import SE3, between
from demo2robot.segment import Segmentation
from demo2robot.smoothing import smooth_trajectory
from demo2robot.trajectory import Trajectory

__all__ = [
    "KERNELS",
    "ChainEdges",
    "CorrectOptions",
    "CorrectionProblem",
    "CorrectionResult",
    "GraspEdges",
    "RobustOptions",
    "SolverOptions",
    "SolverSummary",
    "State",
    "UnaryEdges",
    "build_problem",
    "correct",
    "evaluate_cost",
    "solve",
]


@dataclass(frozen=True)
class CorrectOptions:
    """Information of the edges of the correction graph.

    Attributes
    ----------
    hand_sigma_position, hand_sigma_rotation : float
        Accuracy of the hand tracker (m, rad): the unary edges of the hand.
    object_sigma_position, object_sigma_rotation : float
        Accuracy of the object tracker (m, rad).
    smooth_sigma_position, smooth_sigma_rotation : float
        Smoothness: standard deviation (m, rad) of a binary edge between poses
        ``smooth_reference_distance`` apart; the information scales with the inverse distance.
    smooth_reference_distance, smooth_min_distance : float
        Metres (the minimum keeps the edges between poses at rest finite).
    smooth_rotation_length : float
        Metres per radian of rotation when measuring the distance between poses.
    smooth_window : float
        The smoothness edges keep the relative motion of the input (eq. 2); with noisy input
        that would keep the noise, so the input is first smoothed by a Savitzky–Golay filter
        of this window (s). 0 takes the raw input, as eq. 2 literally does.
    smooth_gap_time : float
        Inside an occlusion the input's relative motion is interpolated: an edge whose poses
        are ``dt`` seconds from the nearest observation has its information scaled by
        ``1 / (1 + (dt / smooth_gap_time)^2)``.
    grasp_sigma_position, grasp_sigma_rotation : float
        How fixed the grasp is during manipulation (m, rad): the ternary edges.
    robust : RobustOptions
        The robust kernel on the unary edges (Huber by default; ``kernel="none"`` is the
        paper's plain least squares).
    solver : SolverOptions
    """

    hand_sigma_position: float = 0.005
    hand_sigma_rotation: float = float(np.deg2rad(3.0))
    object_sigma_position: float = 0.002
    object_sigma_rotation: float = float(np.deg2rad(1.5))
    smooth_sigma_position: float = 0.002
    smooth_sigma_rotation: float = float(np.deg2rad(1.0))
    smooth_reference_distance: float = 0.01
    smooth_min_distance: float = 0.001
    smooth_rotation_length: float = 0.1
    smooth_window: float = 0.4
    smooth_gap_time: float = 0.1
    grasp_sigma_position: float = 0.0005
    grasp_sigma_rotation: float = float(np.deg2rad(0.25))
    robust: RobustOptions = field(default_factory=RobustOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)


@dataclass(frozen=True, eq=False)
class CorrectionResult:
    """Corrected trajectories and grasps.

    Attributes
    ----------
    hand, obj : Trajectory
        Corrected ``T_world_hand`` and ``T_world_object`` on the matched timeline; the observed
        masks are those of the input, less the gross outliers the kernel dropped.
    grasps : SE3, length k
        ``T_object_hand`` of each manipulation segment, in time order.
    segments : list of slice
        Frame ranges of the manipulation segments, matching ``grasps``.
    summary : SolverSummary
    problem : CorrectionProblem
    hand_outliers, object_outliers : ndarray of bool, shape (n,)
        Frames whose observation the kernel dropped as a gross outlier.
    rounds : int
        Reweighting rounds of the kernel.
    kernel : str
        The kernel used.
    """

    hand: Trajectory
    obj: Trajectory
    grasps: SE3
    segments: list[slice]
    summary: SolverSummary
    problem: CorrectionProblem
    hand_outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    object_outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    rounds: int = 0
    kernel: str = "none"


def _unary(traj: Trajectory, sqrt_info: np.ndarray) -> UnaryEdges:
    idx = np.flatnonzero(traj.observed)
    poses = traj.poses
    return UnaryEdges(idx, poses[idx], np.broadcast_to(sqrt_info, (len(idx), 6, 6)).copy())


def _chain(traj: Trajectory, opt: CorrectOptions) -> ChainEdges:
    poses = smooth_trajectory(traj, opt.smooth_window).poses
    relative = between(poses[:-1], poses[1:])
    info = smoothness_sqrt_info(
        relative,
        opt.smooth_sigma_position,
        opt.smooth_sigma_rotation,
        opt.smooth_reference_distance,
        opt.smooth_min_distance,
        opt.smooth_rotation_length,
    )
    # inside an occlusion the relative motion is interpolated, not measured: the information
    # falls with the time to the nearest observation, 1 / (1 + (dt / smooth_gap_time)^2)
    dt = traj.time_to_observation()
    dt_edge = np.maximum(dt[:-1], dt[1:])
    info *= (1.0 / np.sqrt(1.0 + (dt_edge / opt.smooth_gap_time) ** 2))[:, None, None]
    return ChainEdges(relative, info)


def build_problem(
    hand: Trajectory,
    obj: Trajectory,
    segmentation: Segmentation,
    options: CorrectOptions | None = None,
) -> CorrectionProblem:
    """The correction graph of a time-matched, segmented hand/object pair.

    Parameters
    ----------
    hand, obj : Trajectory
        Time-matched (same timestamps), with observed masks.
    segmentation : Segmentation
        Labels on the same timeline; a grasp vertex is made per manipulation segment.
    options : CorrectOptions, optional

    Returns
    -------
    CorrectionProblem
        Initialised from the matched poses; each grasp from the mean relative pose of its
        segment.
    """
    opt = options or CorrectOptions()
    if not np.array_equal(hand.timestamps, obj.timestamps) or not np.array_equal(
        hand.timestamps, segmentation.timestamps
    ):
        raise ValueError("hand, object and segmentation must share one timeline")
    H, O = hand.poses, obj.poses
    slices = segmentation.manipulation_slices
    index = np.concatenate([np.arange(s.start, s.stop) for s in slices] or [np.zeros(0, int)])
    seg = np.concatenate(
        [np.full(s.stop - s.start, k) for k, s in enumerate(slices)] or [np.zeros(0, int)]
    )
    grasp = SE3.concatenate([mean_pose(O[s].inv() @ H[s]) for s in slices])
    g_info = sqrt_information(opt.grasp_sigma_position, opt.grasp_sigma_rotation)
    return CorrectionProblem(
        hand=H,
        obj=O,
        grasp=grasp,
        hand_prior=_unary(hand, sqrt_information(opt.hand_sigma_position, opt.hand_sigma_rotation)),
        object_prior=_unary(
            obj, sqrt_information(opt.object_sigma_position, opt.object_sigma_rotation)
        ),
        hand_smooth=_chain(hand, opt),
        object_smooth=_chain(obj, opt),
        grasp_edges=GraspEdges(
            index.astype(np.intp),
            seg.astype(np.intp),
            np.broadcast_to(g_info, (len(index), 6, 6)).copy(),
        ),
    )


def correct(
    hand: Trajectory,
    obj: Trajectory,
    segmentation: Segmentation,
    options: CorrectOptions | None = None,
) -> CorrectionResult:
    """Correct a time-matched, segmented hand/object pair (paper §IV-C).

    Fills observation gaps and makes the hand-in-object pose constant over each manipulation
    segment, by minimising the graph of :func:`build_problem`, with the robust kernel of
    ``options.robust`` on the observations (:func:`demo2robot.correct.robust.solve_robust`).

    Returns
    -------
    CorrectionResult
    """
    opt = options or CorrectOptions()
    problem = build_problem(hand, obj, segmentation, opt)
    fit = solve_robust(problem, opt.robust, opt.solver)
    n = len(hand)
    dropped_hand, dropped_object = np.zeros(n, bool), np.zeros(n, bool)
    dropped_hand[problem.hand_prior.index[fit.hand_outliers]] = True
    dropped_object[problem.object_prior.index[fit.object_outliers]] = True
    if dropped_hand.any() or dropped_object.any():
        # a dropped observation also shaped the smoothness edges (the input's relative
        # motion) and the start: rebuilt without it, solved again from where the fit ended
        hand = drop_samples(hand, dropped_hand)
        obj = drop_samples(obj, dropped_object)
        rebuilt = build_problem(hand, obj, segmentation, opt)
        warm = dataclasses.replace(
            rebuilt, hand=fit.state.hand, obj=fit.state.obj, grasp=fit.state.grasp
        )
        fit = solve_robust(warm, opt.robust, opt.solver)
        problem = rebuilt
        dropped_hand[problem.hand_prior.index[fit.hand_outliers]] = True
        dropped_object[problem.object_prior.index[fit.object_outliers]] = True
    return CorrectionResult(
        hand=hand.with_poses(fit.state.hand, hand.observed & ~dropped_hand),
        obj=obj.with_poses(fit.state.obj, obj.observed & ~dropped_object),
        grasps=fit.state.grasp,
        segments=segmentation.manipulation_slices,
        summary=fit.summary,
        problem=problem,
        hand_outliers=dropped_hand,
        object_outliers=dropped_object,
        rounds=fit.rounds,
        kernel=opt.robust.kernel,
    )
