"""The one place where the agents' commands (``agents.train``, ``agents.evaluate``, ``sharedspace demo``)
take their dataset option, ``--data``, and turn it into env-config entries.

Today ``--data`` is a recording CSV in the data layer's schema (or a directory holding ``hbs.csv``)
and becomes the env's ``"recording"`` entry; without it the env loads HBS through the data layer
(``SHAREDSPACE_DATA``, the user cache, or a download). When the data layer's
``predictor.data.add_data_arguments`` / ``dataset_from_args`` land, these two functions call them and
return ``{"dataset": ...}``; the commands need no other change.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.errors import UserError


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--data`` to ``parser``."""
    parser.add_argument("--data", default=None, metavar="PATH",
                        help="recording CSV in the data layer's schema, or a directory holding hbs.csv "
                        "(default: HBS from SHAREDSPACE_DATA, the user cache or a download)")


def data_env_config(args: argparse.Namespace) -> dict[str, Any]:
    """The env-config entries that ``--data`` stands for (``{}`` without it)."""
    data = getattr(args, "data", None)
    if data is None:
        return {}
    path = Path(data).expanduser()
    if path.is_dir():
        path = path / "hbs.csv"
    if not path.is_file():
        raise UserError(f"--data {data}: no such file (expected a recording CSV, or a directory holding hbs.csv)")
    return {"recording": str(path)}
