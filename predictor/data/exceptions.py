"""The data layer's exceptions: every one carries a one-line message that says what to do."""

from __future__ import annotations

import os


class DataError(ValueError):
    """A problem with input data, located by file (or dataset), 1-based line and column."""

    def __init__(self, path: str | os.PathLike, message: str, *, line: int | None = None, column: str | None = None):
        self.path = str(path)
        self.line = line
        self.column = column
        where = self.path
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {message}")


class RateMismatch(DataError):
    """Data at another frame rate than the one asked for; the message says how to resample.

    Attributes:
        data_hz: the data's rate (frames per second).
        expected_hz: the rate it was checked against.
    """

    def __init__(self, source: str, message: str, *, data_hz: float, expected_hz: float):
        self.data_hz = float(data_hz)
        self.expected_hz = float(expected_hz)
        super().__init__(source, message)
