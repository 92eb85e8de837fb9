"""The published driving benchmark: the one copy of its table in the project.

Golchoubian, Ghafurian, Dautenhahn, Azad, "Uncertainty-Aware DRL for Autonomous Vehicle Crowd
Navigation in Shared Space", IEEE Transactions on Intelligent Vehicles, 2024: 58 HBS test scenarios,
unicycle ego. Per row: success, collision, timeout rates, then (mean, std) of navigation time (s),
path length (m) and intrusion ratio (%).
"""

from __future__ import annotations

PUBLISHED = {
    "DRL + PCG forecasts": (0.90, 0.05, 0.05, (14.50, 4.96), (45.41, 5.69), (1.80, 3.67)),
    "DRL + uncertainty-aware PCG": (0.95, 0.03, 0.02, (14.62, 4.40), (46.06, 6.00), (3.11, 5.38)),
    "DRL + ground-truth forecasts": (0.95, 0.02, 0.03, (14.47, 4.16), (45.60, 5.74), (2.24, 3.56)),
    "DRL, no forecasts": (0.84, 0.07, 0.09, (13.41, 3.49), (46.25, 6.07), (3.79, 5.75)),
    "Human driver (replay)": (1.00, 0.00, 0.00, (16.10, 5.57), (45.83, 6.59), (2.54, 3.93)),
}
#: the published agent's training budget, env steps
PUBLISHED_TRAINING_STEPS = 40_000_000


def published_cells(name: str) -> list[str]:
    """Success, collision, timeout, nav time, path and intrusion cells of the published row ``name``."""
    succ, coll, tout, nav, path, intr = PUBLISHED[name]
    return [f"{succ:.2f}", f"{coll:.2f}", f"{tout:.2f}"] + [f"{m:.2f} ± {s:.2f}" for m, s in (nav, path, intr)]
