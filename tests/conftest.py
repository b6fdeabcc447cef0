"""Test configuration: no per-example deadline (CI machines are shared and noisy), and MuJoCo's
offscreen rendering (EGL) where it is installed, chosen before any test imports mujoco."""

from hypothesis import settings

from demo2robot.sim.gl import use_offscreen_gl

use_offscreen_gl()

settings.register_profile("demo2robot", deadline=None)
settings.load_profile("demo2robot")
