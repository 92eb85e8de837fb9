"""Shared fixtures. Tests that need the real HBS or DUT data use the ``hbs`` / ``dut`` fixtures: they
fail, never skip, when the data cannot be found (set SHAREDSPACE_DATA to the directory holding
hbs.csv and dut/trajectories_filtered/)."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest

from predictor.data import DatasetNotFound, hbs_path, load_hbs


@pytest.fixture(scope="session")
def hbs():
    """The real HBS recording. Fails loudly (no skip) if it is missing."""
    try:
        hbs_path(download=False)
    except DatasetNotFound as exc:
        pytest.fail(f"the HBS dataset is required for this test and was not found:\n{exc}", pytrace=False)
    return load_hbs(download=False)


@pytest.fixture(scope="session")
def dut():
    """The real DUT dataset (26 clips at 2 Hz, checksums verified). Fails loudly (no skip) if it is missing."""
    from predictor.data.dut import load_dut

    try:
        return load_dut(download=False)
    except DatasetNotFound as exc:
        pytest.fail(f"the DUT dataset is required for this test and was not found:\n{exc}", pytrace=False)


@pytest.fixture(scope="session")
def table_dir(tmp_path_factory):
    """The tests' own ``pcg_cached`` forecast-table cache (the whole HBS table is built once per session)."""
    return tmp_path_factory.mktemp("forecast_tables")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def pytest_collection_modifyitems(config, items):
    """Every test that uses the ``hbs`` fixture carries the ``hbs`` marker (``-m "not hbs"`` deselects them)."""
    for item in items:
        if "hbs" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.hbs)
