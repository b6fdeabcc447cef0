"""What every trajectory format's reader shares: its options, the rows it returns, the check
of one pose's values, and the text of a file.

A reader turns a file's text into :class:`Rows`: the poses as ``(n, 8)`` float64
``timestamp x y z qx qy qz qw`` (seconds, metres, ``quat_xyzw``), and for each pose its stamp as
the file writes it and the line it is on, so that a message can name both as the user sees them.
What is done with repeated or decreasing stamps is decided in one place for all formats
(:func:`demo2robot.io.formats.stamps.screen_stamps`), not by the readers.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from demo2robot.errors import InputError

#: the eight values of a pose row, in the order of ``Rows.data``
COLUMNS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")

#: the longest excerpt of a line a message quotes
EXCERPT = 60

_INTEGER = re.compile(r"[+-]?[0-9]+")


@dataclass(frozen=True)
class Options:
    """What a reader may need beyond the file.

    Attributes
    ----------
    times : Path, optional
        A file of stamps, one in seconds a line (KITTI's ``times.txt``), for poses without.
    rate : float, optional
        Hz: stamps ``k / rate`` for poses without.
    """

    times: Path | None = None
    rate: float | None = None


@dataclass(frozen=True)
class Rows:
    """The poses a reader found, in file order.

    Attributes
    ----------
    data : ndarray, shape (n, 8)
        ``timestamp x y z qx qy qz qw``: seconds, metres, a non-zero quaternion (any norm).
    stamps : list of str, length n
        Each stamp as ``source`` writes it (``1311868229.5760``, ``1403636579758555392``).
    lines : ndarray of int, shape (n,)
        The 1-based line of each stamp in ``source``.
    source : Path
        The file the stamps are in: the trajectory file, or the stamps file of poses without.
    """

    data: NDArray[np.float64]
    stamps: list[str]
    lines: NDArray[np.int64]
    source: Path


Reader = Callable[[str, Path, Options], Rows]
Detector = Callable[[Sequence[str]], bool]


@dataclass(frozen=True)
class Format:
    """One trajectory format.

    Attributes
    ----------
    name : str
        What ``format=`` and messages call it.
    expects : str
        What its files look like, in a few words (for the message when a file does not fit).
    detect : callable
        ``detect(lines) -> bool``: whether the file's first non-blank lines (at most
        :data:`HEAD`, comments included) are of this format.
    read : callable
        ``read(text, path, options) -> Rows``; raises :class:`InputError` naming the file and
        line of what does not fit.
    """

    name: str
    expects: str
    detect: Detector
    read: Reader


#: how many of a file's first non-blank lines the detectors see (more when the first line
#: that is not a ``#`` comment comes later, up to :data:`HEAD_COMMENTS` lines)
HEAD = 8
HEAD_COMMENTS = 1000


def head(text: str, n: int = HEAD) -> list[str]:
    """The first ``n`` non-blank lines of ``text``, stripped; more if they are all ``#``
    comments, up to the first line that is not (or :data:`HEAD_COMMENTS` lines)."""
    out: list[str] = []
    data = False
    for raw in text.splitlines():
        line = raw.strip()
        if line:
            out.append(line)
            data = data or not line.startswith("#")
            if (len(out) >= n and data) or len(out) >= max(n, HEAD_COMMENTS):
                break
    return out


def first_data_line(lines: Sequence[str]) -> str | None:
    """The first of ``lines`` that is not a ``#`` comment."""
    return next((x for x in lines if not x.startswith("#")), None)


def excerpt(line: str, width: int = EXCERPT) -> str:
    """``line`` quoted (``repr``), cut to about ``width`` characters with ``...``."""
    line = line.strip()
    return repr(line if len(line) <= width else line[: width - 3] + "...")


def is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def number(text: str, path: Path, lineno: int) -> float:
    """``text`` as a finite float.

    Raises
    ------
    InputError
        Naming the file and line: not a number, or NaN/inf.
    """
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"not a number: {text.strip()!r}", path, lineno) from None
    if not math.isfinite(v):
        raise InputError("NaN or infinite value", path, lineno)
    return v


def pose_values(fields: Sequence[str], path: Path, lineno: int) -> list[float]:
    """Fields ending in a quaternion ``qx qy qz qw`` (``x y z qx qy qz qw``, or a stamp and
    those) as floats.

    Raises
    ------
    InputError
        Naming the file and line: a value that is not a number, NaN/inf, a zero quaternion.
    """
    try:
        row = [float(f) for f in fields]
    except ValueError:
        bad = next(f for f in fields if not is_float(f))
        raise InputError(f"not a number: {bad!r}", path, lineno) from None
    if not all(math.isfinite(v) for v in row):
        raise InputError("NaN or infinite value", path, lineno)
    if sum(v * v for v in row[-4:]) < 1e-18:
        raise InputError("zero quaternion", path, lineno)
    return row


def nanoseconds(text: str, path: Path, lineno: int) -> float:
    """A stamp in integer nanoseconds (``1403636579758555392``) as seconds, rounded once.

    Raises
    ------
    InputError
        Naming the file and line: not a number, or NaN/inf.
    """
    s = text.strip()
    if _INTEGER.fullmatch(s):
        return int(s) / 10**9  # int / int: correctly rounded
    return number(s, path, lineno) * 1e-9


def header_rows(
    text: str,
    path: Path,
    columns: Callable[[list[str], int], list[int]],
    comments: bool = False,
) -> Iterator[tuple[int, list[str], list[int]]]:
    """The data rows of a comma-separated text under a header line, as ``(line number,
    fields, columns)``: the fields stripped, ``columns`` what ``columns(header, line number)``
    picked from the header's stripped fields (it raises where the header will not do). Blank
    lines are skipped, and with ``comments`` those starting with ``#``.

    Raises
    ------
    InputError
        Naming the file and line: a row of another length than the header.
    """
    reader = csv.reader(io.StringIO(text))
    width = 0
    cols: list[int] | None = None
    for fields in reader:
        lineno = reader.line_num
        if not "".join(fields).strip() or (comments and fields[0].lstrip().startswith("#")):
            continue
        fields = [f.strip() for f in fields]
        if cols is None:
            width, cols = len(fields), columns(fields, lineno)
            continue
        if len(fields) != width:
            raise InputError(f"expected {width} columns, got {len(fields)}", path, lineno)
        yield lineno, fields, cols


def rows(data: list[list[float]], stamps: list[str], lines: list[int], source: Path) -> Rows:
    """:class:`Rows` from lists (an empty file gives ``(0, 8)``)."""
    return Rows(
        np.asarray(data, dtype=np.float64).reshape(-1, 8),
        stamps,
        np.asarray(lines, dtype=np.int64),
        source,
    )


def read_text(path: Path) -> str:
    """A text file's content (a BOM from spreadsheet exports dropped).

    Raises
    ------
    InputError
        Naming the file: it cannot be read, or it is not UTF-8 text.
    """
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"not a text file (undecodable byte at offset {exc.start})", path
        ) from None
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}", path) from None
