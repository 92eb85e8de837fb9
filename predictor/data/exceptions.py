"""The data layer's exceptions: every one carries a one-line message that says what to do."""

from __future__ import annotations

import difflib
import os
import re
from typing import Sequence


def did_you_mean(word: str, options: Sequence[str]) -> str:
    """``" (did you mean 'x'?)"`` for the option closest to ``word``, or ``""``.

    Case and zero-padding of numbers are ignored first (``intersection_2`` -> ``intersection_02``),
    then the closest spelling, then an option that starts with ``word``."""
    word = str(word)
    options = [str(o) for o in options]

    def norm(s: str) -> str:
        return re.sub(r"\d+", lambda m: str(int(m.group())), s.strip().lower())

    same = [o for o in options if norm(o) == norm(word)]
    near = same or difflib.get_close_matches(word, options, n=1) or [o for o in options if word and o.startswith(word)]
    return f" (did you mean {near[0]!r}?)" if near else ""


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
