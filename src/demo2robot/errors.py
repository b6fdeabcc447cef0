"""Errors that the command line turns into one line on stderr and exit code 2."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad user input: a file, a line or stamp in it, and what is wrong.

    Parameters
    ----------
    message : str
        What is wrong, in a few words.
    source : str or Path, optional
        The file (or other named input) the problem is in.
    line : int, optional
        1-based line number in ``source``.
    """

    def __init__(self, message: str, source: str | Path | None = None, line: int | None = None):
        self.message = message
        self.source = None if source is None else str(source)
        self.line = line
        where = self.source or ""
        if line is not None:
            where = f"{where}:{line}" if where else f"line {line}"
        super().__init__(f"{where}: {message}" if where else message)
