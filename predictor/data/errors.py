"""Turn the data layer's input errors into one clear line at the command line."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from .hbs import ChecksumMismatch, DatasetNotFound
from .io import DataError

#: errors that mean "the input is wrong or missing", with a message that says what to do
USER_ERRORS: tuple[type[Exception], ...] = (DataError, DatasetNotFound, ChecksumMismatch)


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Inside a command-line entry point: a missing dataset, a failed checksum or a malformed file
    ends the program with ``error: <message>`` (exit status 1) instead of a traceback."""
    try:
        yield
    except USER_ERRORS as exc:
        raise SystemExit(f"error: {exc}") from None
