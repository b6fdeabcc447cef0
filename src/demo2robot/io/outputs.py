"""Writing the outputs of ``demo2robot correct`` (see ``DESIGN.md``), all or nothing."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from demo2robot.errors import InputError
from demo2robot.io.tum import write_segments_csv, write_tum
from demo2robot.se3 import SE3
from demo2robot.trajectory import Trajectory


@contextmanager
def atomic_directory(out: str | Path) -> Iterator[Path]:
    """Yield a fresh temporary directory that replaces ``out`` when the block succeeds.

    On an exception ``out`` is left exactly as it was and the temporary directory is removed.
    An existing ``out`` must be a directory; its previous contents are replaced as a whole.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError("output exists and is not a directory", out)
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    except OSError as exc:
        raise InputError(f"cannot create output directory: {exc.strerror}", out) from None
    try:
        yield tmp
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def grasp_record(grasp: SE3) -> dict[str, list[float]]:
    """``{"position": [x, y, z], "quaternion_xyzw": [...]}`` of a single pose."""
    return {
        "position": [float(v) for v in grasp.translation[0]],
        "quaternion_xyzw": [float(v) for v in grasp.quat_xyzw[0]],
    }


def write_grasp_json(path: str | Path, record: dict[str, Any]) -> None:
    """Write a JSON object with a trailing newline."""
    Path(path).write_text(json.dumps(record, indent=2) + "\n")


def write_correction(
    folder: Path,
    hand: Trajectory,
    obj: Trajectory,
    labels: np.ndarray,
    grasps: SE3,
    segment_times: list[tuple[float, float]],
    extra: dict[str, Any] | None = None,
) -> None:
    """Write ``hand.tum``, ``object.tum``, ``segments.csv`` and ``grasp.json`` into ``folder``.

    Parameters
    ----------
    folder : Path
        An existing (normally temporary, see :func:`atomic_directory`) directory.
    hand, obj : Trajectory
        Corrected trajectories on one timeline, with the observed masks of the input.
    labels : ndarray of str, shape (n,)
    grasps : SE3, length k >= 1
        ``T_object_hand`` per manipulation segment.
    segment_times : list of (start, end)
        Stamps of the manipulation segments.
    extra : dict, optional
        More keys for ``grasp.json``.
    """
    write_tum(folder / "hand.tum", hand, "corrected hand: timestamp tx ty tz qx qy qz qw")
    write_tum(folder / "object.tum", obj, "corrected object: timestamp tx ty tz qx qy qz qw")
    write_segments_csv(
        folder / "segments.csv", hand.timestamps, labels, hand.observed, obj.observed
    )
    record: dict[str, Any] = grasp_record(grasps[0])
    record["segments"] = [
        {"start": float(a), "end": float(b), **grasp_record(grasps[i])}
        for i, (a, b) in enumerate(segment_times)
    ]
    record.update(extra or {})
    write_grasp_json(folder / "grasp.json", record)
