"""A forecast-based safety filter: a Gymnasium wrapper that overrides actions predicted to hit a pedestrian.

At every decision, :class:`ForecastSafetyFilter` rolls the ego forward under the policy's action for
``horizon`` seconds and checks it against where the pedestrians are forecast to be (the env's own
forecaster: PCG, constant velocity, ...; a forecaster without forecasts, ``"none"``, falls back to
constant velocity from the observed past velocities). Nothing from the future of the recording is
used unless the env's forecaster is ``"ground_truth"``. The action passes unchanged if the
predicted clearance (surface-to-surface distance, ego outline to pedestrian disc) stays at least
``margin`` metres; otherwise:

1. **slow down**: the same heading change at ``slow_factors`` of the commanded speed (0.75, 0.5,
   0.25, 0 of it), the first one predicted clear;
2. **evade**: if even standing still is predicted unclear (a replayed pedestrian, who does not react,
   walks at the car), the action of a ``speeds x turns`` grid with the largest predicted minimum
   clearance (ties: nearest to the policy's action).

This is a minimal-intervention filter (keep the policy's action whenever it is predicted safe,
change only its speed where that suffices), the usual shape of a safety layer over a learned policy.
It needs the ``"Unicycle"`` action type (the published benchmark's ego), whose speed is set at once
by each decision, so "stop now" is always available; other action types raise ``ValueError``.

``info["safety_filter"]`` says at every step what the filter did (``"pass"``, ``"slow"`` or
``"evade"``) and the predicted clearance of the action taken (m).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .forecasters import ConstantVelocityForecaster

#: the filter's defaults (the constructor's keyword arguments): a conservative preset; the driving
#: study chose margin 0 m, horizon 0.5 s on the validation split (results/agents/safety_filter_validation.md)
DEFAULT_SAFETY_CONFIG: dict[str, Any] = {
    "margin": 0.3,  # m, smallest predicted clearance accepted
    "horizon": 1.0,  # s, how far ahead the action (held constant) is checked
    "slow_factors": (0.75, 0.5, 0.25, 0.0),  # fractions of the commanded speed tried, in order
    "evade_speeds": 9,  # speeds on the action's [-1, 1] range in the evade grid
    "evade_turns": 3,  # heading changes on [-1, 1] in the evade grid
}


def pedestrian_paths(now: np.ndarray, forecast: np.ndarray, data_dt: float, times: np.ndarray) -> np.ndarray:
    """Pedestrian positions at ``times``, piecewise linear through the forecast.

    ``now (K, 2)`` m positions at the decision, ``forecast (K, H, 2)`` m at ``data_dt * (1..H)`` s,
    ``times (M,)`` s after the decision (at most ``H * data_dt``). Returns ``(M, K, 2)`` m.
    """
    knots = np.concatenate([now[:, None, :], forecast], axis=1)  # (K, H + 1, 2)
    u = np.clip(np.asarray(times, dtype=np.float64) / data_dt, 0.0, forecast.shape[1])
    i = np.minimum(np.floor(u).astype(int), forecast.shape[1] - 1)  # (M,)
    frac = (u - i)[:, None, None]
    return knots[:, i].transpose(1, 0, 2) * (1 - frac) + knots[:, i + 1].transpose(1, 0, 2) * frac


def unicycle_paths(position: np.ndarray, heading: float, speeds: np.ndarray, turns: np.ndarray,
                   times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ego positions of the unicycle under held actions: turn by ``turns (C,)`` rad at once, then
    drive straight at ``speeds (C,)`` m/s. Returns positions ``(C, M, 2)`` m at ``times (M,)`` s and
    headings ``(C,)`` rad."""
    h = heading + np.asarray(turns, dtype=np.float64)
    direction = np.stack([np.cos(h), np.sin(h)], axis=-1)  # (C, 2)
    travel = np.asarray(speeds, dtype=np.float64)[:, None] * np.asarray(times)[None, :]  # (C, M)
    return position + travel[..., None] * direction[:, None, :], h


def safety_options(options: dict[str, Any]) -> dict[str, Any]:
    """:data:`DEFAULT_SAFETY_CONFIG` updated with ``options``, checked: unknown keys raise ``KeyError``,
    bad values ``ValueError``, each naming the option and what it expects."""
    unknown = set(options) - set(DEFAULT_SAFETY_CONFIG)
    if unknown:
        raise KeyError(f"unknown safety filter options {sorted(unknown)}; valid: {sorted(DEFAULT_SAFETY_CONFIG)}")
    cfg = {**DEFAULT_SAFETY_CONFIG, **options}
    for key in ("margin", "horizon"):
        value = cfg[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ValueError(f"safety filter option {key!r} must be a number (metres / seconds), got {value!r}")
    if cfg["horizon"] <= 0:
        raise ValueError(f"safety filter option 'horizon' must be > 0 seconds, got {cfg['horizon']!r}")
    try:
        factors = np.asarray(cfg["slow_factors"], dtype=np.float64)
    except (TypeError, ValueError):
        factors = np.array([np.nan])
    if factors.ndim != 1 or not np.all((factors >= 0) & (factors <= 1)):
        raise ValueError(
            f"safety filter option 'slow_factors' must be a list of fractions in [0, 1], got {cfg['slow_factors']!r}"
        )
    for key in ("evade_speeds", "evade_turns"):
        if not isinstance(cfg[key], int) or isinstance(cfg[key], bool) or cfg[key] < 1:
            raise ValueError(f"safety filter option {key!r} must be an integer >= 1, got {cfg[key]!r}")
    return {**cfg, "margin": float(cfg["margin"]), "horizon": float(cfg["horizon"]),
            "slow_factors": tuple(float(f) for f in factors)}


class ForecastSafetyFilter(gym.Wrapper):
    """Override actions of a ``SharedSpace-v0`` policy that the forecasts say would hit a pedestrian.

    ``env``: a SharedSpace-v0 env (possibly wrapped) with the ``"Unicycle"`` action type. The other
    keyword arguments are :data:`DEFAULT_SAFETY_CONFIG`'s entries (see the module docstring).
    ``interventions`` and ``decisions`` count filtered and all steps since construction.
    """

    def __init__(self, env: gym.Env, **options: Any) -> None:
        super().__init__(env)
        self.options = safety_options(options)
        cfg = self.options
        grid = np.stack(np.meshgrid(np.linspace(-1, 1, cfg["evade_speeds"]), np.linspace(-1, 1, cfg["evade_turns"])),
                        -1)
        self._evade_grid = grid.reshape(-1, 2)  # (G, 2) normalised actions
        self._factors = np.asarray(cfg["slow_factors"])
        self._fallback = ConstantVelocityForecaster({})  # for envs whose forecaster gives none
        self.interventions = 0
        self.decisions = 0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._check_action_type()
        return obs, info

    def _check_action_type(self) -> None:
        kind = self.env.unwrapped.config["action"]["type"]
        if kind != "Unicycle":
            raise ValueError(f"ForecastSafetyFilter needs the 'Unicycle' action type (rules='paper'), got {kind!r}")

    # ---------------------------------------------------------------- prediction
    def _pedestrian_forecast(self, base) -> tuple[np.ndarray, np.ndarray]:
        """Positions now ``(K, 2)`` and forecasts ``(K, H, 2)`` m of the observed pedestrians."""
        peds = base.perception.pedestrians
        now = base.crowd_positions[base.data_row, peds.cols]
        if base.forecaster.provides_forecasts:
            return now, peds.forecast_world
        return now, self._fallback.forecast(base, peds.cols)[0]

    def clearances(self, actions: np.ndarray) -> np.ndarray:
        """Predicted minimum clearance (m) over the horizon of each normalised action ``(C, 2)``;
        ``inf`` when no pedestrian is observed. Returns ``(C,)``."""
        base = self.env.unwrapped
        actions = np.asarray(actions, dtype=np.float64)
        now, forecast = self._pedestrian_forecast(base)
        if len(now) == 0:
            return np.full(len(actions), np.inf)
        dt = 1.0 / base.config["simulation_frequency"]
        times = dt * np.arange(1, int(round(self.options["horizon"] / dt)) + 1)  # (M,) s
        speeds = base.action_type.commanded_speed(actions[:, 0])
        turns = actions[:, 1] * base.action_type.max_heading_change
        ego, headings = unicycle_paths(base.vehicle.position, base.vehicle.heading, speeds, turns, times)
        peds = pedestrian_paths(now, forecast, base.data_dt, times)  # (M, K, 2)
        dist = base._surface_distance(peds[None], ego[:, :, None, :], headings[:, None, None])  # (C, M, K)
        return (dist - base.config["pedestrian_radius"]).min(axis=(1, 2))

    def filter(self, action: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The action to execute for the policy's normalised ``action (2,)``, and what was done."""
        base = self.env.unwrapped
        action_type = base.action_type
        a = action_type.validate(action)
        slowed_speeds = self._factors * action_type.commanded_speed(a[0])
        slowed = np.stack([action_type.speed_action(slowed_speeds), np.full(len(self._factors), a[1])], -1)
        candidates = np.concatenate([a[None], slowed])
        clear = self.clearances(candidates)
        safe = np.nonzero(clear >= self.options["margin"])[0]
        if len(safe):
            k = int(safe[0])
            return candidates[k].astype(np.float32), {"mode": "pass" if k == 0 else "slow",
                                                      "clearance": float(clear[k])}
        grid_clear = self.clearances(self._evade_grid)
        best = grid_clear.max()
        ties = np.nonzero(grid_clear >= best - 1e-9)[0]
        k = int(ties[np.argmin(np.abs(self._evade_grid[ties] - a).sum(1))])
        return self._evade_grid[k].astype(np.float32), {"mode": "evade", "clearance": float(best)}

    def step(self, action):
        self._check_action_type()
        safe_action, what = self.filter(action)
        self.decisions += 1
        self.interventions += what["mode"] != "pass"
        obs, reward, terminated, truncated, info = self.env.step(safe_action)
        info = {**info, "safety_filter": what}
        return obs, reward, terminated, truncated, info
