"""Figures. Every function draws into the axes it is given and returns them."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from demo2robot.se3 import SE3
from demo2robot.segment import Segmentation
from demo2robot.trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from demo2robot.pipeline import CorrectedDemonstration, LearnedTask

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


# -- Fig. 2: raw, interpolated and corrected trajectories, top view --------------------------------


def filled_stretches(trajectory: Trajectory, gap_factor: float = 1.5) -> list[slice]:
    """The stretches of a time-matched trajectory that were filled in across a real gap.

    On the matched timeline (the union of both streams' stamps) about every other stamp of a
    stream is unobserved: a pose interpolated between two neighbouring observations. Those are
    not gaps. A run of unobserved stamps is a *filled stretch* when the observed stamps that
    bracket it lie more than ``gap_factor`` times the median interval between observations
    apart (at the timeline's ends the run's own first or last stamp stands in for the missing
    bracket).

    Parameters
    ----------
    trajectory : Trajectory
        Time-matched, with its ``observed`` mask.
    gap_factor : float, default 1.5
        How many typical observation intervals a gap must span.

    Returns
    -------
    list of slice
        Index ranges in time order, each from the observed stamp before the run to the observed
        stamp after it, both included where they exist; the unobserved stamps of a stretch are
        ``~trajectory.observed[s]``. All stamps, if none is observed.
    """
    from demo2robot.segment import runs

    n = len(trajectory)
    obs = trajectory.observed
    t = trajectory.timestamps
    observed_t = t[obs]
    if len(observed_t) == 0:
        return [slice(0, n)] if n else []
    typical = float(np.median(np.diff(observed_t))) if len(observed_t) > 1 else np.inf
    out = []
    for a, b in runs(~obs):
        lo, hi = max(a - 1, 0), min(b, n - 1)
        if t[hi] - t[lo] > gap_factor * typical:
            out.append(slice(lo, hi + 1))
    return out


def _split_filled(
    xy: np.ndarray, observed: np.ndarray, stretches: list[slice]
) -> tuple[np.ndarray, np.ndarray]:
    """``xy`` (n, 2) as a solid polyline with the stretches' unobserved points cut out (NaN),
    and the stretches themselves as one polyline of pieces separated by NaN rows."""
    solid = np.array(xy, dtype=np.float64)
    pieces = []
    for s in stretches:
        solid[s][~observed[s]] = np.nan
        pieces += [xy[s], np.full((1, 2), np.nan)]
    dashed = np.concatenate(pieces[:-1]) if pieces else np.empty((0, 2))
    return solid, dashed


def _mark_manipulation(ax: Axes, xy: np.ndarray, slices: list[slice], dots: bool = False) -> None:
    """A wide translucent green band under the path ``xy`` (n, 2) over each slice (or, with
    ``dots``, a green halo around each sample there, so that no path is drawn across gaps)."""
    for k, s in enumerate(slices):
        ax.plot(
            xy[s, 0],
            xy[s, 1],
            "o" if dots else "-",
            ms=6,
            lw=7,
            mew=0,
            color="tab:green",
            alpha=0.25,
            solid_capstyle="round",
            zorder=1,
            label="manipulation" if k == 0 else None,
        )


def _samples_in(timestamps: np.ndarray, t: np.ndarray, slices: list[slice]) -> list[slice]:
    """The index ranges of ``timestamps`` inside the spans ``t[s.start]..t[s.stop - 1]``."""
    return [
        slice(
            int(np.searchsorted(timestamps, t[s.start], side="left")),
            int(np.searchsorted(timestamps, t[s.stop - 1], side="right")),
        )
        for s in slices
    ]


def _common_limits(
    xys: list[np.ndarray], pad: float = 0.05, min_span: float = 0.02
) -> tuple[tuple[float, float], tuple[float, float]]:
    """x and y limits holding every point of ``xys`` (each (n, 2), NaN ignored), padded."""
    pts = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in xys])
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return (0.0, 1.0), (0.0, 1.0)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    margin = pad * max(float((hi - lo).max()), min_span)
    return (
        (float(lo[0] - margin), float(hi[0] + margin)),
        (float(lo[1] - margin), float(hi[1] + margin)),
    )


def trajectories_figure(
    demo: CorrectedDemonstration,
    truth_hand: Trajectory | None = None,
    title: str = "",
    *,
    gap_factor: float = 1.5,
) -> Figure:
    """Fig. 2 of the paper: one demonstration seen from above (world x, y), in three panels
    with the same limits and equal aspect.

    (a) *raw*: the raw hand and object samples as dots; (b) *interpolated*: the time-matched
    trajectories as lines, solid where observed and dashed across the stretches that were
    filled in (:func:`filled_stretches`); (c) *corrected*: the corrected trajectories. Hand red,
    object blue; the hand's manipulation segments are marked in green (a band along the
    path, halos around the raw samples).

    Parameters
    ----------
    demo : CorrectedDemonstration
    truth_hand : Trajectory, optional
        Ground-truth hand path, drawn thin grey in (b) and (c).
    title : str, optional
        The figure's title.
    gap_factor : float, default 1.5
        Passed to :func:`filled_stretches`.

    Returns
    -------
    matplotlib.figure.Figure
        Axes ``raw``, ``interpolated``, ``corrected`` in that order. The filled stretches of a
        stream are one line labelled ``"<hand|object> filled (not observed)"``, its observed
        parts one line labelled ``"<hand|object> interpolated"``.
    """
    from matplotlib.figure import Figure

    i, j = 0, 1
    fig = Figure(figsize=(15, 5.6), layout="constrained")
    first = fig.add_subplot(1, 3, 1)
    axes = [first, *(fig.add_subplot(1, 3, k, sharex=first, sharey=first) for k in (2, 3))]
    t = demo.hand.timestamps
    manipulation = demo.segmentation.manipulation_slices
    drawn: list[np.ndarray] = []
    streams = (
        ("hand", "tab:red", demo.raw_hand, demo.hand, demo.result.hand),
        ("object", "tab:blue", demo.raw_object, demo.obj, demo.result.obj),
    )
    raw_ax, matched_ax, corrected_ax = axes
    for name, color, raw, matched, corrected in streams:
        raw_xy = raw.positions[:, [i, j]]
        matched_xy = matched.positions[:, [i, j]]
        corrected_xy = corrected.positions[:, [i, j]]
        drawn += [raw_xy, matched_xy, corrected_xy]
        if name == "hand":
            _mark_manipulation(
                raw_ax, raw_xy, _samples_in(raw.timestamps, t, manipulation), dots=True
            )
            _mark_manipulation(matched_ax, matched_xy, manipulation)
            _mark_manipulation(corrected_ax, corrected_xy, manipulation)
        raw_ax.plot(*raw_xy.T, ".", ms=2.5, color=color, label=f"{name} raw")
        solid, dashed = _split_filled(
            matched_xy, matched.observed, filled_stretches(matched, gap_factor)
        )
        matched_ax.plot(*solid.T, "-", lw=1.2, color=color, label=f"{name} interpolated")
        matched_ax.plot(
            *dashed.T, "--", lw=1.6, color=color, alpha=0.7, label=f"{name} filled (not observed)"
        )
        corrected_ax.plot(*corrected_xy.T, "-", lw=1.2, color=color, label=f"{name} corrected")
    if truth_hand is not None:
        truth_xy = truth_hand.positions[:, [i, j]]
        drawn.append(truth_xy)
        for ax in (matched_ax, corrected_ax):
            ax.plot(*truth_xy.T, "-", lw=0.7, color="0.55", zorder=1.5, label="hand truth")
    xlim, ylim = _common_limits(drawn)
    for ax, name in zip(axes, ("(a) raw", "(b) interpolated", "(c) corrected"), strict=True):
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{_AXES[i]} (m)")
        ax.set_title(name)
    raw_ax.set_ylabel(f"{_AXES[j]} (m)")
    for ax in axes[1:]:
        ax.tick_params(labelleft=False)
    handles: dict[str, Artist] = {}
    for ax in (matched_ax, corrected_ax, raw_ax):  # the band, not the halo, as manipulation's
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    fig.legend(
        list(handles.values()), list(handles), loc="outside lower center", ncols=5, fontsize=8
    )
    if title:
        fig.suptitle(title)
    return fig


# -- Fig. 7: execution error along the path --------------------------------------------------------

#: fixed colours of the methods compared in :func:`execution_error_figure`
METHOD_COLORS = {"corrected": "tab:green", "interpolated": "tab:red"}


def _error_curve(s: np.ndarray, error_mm: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``s`` (k,) and ``error_mm`` (k,) or (runs, k) as float arrays, the error as (runs, k)."""
    s = np.asarray(s, dtype=np.float64)
    e = np.asarray(error_mm, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"{where}: s must have shape (k,), got {s.shape}")
    if e.ndim not in (1, 2) or e.shape[-1] != len(s) or e.size == 0:
        raise ValueError(
            f"{where}: error_mm must have shape ({len(s)},) or (runs, {len(s)}), got {e.shape}"
        )
    return s, e.reshape(-1, len(s))


def plot_execution_error(
    ax: Axes, methods: dict[str, tuple[np.ndarray, np.ndarray]], title: str = ""
) -> Axes:
    """Execution error along the normalised path, one line per method (one panel of Fig. 7).

    Parameters
    ----------
    ax : matplotlib Axes
    methods : dict of str to (ndarray, ndarray)
        Per method ``(s, error_mm)``: ``s`` shape (k,), the normalised path length in [0, 1];
        ``error_mm`` shape (k,), or (runs, k) for several runs, drawn as their mean with a light
        min-max band. ``corrected`` is green and ``interpolated`` red (:data:`METHOD_COLORS`),
        other methods take the axes' colour cycle.
    title : str, optional

    Raises
    ------
    ValueError
        If an array has the wrong shape.
    """
    for method, (s_in, e_in) in methods.items():
        s, e = _error_curve(s_in, e_in, f"{title or 'curves'}/{method}")
        (line,) = ax.plot(
            s, e.mean(axis=0), "-", lw=1.4, color=METHOD_COLORS.get(method), label=method
        )
        if np.ndim(e_in) == 2:
            ax.fill_between(
                s, e.min(axis=0), e.max(axis=0), color=line.get_color(), alpha=0.2, lw=0
            )
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("normalised path length")
    ax.set_ylabel("execution error (mm)")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="best")
    return ax


def execution_error_figure(
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], title: str = ""
) -> Figure:
    """Fig. 7 of the paper: the execution error along the path, one panel per task.

    Parameters
    ----------
    curves : dict of str to dict of str to (ndarray, ndarray)
        ``curves[task][method] = (s, error_mm)`` as in :func:`plot_execution_error`; panels in
        the order of the tasks, titled by them.
    title : str, optional
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If ``curves`` is empty or an array has the wrong shape.
    """
    from matplotlib.figure import Figure

    if not curves:
        raise ValueError("curves is empty: expected at least one task")
    fig = Figure(figsize=(4.6 * len(curves), 3.8), layout="constrained")
    for k, (task, methods) in enumerate(curves.items()):
        plot_execution_error(fig.add_subplot(1, len(curves), k + 1), methods, task)
    if title:
        fig.suptitle(title)
    return fig
