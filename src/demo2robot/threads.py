"""How many threads demo2robot's own parallel loops take: the CPUs this process may use, or
fewer inside :func:`limited` (a batch's units, which already fill the CPUs with processes)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from contextvars import ContextVar

_LIMIT: ContextVar[int | None] = ContextVar("demo2robot_threads", default=None)


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity where the OS has one, as on Linux)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def available() -> int:
    """Threads a parallel loop may take here: the innermost :func:`limited`'s, else one per
    usable CPU."""
    return _LIMIT.get() or usable_cpus()


@contextlib.contextmanager
def limited(threads: int) -> Iterator[None]:
    """Parallel loops take at most ``threads`` threads inside (in this thread and context)."""
    if threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    token = _LIMIT.set(min(threads, available()))
    try:
        yield
    finally:
        _LIMIT.reset(token)
