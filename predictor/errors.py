"""Errors of the predictor's commands that mean "the input is wrong": one line at the command line."""

from __future__ import annotations


class UsageError(ValueError):
    """A command-line value that cannot be used (``error: <message>`` and exit status 1, no traceback)."""
