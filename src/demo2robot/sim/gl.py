"""Choosing MuJoCo's OpenGL backend, which must happen before ``mujoco`` is first imported."""

from __future__ import annotations

import ctypes.util
import os
import sys


def use_offscreen_gl() -> bool:
    """Ask MuJoCo for offscreen rendering through EGL, if nobody chose a backend yet, mujoco
    is not imported yet and the EGL library is installed; whether ``MUJOCO_GL`` is now set.

    MuJoCo reads ``MUJOCO_GL`` once, at its first import; without a display its default
    (GLFW) cannot render. Nothing else changes: a run without EGL simulates as before and
    skips its snapshots.
    """
    if "MUJOCO_GL" in os.environ:
        return True
    if "mujoco" in sys.modules or ctypes.util.find_library("EGL") is None:
        return False
    os.environ["MUJOCO_GL"] = "egl"
    return True
