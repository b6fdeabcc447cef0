"""``rostopic echo -p`` of a stamped pose topic (ROS 1): a CSV whose header is ``%time`` and the
message's fields::

    %time,field.header.seq,field.header.stamp,field.header.frame_id,field.pose.position.x,...,field.pose.orientation.w

A pose's stamp is its header stamp (``field.header.stamp``, integer nanoseconds), not ``%time``
(when ``rostopic`` received it). ``geometry_msgs/PoseStamped`` is read, and so are
``PoseWithCovarianceStamped`` and ``nav_msgs/Odometry`` (``field.pose.pose.position.x``, ...) and
``TransformStamped`` (``field.transform.translation.x``, ...): the first position (translation)
and orientation (rotation) columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from demo2robot.errors import InputError
from demo2robot.io.formats.base import (
    Format,
    Options,
    Rows,
    header_rows,
    nanoseconds,
    pose_values,
    rows,
)

STAMP = "field.header.stamp"


def detect(lines: Sequence[str]) -> bool:
    """The first line is ``%time,field....``."""
    return bool(lines) and lines[0].startswith("%time") and ",field." in lines[0]


def _prefix(names: Sequence[str], ends: Sequence[str]) -> str | None:
    """The prefix of the first column ending in one of ``ends`` (``field.pose.position.``)."""
    for name in names:
        for end in ends:
            if name.endswith(end):
                return name[:-1]
    return None


def _pose_columns(names: list[str], path: Path, lineno: int) -> list[int]:
    """The columns of ``header.stamp x y z qx qy qz qw``."""
    if STAMP not in names:
        raise InputError(
            f"no {STAMP} column: the topic's messages carry no header stamp "
            "(echo a stamped pose topic)",
            path,
            lineno,
        )
    position = _prefix(names, (".position.x", ".translation.x"))
    orientation = _prefix(names, (".orientation.x", ".rotation.x"))
    if position is None or orientation is None:
        raise InputError(
            "no position and orientation columns (field.pose.position.x, ..., "
            "field.pose.orientation.w): not a pose topic",
            path,
            lineno,
        )
    wanted = [STAMP, *(position + a for a in "xyz"), *(orientation + a for a in "xyzw")]
    missing = [w for w in wanted if w not in names]
    if missing:
        raise InputError(f"no column {missing[0]}", path, lineno)
    return [names.index(w) for w in wanted]


def read(text: str, path: Path, options: Options) -> Rows:
    """The poses of a ``rostopic echo -p`` CSV, at their header stamps.

    Raises
    ------
    InputError
        Naming the file and line: no ``%time,field...`` header, no header stamp or pose
        columns, a row of another length, a value that is not a number, NaN/inf, a zero
        quaternion.
    """

    def columns(header: list[str], lineno: int) -> list[int]:
        if not header[0].startswith("%time"):
            raise InputError(
                "expected the header of rostopic echo -p: %time,field.header.seq,...",
                path,
                lineno,
            )
        return _pose_columns(header, path, lineno)

    data: list[list[float]] = []
    stamps: list[str] = []
    lines: list[int] = []
    for lineno, fields, cols in header_rows(text, path, columns):
        t = nanoseconds(fields[cols[0]], path, lineno)
        data.append([t, *pose_values([fields[c] for c in cols[1:]], path, lineno)])
        stamps.append(fields[cols[0]])
        lines.append(lineno)
    return rows(data, stamps, lines, path)


FORMAT = Format(
    name="rostopic",
    expects="rostopic echo -p CSV of a stamped pose topic: '%time,field.header.seq,...'",
    detect=detect,
    read=read,
)
