"""Figures of the experiment report: Fig. 2 (trajectories) and Fig. 7 (execution error)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.lines import Line2D

from demo2robot import plots
from demo2robot.pipeline import CorrectedDemonstration, correct_trajectories
from demo2robot.sim import Demonstration, simulate
from demo2robot.trajectory import Trajectory


@pytest.fixture(scope="module")
def door() -> tuple[Demonstration, CorrectedDemonstration]:
    sim = simulate("door", 0, hand_gap_in_manipulation=0.8)
    return sim, correct_trajectories(sim.hand, sim.object)


def _line(ax: Axes, label: str) -> Line2D:
    found = [line for line in ax.get_lines() if line.get_label() == label]
    assert len(found) == 1, f"expected one line labelled {label!r}, got {len(found)}"
    return found[0]


def _xy(line: Line2D) -> np.ndarray:
    return np.column_stack([np.asarray(line.get_xdata()), np.asarray(line.get_ydata())])


# -- filled_stretches --------------------------------------------------------------------------


def test_filled_stretches_ignores_interleaving_and_finds_gaps() -> None:
    t = np.arange(60) * 0.02  # the matched timeline, the stream seen at every other stamp
    observed = np.ones(60, dtype=bool)
    observed[1::2] = False  # the other stream's stamps: single, inside the usual cadence
    observed[20:35] = False  # a real gap: no observation from stamp 18 to stamp 36
    observed[50:] = False  # the stream ends early: its last observation is stamp 48
    traj = Trajectory(t, np.zeros((60, 3)), np.tile([0, 0, 0, 1.0], (60, 1)), observed)
    stretches = plots.filled_stretches(traj)
    assert [(s.start, s.stop) for s in stretches] == [(18, 37), (48, 60)]
    assert plots.filled_stretches(traj, gap_factor=100.0) == []


def test_filled_stretches_with_nothing_observed() -> None:
    traj = Trajectory(
        np.arange(3.0), np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (3, 1)), np.zeros(3, bool)
    )
    assert plots.filled_stretches(traj) == [slice(0, 3)]


# -- Fig. 2 ------------------------------------------------------------------------------------


def test_trajectories_figure_panels_share_limits_and_aspect(
    door: tuple[Demonstration, CorrectedDemonstration], tmp_path: Path
) -> None:
    sim, demo = door
    fig = plots.trajectories_figure(demo, sim.truth_hand, title="door")
    assert len(fig.axes) == 3
    assert [ax.get_title() for ax in fig.axes] == ["(a) raw", "(b) interpolated", "(c) corrected"]
    xlim, ylim = fig.axes[0].get_xlim(), fig.axes[0].get_ylim()
    for ax in fig.axes:
        assert ax.get_xlim() == pytest.approx(xlim)
        assert ax.get_ylim() == pytest.approx(ylim)
        assert ax.get_aspect() == 1.0
    # every drawn point lies inside the common limits
    for ax in fig.axes:
        for line in ax.get_lines():
            xy = _xy(line)
            xy = xy[np.isfinite(xy).all(axis=1)]
            assert (xy[:, 0] >= xlim[0]).all() and (xy[:, 0] <= xlim[1]).all()
            assert (xy[:, 1] >= ylim[0]).all() and (xy[:, 1] <= ylim[1]).all()
    out = tmp_path / "fig2.png"
    fig.savefig(out, dpi=40)
    assert out.stat().st_size > 1000


def test_trajectories_figure_panels_show_their_data(
    door: tuple[Demonstration, CorrectedDemonstration],
) -> None:
    sim, demo = door
    raw_ax, matched_ax, corrected_ax = plots.trajectories_figure(demo, sim.truth_hand).axes
    np.testing.assert_array_equal(_xy(_line(raw_ax, "hand raw")), demo.raw_hand.positions[:, :2])
    np.testing.assert_array_equal(
        _xy(_line(raw_ax, "object raw")), demo.raw_object.positions[:, :2]
    )
    np.testing.assert_array_equal(
        _xy(_line(corrected_ax, "hand corrected")), demo.result.hand.positions[:, :2]
    )
    np.testing.assert_array_equal(
        _xy(_line(corrected_ax, "object corrected")), demo.result.obj.positions[:, :2]
    )
    for ax in (matched_ax, corrected_ax):
        truth = _line(ax, "hand truth")
        np.testing.assert_array_equal(_xy(truth), sim.truth_hand.positions[:, :2])
        assert to_rgba(truth.get_color())[:3] == pytest.approx((0.55, 0.55, 0.55))
    assert "hand truth" not in [line.get_label() for line in raw_ax.get_lines()]
    assert "manipulation" in [line.get_label() for line in matched_ax.get_lines()]


def test_trajectories_figure_draws_filled_stretches_apart(
    door: tuple[Demonstration, CorrectedDemonstration],
) -> None:
    """The forced 0.8 s hand gap is dashed; the solid line leaves out exactly the unobserved
    stamps of the filled stretches, the dashed line holds exactly those stretches."""
    _, demo = door
    matched_ax = plots.trajectories_figure(demo).axes[1]
    for name, traj in (("hand", demo.hand), ("object", demo.obj)):
        stretches = plots.filled_stretches(traj)
        filled = np.zeros(len(traj), dtype=bool)
        for s in stretches:
            filled[s] = ~traj.observed[s]
        assert filled.any() and not (filled & traj.observed).any()
        solid = _line(matched_ax, f"{name} interpolated")
        np.testing.assert_array_equal(np.isnan(_xy(solid)).any(axis=1), filled)
        np.testing.assert_array_equal(_xy(solid)[~filled], traj.positions[~filled, :2])
        dashed = _line(matched_ax, f"{name} filled (not observed)")
        assert dashed.get_linestyle() == "--" and solid.get_linestyle() == "-"
        xy = _xy(dashed)
        pieces = np.concatenate([traj.positions[s, :2] for s in stretches])
        np.testing.assert_array_equal(xy[np.isfinite(xy).all(axis=1)], pieces)
    # the forced gap, centred in the manipulation, is one of the hand's stretches
    t = demo.hand.timestamps
    spans = [t[s.stop - 1] - t[s.start] for s in plots.filled_stretches(demo.hand)]
    assert max(spans) > 0.75


# -- Fig. 7 ------------------------------------------------------------------------------------


def _curves() -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    rng = np.random.default_rng(0)
    s = np.linspace(0.0, 1.0, 30)
    return {
        "door": {"corrected": (s, 3 + rng.random((4, 30))), "interpolated": (s, 9 + s)},
        "drawer": {"corrected": (s, 2 + s), "interpolated": (s, 8 + rng.random((4, 30)))},
        "slide": {"corrected": (s, 1 + s), "interpolated": (s, 5 + s), "other": (s, 4 + s)},
    }


def test_execution_error_figure_one_panel_per_task_one_line_per_method() -> None:
    curves = _curves()
    fig = plots.execution_error_figure(curves, title="Fig. 7")
    assert len(fig.axes) == len(curves)
    for ax, (task, methods) in zip(fig.axes, curves.items(), strict=True):
        assert ax.get_title() == task
        assert [line.get_label() for line in ax.get_lines()] == list(methods)
        assert ax.get_ylabel() == "execution error (mm)"
        assert ax.get_xlabel() == "normalised path length"
        colours = {line.get_label(): to_rgba(line.get_color()) for line in ax.get_lines()}
        assert colours["corrected"] == to_rgba("tab:green")
        assert colours["interpolated"] == to_rgba("tab:red")


def test_execution_error_figure_mean_line_and_band_for_runs() -> None:
    curves = _curves()
    fig = plots.execution_error_figure(curves)
    door, _, slide = fig.axes
    runs = curves["door"]["corrected"][1]
    np.testing.assert_allclose(_line(door, "corrected").get_ydata(), runs.mean(axis=0))
    bands = [c for c in door.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 1  # the 2-D corrected curve only
    corners = np.concatenate([p.vertices for p in bands[0].get_paths()])
    assert corners[:, 1].min() == pytest.approx(runs.min())
    assert corners[:, 1].max() == pytest.approx(runs.max())
    assert not slide.collections  # 1-D curves only: no band


@pytest.mark.parametrize(
    "s, error",
    [
        (np.linspace(0, 1, 5), np.zeros(4)),
        (np.linspace(0, 1, 5), np.zeros((2, 4))),
        (np.zeros((5, 1)), np.zeros(5)),
        (np.linspace(0, 1, 5), np.zeros((2, 2, 5))),
    ],
)
def test_execution_error_figure_rejects_bad_shapes(s: np.ndarray, error: np.ndarray) -> None:
    with pytest.raises(ValueError, match="door/corrected"):
        plots.execution_error_figure({"door": {"corrected": (s, error)}})


def test_execution_error_figure_rejects_no_task() -> None:
    with pytest.raises(ValueError, match="empty"):
        plots.execution_error_figure({})
