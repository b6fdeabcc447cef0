"""Offscreen snapshots of MuJoCo scenes (pictures like the paper's Fig. 5).

MuJoCo picks its OpenGL backend once, when ``mujoco`` is first imported, from the environment
variable ``MUJOCO_GL``; setting the variable later has no effect. Without a display the default
(GLFW) cannot create a context: set ``MUJOCO_GL=egl`` (or ``osmesa`` where OSMesa is installed)
*before* anything imports ``mujoco``, e.g. in the shell or at the very top of a script or of
``conftest.py``. This module never sets it. :func:`rendering_available` tells whether a
renderer can be made in this process, and why not.

The scenes of :mod:`demo2robot.sim.physics` have no light and no floor. MuJoCo then lights them
with its headlight only; :class:`Snapshotter` brightens the headlight, adds a directional light
from above (both only in its own visual scene, the model is not changed) and paints the empty
background a plain colour.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from types import TracebackType
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_TINY_SCENE = '<mujoco><worldbody><geom type="box" size="0.1 0.1 0.1"/></worldbody></mujoco>'
_available: tuple[bool, str] | None = None


def _backend() -> str:
    """The module of the OpenGL context class mujoco chose at import (``mujoco.egl``, ...)."""
    cls = getattr(mujoco, "GLContext", None)
    return "" if cls is None else str(getattr(cls, "__module__", ""))


def _probe() -> tuple[bool, str]:
    backend = _backend()
    asked = os.environ.get("MUJOCO_GL", "")
    hint = "set MUJOCO_GL=egl (or osmesa) before mujoco is first imported"
    if not backend:
        return False, f"mujoco has no OpenGL backend (MUJOCO_GL={asked!r}); {hint}"
    if backend.endswith("glfw") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        late = f" (MUJOCO_GL={asked!r} was set after mujoco was imported)" if asked else ""
        return False, f"mujoco uses GLFW and there is no display{late}; {hint}"
    try:
        with warnings.catch_warnings():  # GLFW warns before it fails
            warnings.simplefilter("ignore")
            model = mujoco.MjModel.from_xml_string(_TINY_SCENE)
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            with mujoco.Renderer(model, 8, 8) as renderer:
                renderer.update_scene(data)
                renderer.render()
    except Exception as exc:  # any failure means: no rendering here
        lines = str(exc).strip().splitlines()
        return False, f"{type(exc).__name__}: {lines[0] if lines else 'no message'}"
    return True, ""


def rendering_available() -> tuple[bool, str]:
    """Whether an offscreen MuJoCo renderer can be created in this process.

    Tries once (a tiny scene, 8×8 pixels) and caches the answer.

    Returns
    -------
    available : bool
    reason : str
        ``""`` if available, else one line saying why not (a missing display or backend, or
        the exception MuJoCo raised).
    """
    global _available
    if _available is None:
        _available = _probe()
    return _available


def _as_rgb(color: ArrayLike, what: str) -> NDArray[np.uint8]:
    c = np.asarray(color)
    if c.shape != (3,):
        raise ValueError(f"{what} must be an RGB triple (0-255), got shape {c.shape}")
    return np.clip(c, 0, 255).astype(np.uint8)


class Snapshotter:
    """Offscreen RGB snapshots of one model from a free camera aimed at a point.

    Parameters
    ----------
    model : mujoco.MjModel
    look_at : array-like, shape (3,)
        The point the camera looks at, world frame, metres.
    distance : float, default 1.4
        Camera distance from ``look_at``, metres.
    azimuth : float, default 150.0
        Camera azimuth, **degrees** (MuJoCo's free-camera convention: about world +z, 0 looks
        along +x).
    elevation : float, default -25.0
        Camera elevation, degrees (negative looks down).
    width, height : int, default 480, 360
        Image size in pixels; at most the model's offscreen buffer (``<visual><global
        offwidth=... offheight=...>``, 640×480 by default).
    headlight : (float, float), default (0.35, 0.55)
        Ambient and diffuse intensity of MuJoCo's headlight in the snapshots (MuJoCo's own
        default, 0.1 and 0.4, leaves unlit scenes dark).
    key_light : float, default 0.35
        Diffuse intensity of an extra directional light from above (0 for none).
    background : RGB triple of int or None, default (255, 255, 255)
        Colour painted where no geom is seen (MuJoCo leaves it black); ``None`` keeps MuJoCo's.

    Raises
    ------
    ValueError
        On a bad ``look_at``, size or colour; MuJoCo's own errors (no OpenGL context: see
        :func:`rendering_available`) propagate.

    Notes
    -----
    Holds an OpenGL context: call :meth:`close` or use it as a context manager. The
    attribute ``camera`` (a ``mujoco.MjvCamera``) may be changed between captures.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        look_at: ArrayLike,
        distance: float = 1.4,
        azimuth: float = 150.0,
        elevation: float = -25.0,
        width: int = 480,
        height: int = 360,
        *,
        headlight: tuple[float, float] = (0.35, 0.55),
        key_light: float = 0.35,
        background: Sequence[int] | None = (255, 255, 255),
    ) -> None:
        target = np.asarray(look_at, dtype=np.float64)
        if target.shape != (3,) or not np.isfinite(target).all():
            raise ValueError(f"look_at must be a finite array of shape (3,), got {target!r}")
        if distance <= 0:
            raise ValueError(f"distance must be positive, got {distance!r}")
        if width < 1 or height < 1:
            raise ValueError(f"width and height must be positive, got {width}×{height}")
        self.headlight = (float(headlight[0]), float(headlight[1]))
        self.key_light = float(key_light)
        self.background = None if background is None else _as_rgb(background, "background")
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = target
        self.camera.distance = float(distance)
        self.camera.azimuth = float(azimuth)
        self.camera.elevation = float(elevation)
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height, width)

    def _light(self, scene: mujoco.MjvScene) -> None:
        """Brighten the headlight and add the key light, in the visual scene only."""
        for k in range(scene.nlight):
            light = scene.lights[k]
            if light.headlight:
                light.ambient[:] = self.headlight[0]
                light.diffuse[:] = self.headlight[1]
        if self.key_light <= 0 or scene.nlight >= len(scene.lights):
            return
        key = scene.lights[scene.nlight]
        key.id = -1
        key.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        key.pos[:] = (0.0, 0.0, 5.0)
        key.dir[:] = np.array([0.3, 0.2, -1.0]) / np.linalg.norm([0.3, 0.2, -1.0])
        key.attenuation[:] = (1.0, 0.0, 0.0)
        key.cutoff, key.exponent = 180.0, 0.0
        key.ambient[:] = 0.0
        key.diffuse[:] = self.key_light
        key.specular[:] = 0.1
        key.headlight = 0
        key.castshadow = 0
        scene.nlight += 1

    def capture(self, data: mujoco.MjData) -> NDArray[np.uint8]:
        """A snapshot of the state in ``data`` (after ``mj_forward`` or a step).

        Returns
        -------
        ndarray of uint8, shape (height, width, 3)
            RGB.
        """
        renderer = self._renderer
        if renderer is None:
            raise RuntimeError("Snapshotter is closed")
        renderer.update_scene(data, camera=self.camera)
        self._light(renderer.scene)
        image = np.array(renderer.render(), dtype=np.uint8)
        if self.background is not None:
            renderer.enable_segmentation_rendering()
            try:
                ids = renderer.render()[..., 0]
            finally:
                renderer.disable_segmentation_rendering()
            image[ids < 0] = self.background
        return image

    def close(self) -> None:
        """Free the OpenGL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> Snapshotter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def snapshot_figure(
    images: Sequence[NDArray[np.uint8]], titles: Sequence[str], suptitle: str = ""
) -> Figure:
    """Snapshots side by side, axes off.

    Parameters
    ----------
    images : sequence of ndarray, each shape (h, w, 3) or (h, w, 4)
    titles : sequence of str
        One per image.
    suptitle : str, optional
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If there is no image or the titles do not match the images one to one.
    """
    from matplotlib.figure import Figure

    if not images:
        raise ValueError("no image given")
    if len(titles) != len(images):
        raise ValueError(f"got {len(images)} images but {len(titles)} titles")
    h, w = np.asarray(images[0]).shape[:2]
    panel = 3.6
    fig = Figure(figsize=(panel * len(images), panel * h / w + 0.6), layout="constrained")
    for k, (image, name) in enumerate(zip(images, titles, strict=True)):
        ax = fig.add_subplot(1, len(images), k + 1)
        ax.imshow(image)
        ax.set_title(name)
        ax.set_axis_off()
    if suptitle:
        fig.suptitle(suptitle)
    return fig
