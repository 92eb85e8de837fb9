"""The published driving benchmark on HBS: the one copy of its numbers in the project.

Golchoubian, Ghafurian, Dautenhahn, Azad, "Uncertainty-Aware DRL for Autonomous Vehicle Crowd
Navigation in Shared Space", IEEE Transactions on Intelligent Vehicles, 2024: 58 HBS test scenarios,
unicycle ego (``SharedSpacePaper-v0``).
"""

from __future__ import annotations

#: per row: success, collision, timeout rates, then (mean, std) of navigation time (s), path length (m)
#: and intrusion ratio (%)
PUBLISHED = {
    "DRL + PCG forecasts": (0.90, 0.05, 0.05, (14.50, 4.96), (45.41, 5.69), (1.80, 3.67)),
    "DRL + uncertainty-aware PCG": (0.95, 0.03, 0.02, (14.62, 4.40), (46.06, 6.00), (3.11, 5.38)),
    "DRL + ground-truth forecasts": (0.95, 0.02, 0.03, (14.47, 4.16), (45.60, 5.74), (2.24, 3.56)),
    "DRL, no forecasts": (0.84, 0.07, 0.09, (13.41, 3.49), (46.25, 6.07), (3.79, 5.75)),
    "Human driver (replay)": (1.00, 0.00, 0.00, (16.10, 5.57), (45.83, 6.59), (2.54, 3.93)),
}
#: the human-driver row in full, keyed like :func:`sharedspace_env.metrics.summarize`: (mean, std)
PUBLISHED_HUMAN = {
    "nav_time": (16.10, 5.57),
    "path_length": (45.83, 6.59),
    "intrusion_ratio": (2.54, 3.93),
    "intrusion_min_distance": (0.62, 0.29),
    "intrusion_speed": (2.07, 1.66),
}
#: the published agent's training budget, env steps
PUBLISHED_TRAINING_STEPS = 40_000_000
