"""The one place where the agents' commands (``agents.train``, ``agents.evaluate``, ``sharedspace demo``)
take their dataset options and turn them into env-config entries.

The options are the data layer's (:func:`predictor.data.add_data_arguments`): ``--data hbs | dut | PATH``
(a CSV in the data layer's schema, one or many scenes), ``--scene ID``, ``--resample HZ``,
``--no-download``. Without ``--data`` the env's own default (HBS) is used. The result is the env's
``"dataset"`` entry: a name the env resolves itself (``"hbs"``, ``"dut"``, a path; recorded as such in a
run's config), or a resolved :class:`predictor.data.Dataset` when ``--scene`` or ``--resample`` ask for a
derived one.
"""

from __future__ import annotations

import argparse
from typing import Any


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--data``, ``--scene``, ``--resample``, ``--no-download`` to ``parser`` (default: the env's, HBS)."""
    from predictor.data import add_data_arguments as add

    add(parser, default=None)


def data_env_config(args: argparse.Namespace) -> dict[str, Any]:
    """The env-config entries that the data options stand for (``{}`` without ``--data``).

    A plain name or path stays a string (a trained run's ``config.json`` then names its data); with
    ``--scene`` / ``--resample`` the dataset is loaded here, so a bad value is reported before any env is
    built. Raises the data layer's one-line errors."""
    data = getattr(args, "data", None)
    scene, hz = getattr(args, "scene", None), getattr(args, "resample", None)
    if data is None and scene is None and hz is None:
        return {}
    from predictor.data import load_dataset

    spec = data or "hbs"
    ds = load_dataset(spec, scene=scene, resample_hz=hz, download=not getattr(args, "no_download", False))
    return {"dataset": ds if (scene is not None or hz is not None) else spec}
