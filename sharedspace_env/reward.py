"""The default reward (the published HBS benchmark's terms; every constant in ``config["reward"]``).

Per decision step, with ``d`` the surface distance to the nearest pedestrian (m), ``v`` the ego speed:

- terminal events (mutually exclusive, first match): pedestrian collision ``collision`` (-20),
  vehicle collision ``vehicle_collision`` (-20), goal reached ``goal`` (+10), leaving the plaza
  ``out_of_bounds`` (-20);
- intrusion (no collision, ``d < discomfort_distance`` 1 m): ``intrusion_weight * (d - 1)`` (20),
  times ``1 + v / intrusion_max_speed`` if ``speed_dependent_intrusion``;
- progress (outside the intrusion zone): ``progress_weight * (previous - current distance to goal)``;
- forecast collision: ``forecast_collision * decay^-(k-1)`` (-10 * 2^-(k-1)) for the earliest
  forecast step k (1..6) at which any observed pedestrian's forecast centre is within
  ``forecast_collision_distance`` (2.3 m) of the ego's current centre (the worst single hit counts);
- steering effort: ``-steering_weight * |steering action|`` (normalised action, 0..1);
- reversing: ``-reverse_penalty`` on every step the ego's speed is negative;
- leaving the recorded path (off by default): ``-off_path_weight * max(0, e - off_path_tolerance)``
  per step, with ``e`` the ego's distance (m) to the polyline of the recorded car's track. A
  training-time shaping term: the observation never carries the track, and the metrics ignore it.

The progress, steering, reversing and off-path weights are this project's choices (the issue names the terms,
not their constants).
"""

from __future__ import annotations

import numpy as np

from .config import Boolean, Number, Option, Schema

#: ``config["reward"]``: every constant of the reward, with its type and range
REWARD_SCHEMA = Schema("config['reward']", (
    Option("goal", 10.0, Number(), "terminal reward for reaching the goal"),
    Option("collision", -20.0, Number(), "terminal reward for a pedestrian collision"),
    Option("vehicle_collision", -20.0, Number(), "terminal reward for a vehicle collision"),
    Option("out_of_bounds", -20.0, Number(), "terminal reward for leaving the plaza"),
    Option("intrusion_weight", 20.0, Number(0.0), "per step: intrusion_weight * (d - discomfort_distance), d < it",
           "1/m"),
    Option("speed_dependent_intrusion", False, Boolean(), "scale the intrusion term by 1 + |v| / intrusion_max_speed"),
    Option("intrusion_max_speed", 15 / 3.6, Number(0.0, lo_open=True), "speed scale of the intrusion term", "m/s"),
    Option("progress_weight", 1.0, Number(), "per step: progress_weight * (metres gained towards the goal)", "1/m"),
    Option("forecast_collision", -10.0, Number(), "per step: this * decay^-(k-1) at the earliest forecast hit step k"),
    Option("forecast_collision_distance", 2.3, Number(0.0), "a forecast centre this close to the ego is a hit", "m"),
    Option("forecast_collision_decay", 2.0, Number(0.0, lo_open=True), "decay of the forecast term per horizon step"),
    Option("steering_weight", 0.1, Number(0.0), "per step: -steering_weight * |steering action|"),
    Option("reverse_penalty", 1.0, Number(0.0), "per step while the ego's speed is negative: -reverse_penalty"),
    Option("off_path_weight", 0.0, Number(0.0), "per step: -off_path_weight * max(0, e - off_path_tolerance)", "1/m"),
    Option("off_path_tolerance", 2.0, Number(0.0), "distance e from the recorded track that costs nothing", "m"),
))
DEFAULT_REWARD_CONFIG = REWARD_SCHEMA.defaults()


def forecast_hit_step(forecast_world: np.ndarray, ego_position: np.ndarray, distance: float) -> int:
    """Earliest forecast step (1-based) within ``distance`` of the ego; 0 if none.

    Args:
        forecast_world: (K, H, 2) metres, forecast centres of the observed pedestrians.
        ego_position: (2,) metres.
    """
    if forecast_world.shape[0] == 0:
        return 0
    d2 = ((forecast_world - ego_position) ** 2).sum(-1)  # (K, H)
    hit = (d2 < distance * distance).any(0)
    return int(np.argmax(hit)) + 1 if hit.any() else 0


def reward_terms(
    cfg: dict,
    *,
    collision: bool,
    vehicle_collision: bool,
    success: bool,
    out_of_bounds: bool,
    min_distance: float,
    discomfort_distance: float,
    speed: float,
    progress: float,
    steering: float,
    reversing: bool,
    hit_step: int,
    off_path: float,
) -> dict[str, float]:
    """The reward's terms for one step (sum them for the reward)."""
    event = 0.0
    if collision:
        event = cfg["collision"]
    elif vehicle_collision:
        event = cfg["vehicle_collision"]
    elif success:
        event = cfg["goal"]
    elif out_of_bounds:
        event = cfg["out_of_bounds"]
    intruding = min_distance < discomfort_distance
    intrusion = 0.0
    if intruding and not collision:
        intrusion = cfg["intrusion_weight"] * (min_distance - discomfort_distance)
        if cfg["speed_dependent_intrusion"]:
            intrusion *= 1.0 + abs(speed) / cfg["intrusion_max_speed"]
    return {
        "event": float(event),
        "intrusion": float(intrusion),
        "progress": 0.0 if intruding else float(cfg["progress_weight"] * progress),
        "forecast_collision": (float(cfg["forecast_collision"] * cfg["forecast_collision_decay"] ** (-(hit_step - 1)))
                               if hit_step else 0.0),
        "steering": float(-cfg["steering_weight"] * steering),
        "reversing": float(-cfg["reverse_penalty"]) if reversing else 0.0,
        "off_path": float(-cfg["off_path_weight"] * max(0.0, off_path - cfg["off_path_tolerance"])),
    }
