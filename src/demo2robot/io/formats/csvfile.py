"""CSV with a header naming the eight columns ``timestamp,tx,ty,tz,qx,qy,qz,qw`` (in any order,
any case, extra columns ignored), then one pose a row; ``#`` lines are skipped (spreadsheet
exports, pandas' ``to_csv``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from demo2robot.errors import InputError
from demo2robot.io.formats.base import (
    COLUMNS,
    Format,
    Options,
    Rows,
    first_data_line,
    header_rows,
    is_float,
    pose_values,
    rows,
)


def detect(lines: Sequence[str]) -> bool:
    """The first line that is not a comment is a comma-separated header naming at least one
    of the eight columns."""
    line = first_data_line(lines)
    if line is None or "," not in line:
        return False
    names = [f.strip().lower() for f in line.split(",")]
    return not is_float(names[0]) and any(n in COLUMNS for n in names)


def read(text: str, path: Path, options: Options) -> Rows:
    """The poses of a CSV text.

    Raises
    ------
    InputError
        Naming the file and line: a header without the eight columns, a row of another
        length, a value that is not a number, NaN/inf, a zero quaternion.
    """

    def columns(header: list[str], lineno: int) -> list[int]:
        names = [f.lower() for f in header]
        missing = [c for c in COLUMNS if c not in names]
        if missing:
            raise InputError(
                f"CSV header lacks column(s) {', '.join(missing)}; expected {','.join(COLUMNS)}",
                path,
                lineno,
            )
        return [names.index(c) for c in COLUMNS]

    data: list[list[float]] = []
    stamps: list[str] = []
    lines: list[int] = []
    for lineno, fields, cols in header_rows(text, path, columns, comments=True):
        data.append(pose_values([fields[c] for c in cols], path, lineno))
        stamps.append(fields[cols[0]])
        lines.append(lineno)
    return rows(data, stamps, lines, path)


FORMAT = Format(
    name="csv",
    expects="a CSV header naming timestamp,tx,ty,tz,qx,qy,qz,qw",
    detect=detect,
    read=read,
)
