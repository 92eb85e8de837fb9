"""User mistakes at the agents' command lines: one line ``error: ...`` and a non-zero exit, never a traceback.

Library functions raise :class:`UserError` (or the data layer's errors) with a message that names the
file, option or value and what was expected; every command's ``main(argv)`` (:func:`command`) turns
them into one line with :func:`cli_errors`. :class:`ArgumentParser` does the same for argparse's own
errors.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import functools
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

F = TypeVar("F", bound=Callable)


class UserError(ValueError):
    """Bad input from the user (a file, an option, a value): the message says what and what was expected."""


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices``, or ``""``."""
    close = difflib.get_close_matches(str(name), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_choice(option: str, value: str, choices: Iterable[str]) -> str:
    """``value`` if it is one of ``choices``; else a :class:`UserError` naming ``option``."""
    choices = list(choices)
    if value not in choices:
        raise UserError(f"{option} {value!r}: expected one of {', '.join(choices)}{did_you_mean(value, choices)}")
    return value


def exception_message(exc: BaseException) -> str:
    """The message of ``exc`` without the quotes ``KeyError`` puts around it."""
    if isinstance(exc, KeyError) and len(exc.args) == 1 and isinstance(exc.args[0], str):
        return exc.args[0]
    return str(exc)


@contextlib.contextmanager
def cli_errors() -> Iterator[None]:
    """Inside a command-line entry point: a :class:`UserError`, a missing dataset, a failed checksum or a
    malformed data file ends the program with ``error: <message>`` (exit status 1)."""
    from predictor.data.errors import USER_ERRORS

    try:
        yield
    except (UserError, *USER_ERRORS) as exc:
        message = exception_message(exc)
        raise SystemExit(message if message.startswith("error: ") else f"error: {message}") from None


def command(main: F) -> F:
    """Decorate a command's ``main(argv)``: a user mistake ends it with ``SystemExit("error: ...")``, as
    argparse ends it for a bad flag, whether it runs from the shell or is called from Python."""

    @functools.wraps(main)
    def wrapper(*args, **kwargs):
        with cli_errors():
            return main(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: <prog>: <message> (see <prog> --help)``, exit status 2."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")
