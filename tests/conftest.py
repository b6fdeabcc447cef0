"""Test configuration: no per-example deadline (CI machines are shared and noisy)."""

from hypothesis import settings

settings.register_profile("demo2robot", deadline=None)
settings.load_profile("demo2robot")
