"""Read and write trajectory files and segment labels.

Written: TUM, one pose a line, ``timestamp tx ty tz qx qy qz qw`` separated by spaces, ``#``
starts a comment. Read: TUM, CSV with a header naming the same eight columns, and the formats of
datasets and tools (EuRoC, ``rostopic echo -p``, KITTI), one reader each in
:mod:`demo2robot.io.formats`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from demo2robot.errors import InputError
from demo2robot.io.formats import load
from demo2robot.io.formats.base import COLUMNS, read_text
from demo2robot.segment import LABELS
from demo2robot.trajectory import Trajectory

__all__ = [
    "COLUMNS",
    "Reading",
    "read_corrected",
    "read_segments_csv",
    "read_segments_table",
    "read_text",
    "read_trajectory",
    "write_segments_csv",
    "write_tum",
]


@dataclass(frozen=True)
class Reading:
    """How trajectory files are read (the command line's ``--format``, ``--times``,
    ``--rate``, ``--strict-stamps``, for every file a command reads): the arguments of
    :func:`read_trajectory` after the path."""

    format: str | None = None
    times: str | Path | None = None
    rate: float | None = None
    strict_stamps: bool = False

    def read(self, path: str | Path) -> Trajectory:
        """:func:`read_trajectory` of ``path`` read this way."""
        return read_trajectory(path, self.format, self.times, self.rate, self.strict_stamps)


def read_trajectory(
    path: str | Path,
    format: str | None = None,
    times: str | Path | None = None,
    rate: float | None = None,
    strict_stamps: bool = False,
) -> Trajectory:
    """Read a trajectory file: TUM, CSV, EuRoC, ``rostopic echo -p`` or KITTI (see
    :mod:`demo2robot.io.formats`), its format found from its first lines.

    Parameters
    ----------
    path : str or Path
    format : str, optional
        ``tum``, ``csv``, ``euroc``, ``rostopic`` or ``kitti``: read the file as this format
        (an error if it does not fit) instead of detecting it.
    times : str or Path, optional
        For KITTI poses, which carry no stamps: their ``times.txt`` (one stamp in seconds a
        line).
    rate : float, optional
        For KITTI poses: Hz, the k-th pose stamped ``k / rate``.
    strict_stamps : bool
        Refuse a repeated stamp as bad input. By default the later pose at a repeated stamp
        is dropped, with one warning (logged) giving how many, and the first one's line and
        stamp.

    Returns
    -------
    Trajectory
        All poses marked observed, stamps strictly increasing; ``name`` is the file's path.

    Raises
    ------
    InputError
        Naming the file and line, stamps as the file writes them: unreadable file, no format
        that fits (or not the one forced), wrong column count, a value that is not a number,
        NaN/inf, a zero quaternion, decreasing timestamps (and repeated ones under
        ``strict_stamps``), KITTI poses without times or rate, or no pose at all.
    """
    return load(path, format, times, rate, strict_stamps).trajectory


#: a TUM row: the stamp to the nanosecond, the pose to 9 significant digits
_ROW = "%.9f" + " %.9g" * 7 + "\n"


#: rows formatted by one ``%`` at a time (:func:`_format_rows`)
_CHUNK_ROWS = 4096


def _format_rows(row: str, values: Sequence[object], width: int) -> Iterable[str]:
    """The rows of ``values`` (``width`` values a row, row after row) formatted by ``row``,
    a block of rows per ``%``: three times faster than one per row."""
    step = _CHUNK_ROWS * width
    for start in range(0, len(values), step):
        block = tuple(values[start : start + step])
        yield (row * (len(block) // width)) % block


def write_tum(path: str | Path, trajectory: Trajectory, header: str | None = None) -> None:
    """Write a trajectory as a TUM file (``timestamp tx ty tz qx qy qz qw``, ``#`` header)."""
    with open(path, "w") as fh:
        fh.write(f"# {header}\n" if header else "# timestamp tx ty tz qx qy qz qw\n")
        fh.writelines(_format_rows(_ROW, trajectory.as_array().ravel().tolist(), 8))


def write_segments_csv(
    path: str | Path,
    timestamps: np.ndarray,
    labels: Sequence[str] | np.ndarray,
    hand_observed: np.ndarray,
    object_observed: np.ndarray,
) -> None:
    """Write ``timestamp,segment,hand_observed,object_observed`` with one row per stamp."""
    columns = [
        np.asarray(timestamps, float).tolist(),
        [str(s) for s in labels],
        np.asarray(hand_observed, bool).astype(int).tolist(),
        np.asarray(object_observed, bool).astype(int).tolist(),
    ]
    values = [v for r in zip(*columns, strict=True) for v in r]
    with open(path, "w", newline="") as fh:
        fh.write("timestamp,segment,hand_observed,object_observed\n")
        fh.writelines(_format_rows("%.9f,%s,%d,%d\n", values, 4))


def read_segments_csv(path: str | Path) -> tuple[np.ndarray, list[str]]:
    """Read ``segments.csv`` as written by :func:`write_segments_csv`.

    Returns
    -------
    timestamps : ndarray, shape (n,)
    labels : list of str
        ``reach``, ``manipulation`` or ``retreat``.

    Raises
    ------
    InputError
        Naming the file and line: unreadable, no ``timestamp`` and ``segment`` columns, a stamp
        that is not a number or not increasing, an unknown label, or no rows.
    """
    stamps, labels, _ = read_segments_table(path)
    return stamps, labels


def read_segments_table(
    path: str | Path, columns: Mapping[str, Sequence[str]] | None = None
) -> tuple[np.ndarray, list[str], dict[str, list[str]]]:
    """:func:`read_segments_csv` that also reads the ``columns`` given, each value one of
    the words allowed for its column; their values by column.

    Raises
    ------
    InputError
        As :func:`read_segments_csv`, and naming the file and line for a missing column or
        a value not allowed.
    """
    path = Path(path)
    wanted = columns or {}
    text = read_text(path)
    reader = csv.reader(io.StringIO(text))
    header = [h.strip() for h in next(reader, [])]
    if "timestamp" not in header or "segment" not in header:
        raise InputError("expected a header with timestamp and segment columns", path, 1)
    for name in wanted:
        if name not in header:
            raise InputError(f"expected a {name} column", path, 1)
    it, iseg = header.index("timestamp"), header.index("segment")
    stamps: list[float] = []
    labels: list[str] = []
    values: dict[str, list[str]] = {name: [] for name in wanted}
    for lineno, row in enumerate(reader, start=2):
        if not row or not "".join(row).strip():
            continue
        if len(row) != len(header):
            raise InputError(f"expected {len(header)} columns, got {len(row)}", path, lineno)
        try:
            t = float(row[it])
        except ValueError:
            raise InputError(f"not a number: {row[it]!r}", path, lineno) from None
        if not math.isfinite(t) or (stamps and t <= stamps[-1]):
            raise InputError(f"timestamp {row[it]!r} is not finite and increasing", path, lineno)
        label = row[iseg].strip()
        if label not in LABELS:
            expected = ", ".join(LABELS)
            raise InputError(f"unknown segment {label!r} (expected {expected})", path, lineno)
        for name, allowed in wanted.items():
            value = row[header.index(name)].strip()
            if value not in allowed:
                words = " or ".join(allowed)
                raise InputError(f"{name} must be {words}, got {value!r}", path, lineno)
            values[name].append(value)
        stamps.append(t)
        labels.append(label)
    if not stamps:
        raise InputError("no rows", path)
    return np.asarray(stamps), labels, values


def read_corrected(folder: str | Path) -> tuple[Trajectory, Trajectory, list[str]]:
    """Read the output folder of ``demo2robot correct``: hand, object and segment labels, all
    on one timeline.

    Raises
    ------
    InputError
        If a file is missing or bad, or the three files do not share their timestamps.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder (expected the output of demo2robot correct)", folder)
    for name in ("hand.tum", "object.tum", "segments.csv"):
        if not (folder / name).is_file():
            raise InputError(f"missing {name} (expected the output of demo2robot correct)", folder)
    hand = read_trajectory(folder / "hand.tum")
    obj = read_trajectory(folder / "object.tum")
    stamps, labels = read_segments_csv(folder / "segments.csv")
    for name, t in (("object.tum", obj.timestamps), ("segments.csv", stamps)):
        if len(t) != len(hand.timestamps) or not np.allclose(t, hand.timestamps, rtol=0, atol=1e-6):
            raise InputError(f"{name} is not on the timeline of hand.tum", folder)
    return hand, obj, labels
