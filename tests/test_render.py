"""Offscreen snapshots of MuJoCo scenes.

Rendering needs ``MUJOCO_GL=egl`` (or ``osmesa``) in the environment before ``mujoco`` is first
imported; where no renderer can be made the tests that render are skipped with the reason.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from demo2robot.sim import render

_SCENE = """<mujoco>
  <worldbody>
    <geom name="box" type="box" size="0.1 0.1 0.1" pos="0 0 0"/>
  </worldbody>
</mujoco>"""


@pytest.fixture
def tiny() -> tuple[mujoco.MjModel, mujoco.MjData]:
    available, reason = render.rendering_available()
    if not available:
        pytest.skip(f"no offscreen rendering: {reason}")
    model = mujoco.MjModel.from_xml_string(_SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_rendering_available_answers_and_caches() -> None:
    answer = render.rendering_available()
    available, reason = answer
    assert isinstance(available, bool)
    assert (reason == "") == available
    assert "\n" not in reason
    assert render.rendering_available() is answer


def test_capture_is_lit_and_not_uniform(tiny: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    model, data = tiny
    with render.Snapshotter(
        model, np.zeros(3), distance=0.8, width=160, height=120, background=None
    ) as shot:
        image = shot.capture(data)
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert image.std() > 1
    box = image.max(axis=2) > 0  # MuJoCo's background is black
    assert 0.05 < box.mean() < 0.95
    assert image[box].mean() > 60  # the box is lit, not a dark silhouette


def test_capture_paints_the_background(tiny: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    model, data = tiny
    with render.Snapshotter(model, [0, 0, 0], distance=0.8, width=160, height=120) as shot:
        image = shot.capture(data)
        shot.camera.distance = 3.0  # further away: the box shrinks
        far = shot.capture(data)
    white = (image == 255).all(axis=2)
    assert 0.05 < white.mean() < 0.95
    assert image.mean() > 20 and image.std() > 1
    assert (far == 255).all(axis=2).mean() > white.mean()


def test_closed_snapshotter_refuses_to_capture(
    tiny: tuple[mujoco.MjModel, mujoco.MjData],
) -> None:
    model, data = tiny
    shot = render.Snapshotter(model, np.zeros(3), width=32, height=24)
    shot.close()
    shot.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        shot.capture(data)


@pytest.mark.parametrize("look_at", [np.zeros(2), [0.0, np.nan, 0.0]])
def test_snapshotter_rejects_a_bad_target(look_at: np.ndarray | list[float]) -> None:
    model = mujoco.MjModel.from_xml_string(_SCENE)
    with pytest.raises(ValueError, match="look_at"):
        render.Snapshotter(model, look_at)


def test_reason_names_a_late_mujoco_gl(monkeypatch: pytest.MonkeyPatch) -> None:
    """MUJOCO_GL set after mujoco chose GLFW is reported as such (only testable then)."""
    if not render._backend().endswith("glfw"):
        pytest.skip(f"mujoco uses {render._backend()!r}, not GLFW")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    available, reason = render._probe()
    assert not available
    assert "after mujoco was imported" in reason and "MUJOCO_GL=egl" in reason


def test_snapshot_figure_puts_images_in_a_row() -> None:
    images = [np.full((30, 40, 3), v, dtype=np.uint8) for v in (0, 128, 255)]
    fig = render.snapshot_figure(images, ["a", "b", "c"], suptitle="Fig. 5")
    assert len(fig.axes) == 3
    assert [ax.get_title() for ax in fig.axes] == ["a", "b", "c"]
    assert all(not ax.axison for ax in fig.axes)
    assert [ax.get_images()[0].get_array().shape for ax in fig.axes] == [(30, 40, 3)] * 3


def test_snapshot_figure_needs_one_title_per_image() -> None:
    with pytest.raises(ValueError, match="titles"):
        render.snapshot_figure([np.zeros((4, 4, 3), np.uint8)], ["a", "b"])
    with pytest.raises(ValueError, match="no image"):
        render.snapshot_figure([], [])
