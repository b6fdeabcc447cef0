"""Figures. Every function draws into the axes it is given and returns them."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from demo2robot.se3 import SE3
from demo2robot.segment import Segmentation
from demo2robot.trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from demo2robot.pipeline import LearnedTask

_AXES = "xyz"


def _observed_and_corrected(
    ax: Axes,
    observed_xy: tuple[np.ndarray, np.ndarray],
    corrected_xy: tuple[np.ndarray, np.ndarray],
    color: str,
    name: str,
    alpha: float,
) -> None:
    """Observed samples as dots and the corrected curve as a line, in one colour."""
    ax.plot(*observed_xy, ".", ms=2, color=color, alpha=alpha, label=f"{name} observed")
    ax.plot(*corrected_xy, "-", lw=1.2, color=color, label=f"{name} corrected")


def _shade_manipulation(ax: Axes, seg: Segmentation, t0: float) -> None:
    for k, s in enumerate(seg.manipulation_slices):
        ax.axvspan(
            seg.timestamps[s.start] - t0,
            seg.timestamps[s.stop - 1] - t0,
            color="tab:green",
            alpha=0.12,
            label="manipulation" if k == 0 else None,
        )


def plot_positions(
    ax: Axes,
    raw: Trajectory,
    corrected: Trajectory,
    segmentation: Segmentation | None = None,
    truth: Trajectory | None = None,
    title: str = "",
) -> Axes:
    """Positions over time: observed samples (dots), corrected (lines), optional truth.

    Parameters
    ----------
    ax : matplotlib Axes
    raw : Trajectory
        Time-matched input; only its observed samples are drawn.
    corrected : Trajectory
    segmentation : Segmentation, optional
        Shades the manipulation segments.
    truth : Trajectory, optional
        Ground truth (dashed).
    """
    t0 = corrected.timestamps[0]
    if segmentation is not None:
        _shade_manipulation(ax, segmentation, t0)
    obs = raw.observed
    for k, color in enumerate(("tab:red", "tab:blue", "tab:gray")):
        _observed_and_corrected(
            ax,
            (raw.timestamps[obs] - t0, raw.positions[obs, k]),
            (corrected.timestamps - t0, corrected.positions[:, k]),
            color,
            _AXES[k],
            0.5,
        )
        if truth is not None:
            ax.plot(truth.timestamps - t0, truth.positions[:, k], "--", lw=0.8, color="k")
    if truth is not None:
        ax.plot([], [], "--", lw=0.8, color="k", label="truth")
    ax.set_ylabel("position (m)")
    ax.set_title(title)
    ax.legend(fontsize=6, ncol=4, loc="best")
    return ax


def plot_segmentation(ax: Axes, segmentation: Segmentation, delta_p: float) -> Axes:
    """The segmentation score ``v_hand . v_object`` with the threshold and the segments."""
    t = segmentation.timestamps - segmentation.timestamps[0]
    _shade_manipulation(ax, segmentation, segmentation.timestamps[0])
    ax.plot(t, segmentation.score, lw=1.0, color="tab:purple", label="v_hand · v_object")
    ax.axhline(delta_p, color="k", lw=0.8, ls=":", label=f"δp = {delta_p:g} m²/s²")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("m²/s²")
    ax.legend(fontsize=6, loc="best")
    return ax


def plot_relative_position(
    ax: Axes, hand: Trajectory, obj: Trajectory, segmentation: Segmentation, label: str
) -> Axes:
    """Hand position in the object's frame over the manipulation segments (mm from its mean)."""
    H, O = hand.poses, obj.poses
    t0 = hand.timestamps[0]
    for s in segmentation.manipulation_slices:
        rel = (O[s].inv() @ H[s]).translation
        dev = np.linalg.norm(rel - rel.mean(axis=0), axis=1) * 1e3
        ax.plot(hand.timestamps[s] - t0, dev, lw=1.0, label=label)
        label = ""
    ax.set_ylabel("|hand in object - mean| (mm)")
    ax.set_xlabel("time (s)")
    return ax


def plot_paths(
    ax: Axes,
    hand: Trajectory,
    obj: Trajectory,
    hand_corrected: Trajectory,
    obj_corrected: Trajectory,
    truth_hand: Trajectory | None = None,
    axes: tuple[int, int] = (0, 1),
) -> Axes:
    """The paths seen from above (world x, y by default): observed samples and corrections."""
    i, j = axes
    for raw, corrected, color, name in (
        (hand, hand_corrected, "tab:red", "hand"),
        (obj, obj_corrected, "tab:blue", "object"),
    ):
        obs = raw.observed
        _observed_and_corrected(
            ax,
            (raw.positions[obs, i], raw.positions[obs, j]),
            (corrected.positions[:, i], corrected.positions[:, j]),
            color,
            name,
            0.4,
        )
    if truth_hand is not None:
        ax.plot(
            truth_hand.positions[:, i],
            truth_hand.positions[:, j],
            "--",
            lw=0.8,
            color="k",
            label="hand truth",
        )
    ax.set_xlabel(f"{_AXES[i]} (m)")
    ax.set_ylabel(f"{_AXES[j]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("paths, top view")
    ax.legend(fontsize=6, loc="best")
    return ax


def correction_figure(
    hand: Trajectory,
    obj: Trajectory,
    hand_corrected: Trajectory,
    obj_corrected: Trajectory,
    segmentation: Segmentation,
    delta_p: float,
    truth_hand: Trajectory | None = None,
    truth_object: Trajectory | None = None,
) -> Figure:
    """The figure of one corrected demonstration: hand, object, segmentation, grasp."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 9), layout="constrained")
    grid = fig.add_gridspec(4, 2, width_ratios=[2, 1], height_ratios=[3, 3, 1.5, 1.5])
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[r, 0], sharex=axes[0]) for r in (1, 2, 3)]
    plot_paths(fig.add_subplot(grid[:, 1]), hand, obj, hand_corrected, obj_corrected, truth_hand)
    plot_positions(axes[0], hand, hand_corrected, segmentation, truth_hand, "hand")
    plot_positions(axes[1], obj, obj_corrected, segmentation, truth_object, "object")
    plot_segmentation(axes[2], segmentation, delta_p)
    plot_relative_position(axes[3], hand, obj, segmentation, "matched input")
    plot_relative_position(axes[3], hand_corrected, obj_corrected, segmentation, "corrected")
    axes[3].legend(fontsize=6)
    axes[3].set_yscale("symlog", linthresh=1.0)
    return fig


def _box_outline(centre: np.ndarray, half: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 12 edges of a box (centre, half extents in the frame (R, t)) as (12, 2, 3)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = (centre + signs * half) @ R.T + t
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if np.sum(signs[a] != signs[b]) == 1]
    return np.array([[corners[a], corners[b]] for a, b in edges])


def plot_grasp_view(
    ax: Axes,
    points: np.ndarray,
    demonstrated: SE3,
    grasp: SE3,
    boxes: tuple[np.ndarray, np.ndarray],
    view: tuple[int, int],
    starts: SE3 | None = None,
) -> Axes:
    """One orthogonal view (the object-frame axes ``view``) of a grasp adaption, as Fig. 4 of
    the paper: the object's surface samples, the demonstrated grasps (black, with their
    approach axes), the grid starts and the adapted gripper (green outline)."""
    a, b = view
    ax.plot(points[:, a], points[:, b], ".", ms=1, color="tab:blue", alpha=0.15, label="object")
    p = demonstrated.translation
    z = demonstrated.rotation[:, :, 2] * 0.03
    ax.plot(p[:, a], p[:, b], ".", ms=3, color="black", label="demonstrated")
    step = max(1, len(p) // 15)
    for i in range(0, len(p), step):
        ax.plot([p[i, a], p[i, a] + z[i, a]], [p[i, b], p[i, b] + z[i, b]], "-", lw=0.6, color="k")
    if starts is not None and len(starts):
        s = starts.translation
        ax.plot(s[:, a], s[:, b], "x", ms=5, color="tab:orange", label="grid starts")
    R, t = grasp.rotation[0], grasp.translation[0]
    label: str | None = "adapted gripper"
    for c, h in zip(*boxes, strict=True):
        for edge in _box_outline(c, h, R, t):
            ax.plot(edge[:, a], edge[:, b], "-", lw=1.2, color="tab:green", label=label)
            label = None
    ax.plot([t[a]], [t[b]], "o", ms=5, color="tab:green", label="TCP")
    ax.set_xlabel(f"{_AXES[a]} (m)")
    ax.set_ylabel(f"{_AXES[b]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def grasp_figure(
    points: np.ndarray,
    demonstrated: SE3,
    grasp: SE3,
    boxes: tuple[np.ndarray, np.ndarray],
    starts: SE3 | None = None,
    title: str = "",
) -> Figure:
    """Top (x-y) and side (x-z) views of a grasp adaption in the object frame."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 5), layout="constrained")
    for k, (view, name) in enumerate((((0, 1), "top view"), ((0, 2), "side view"))):
        ax = plot_grasp_view(
            fig.add_subplot(1, 2, k + 1), points, demonstrated, grasp, boxes, view, starts
        )
        ax.set_title(name)
    handles, labels = fig.axes[0].get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    fig.legend(unique.values(), unique.keys(), loc="outside lower center", ncols=5, fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def learn_figure(points: np.ndarray, learned: LearnedTask, title: str = "") -> Figure:
    """Fig. 6 of the paper: gripper paths with (green) and without (red, the hand itself) grasp
    adaption beside the object, in each demonstration's object frame at the start of its
    manipulation; top (x-y) and side (x-z) views."""
    frames = learned.object_frames
    adapted = [f.inv() @ r.tcp for f, r in zip(frames, learned.robot, strict=True)]
    unadapted = [
        f.inv() @ d.result.hand.poses for f, d in zip(frames, learned.demonstrations, strict=True)
    ]
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 5), layout="constrained")
    for k, ((a, b), name) in enumerate((((0, 1), "top view"), ((0, 2), "side view"))):
        ax = fig.add_subplot(1, 2, k + 1)
        ax.plot(points[:, a], points[:, b], ".", ms=1, color="tab:blue", alpha=0.15, label="object")
        for i, (good, bad) in enumerate(zip(adapted, unadapted, strict=True)):
            for path, color, label in (
                (good, "tab:green", "with grasp adaption"),
                (bad, "tab:red", "without (the hand)"),
            ):
                p = path.translation
                ax.plot(p[:, a], p[:, b], "-", lw=1, color=color, label=label if i == 0 else None)
        ax.set_xlabel(f"{_AXES[a]} (m)")
        ax.set_ylabel(f"{_AXES[b]} (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(name)
    fig.axes[0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    return fig
