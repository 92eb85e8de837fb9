"""The published driving benchmark's table as the agents' tables print it (the numbers live in
:mod:`sharedspace_env.published`).

Golchoubian, Ghafurian, Dautenhahn, Azad, "Uncertainty-Aware DRL for Autonomous Vehicle Crowd
Navigation in Shared Space", IEEE Transactions on Intelligent Vehicles, 2024: 58 HBS test scenarios,
unicycle ego. Per row: success, collision, timeout rates, then (mean, std) of navigation time (s),
path length (m) and intrusion ratio (%).
"""

from __future__ import annotations

from sharedspace_env.published import PUBLISHED, PUBLISHED_HUMAN, PUBLISHED_TRAINING_STEPS  # noqa: F401 - the one copy


def published_cells(name: str) -> list[str]:
    """Success, collision, timeout, nav time, path and intrusion cells of the published row ``name``."""
    succ, coll, tout, nav, path, intr = PUBLISHED[name]
    return [f"{succ:.2f}", f"{coll:.2f}", f"{tout:.2f}"] + [f"{m:.2f} ± {s:.2f}" for m, s in (nav, path, intr)]
