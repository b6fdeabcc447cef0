"""The line every benchmark prints first: which machine and which libraries produced its
figures."""

from __future__ import annotations

import importlib.metadata
import os
import platform


def machine(*packages: str) -> str:
    """``platform | CPUs (usable) | Python | each package's version | thread settings``."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 0
    versions = "".join(f" | {pkg} {importlib.metadata.version(pkg)}" for pkg in packages)
    threads = ", ".join(
        f"{v}={os.environ[v]}"
        for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
        if v in os.environ
    )
    return (
        f"{platform.platform()} | {platform.machine()} {platform.processor() or ''}".rstrip()
        + f" | {os.cpu_count()} CPUs ({usable} usable) | Python {platform.python_version()}"
        + versions
        + (f" | {threads}" if threads else "")
    )
