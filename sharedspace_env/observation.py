"""The SharedSpace observation: the ego, the nearest pedestrians and vehicles, and their forecasts.

Dict space, float32, finite bounds; every call returns fresh arrays.

- ``"ego"`` (7,): ``[speed m/s, cos heading, sin heading, goal_x m, goal_y m, distance to goal m,
  time left s]``; the goal in the ego frame (x forward, y left).
Options live in ``config["observation"]`` (:attr:`SharedSpaceObservation.SCHEMA`).

- ``"pedestrians"`` (N, F): the N (``max_pedestrians``, 60) nearest pedestrians within
  ``sensor_range`` (15 m) of the ego, nearest first. Row = ``[rel_x, rel_y, rel_vx, rel_vy]`` (position
  and velocity relative to the ego, in the ego frame) then the forecast positions
  ``x1, y1, ..., x6, y6`` in the ego frame; with ``forecast_covariance`` 3 more per forecast step
  ``var_x, var_y, cov_xy`` (ego frame) are appended (F = 4 + 2*6 + 3*6 = 34, else 16).
  Padded rows are all zero.
- ``"pedestrians_mask"`` (N,): 1.0 for real rows, 0.0 for padding.
- ``"vehicles"`` (Nv, F) and ``"vehicles_mask"`` (Nv,): other cars and cyclists, same layout
  (``max_vehicles``, 10); empty of rows when ``other_vehicles == "ignore"``.

With ``config["observation"]["closest_approach"] = True`` two more columns end every row (after the
covariance ones): ``cpa_distance`` m and ``cpa_time`` s, the smallest centre distance over forecast
steps k = 1..6 between the agent's forecast position and the ego driven straight on at its current
speed (``(speed * k * dt, 0)`` in the ego frame), and the time ``k * dt`` at which it occurs. With
forecaster ``"none"`` the agent is taken as standing still at its current position (no knowledge of
its future). The policy could learn this from the forecast columns and the ego speed; handing it
over makes the forecasts usable after far fewer PPO steps. Off by default (the published layout).

With ``config["observation"]["goal_arc"] = True`` two more entries end ``"ego"`` (9,):
``goal_curvature`` 1/m, the curvature ``2 goal_y / distance**2`` of the circular arc that leaves the
ego along its heading and passes through the goal centre (positive = turn left), and
``goal_yaw_rate`` rad/s, ``goal_curvature * speed``, the yaw rate that arc needs at the current speed.
A car with a bounded yaw rate (the unicycle's 0.2 rad/s) reaches the goal on that arc only while
``|goal_yaw_rate|`` is below the bound; slowing down shrinks it. The policy could learn both from
the goal and speed entries; handing them over targets the goal near misses the study found (a car
passing 2-4 m from the goal at full speed, a 21 m turning radius, cannot come back). Off by default.

With ``config["observation"]["plaza_position"] = True`` two more entries end ``"ego"`` (after the
goal-arc ones): ``plaza_x``, ``plaza_y`` m, the ego's position in the recording's frame relative to the
centre of the plaza (``env.plaza_bounds``). The published benchmark's state includes the car's
position; without it the policy cannot know where the recorded area ends. Pedestrians enter the
recording at its edges, so the study found cars that swerve to an edge hitting pedestrians who
appear within one step's reach. The position is static map knowledge, not the future. Off by default.

With ``flatten`` the same numbers come as one Box, in the order of :data:`OBSERVATION_KEYS`.
Values are clipped into the space's bounds (positions ±:data:`POSITION_BOUND` m, velocities
±:data:`VELOCITY_BOUND` m/s).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import ObservationType

from .config import Boolean, Integer, Number, Option, Schema
from .forecasters import FORECAST_HORIZON

if TYPE_CHECKING:  # pragma: no cover
    from .env import SharedSpaceEnv

EGO_FEATURES = ("speed", "cos_heading", "sin_heading", "goal_x", "goal_y", "goal_distance", "time_left")
AGENT_STATE_FEATURES = ("rel_x", "rel_y", "rel_vx", "rel_vy")
FORECAST_FEATURES = tuple(f"{c}{k}" for k in range(1, FORECAST_HORIZON + 1) for c in ("x", "y"))
COVARIANCE_FEATURES = tuple(f"{c}{k}" for k in range(1, FORECAST_HORIZON + 1) for c in ("var_x", "var_y", "cov_xy"))
#: column names of a pedestrian / vehicle row (without / with covariance)
PEDESTRIAN_FEATURES = AGENT_STATE_FEATURES + FORECAST_FEATURES
PEDESTRIAN_FEATURES_WITH_COVARIANCE = PEDESTRIAN_FEATURES + COVARIANCE_FEATURES
VEHICLE_FEATURES = PEDESTRIAN_FEATURES
#: the two columns appended with ``closest_approach``
CLOSEST_APPROACH_FEATURES = ("cpa_distance", "cpa_time")
#: the two ego entries appended with ``goal_arc``
GOAL_ARC_FEATURES = ("goal_curvature", "goal_yaw_rate")
#: the two ego entries appended with ``plaza_position``
PLAZA_POSITION_FEATURES = ("plaza_x", "plaza_y")
OBSERVATION_KEYS = ("ego", "pedestrians", "pedestrians_mask", "vehicles", "vehicles_mask")

POSITION_BOUND = 500.0
VELOCITY_BOUND = 100.0
VARIANCE_BOUND = 1.0e4
SPEED_BOUND = 100.0
TIME_BOUND = 1.0e5
CURVATURE_BOUND = 10.0  # 1/m: a 0.1 m radius; the arc to a goal under the ego's nose is clipped to it


#: unit and meaning of every observation entry (the layout tables of docs/environment.md come from it)
FEATURE_DOCS: dict[str, tuple[str, str]] = {
    "speed": ("m/s", "ego speed (negative when reversing)"),
    "cos_heading": ("", "cosine of the ego heading (world frame)"),
    "sin_heading": ("", "sine of the ego heading"),
    "goal_x": ("m", "goal centre, ego frame (x forward)"),
    "goal_y": ("m", "goal centre, ego frame (y left)"),
    "goal_distance": ("m", "centre distance to the goal"),
    "time_left": ("s", "time before truncation"),
    "goal_curvature": ("1/m", "with goal_arc: curvature of the arc along the heading through the goal (+ = left)"),
    "goal_yaw_rate": ("rad/s", "with goal_arc: goal_curvature * speed"),
    "plaza_x": ("m", "with plaza_position: ego x relative to the plaza centre (recording frame)"),
    "plaza_y": ("m", "with plaza_position: ego y relative to the plaza centre"),
    "rel_x": ("m", "agent position relative to the ego, ego frame"),
    "rel_y": ("m", ""),
    "rel_vx": ("m/s", "agent velocity minus the ego's, ego frame"),
    "rel_vy": ("m/s", ""),
    "x1, y1, ..., x6, y6": ("m", "forecast positions at 0.5, 1, ..., 3 s, ego frame (0 with forecaster 'none')"),
    "var_x1, var_y1, cov_xy1, ..., cov_xy6": ("m^2", "with forecast_covariance: each step's covariance, ego frame"),
    "cpa_distance": ("m", "with closest_approach: smallest distance of the forecast to the ego driven straight on"),
    "cpa_time": ("s", "with closest_approach: when it occurs"),
}


def layout_reference() -> str:
    """Markdown tables of the observation's entries (written into docs/environment.md)."""
    lines = ['`"ego"`: one vector, in this order:', "", "| index | entry | unit | meaning |", "|---|---|---|---|"]
    for i, name in enumerate(EGO_FEATURES + GOAL_ARC_FEATURES + PLAZA_POSITION_FEATURES):
        unit, doc = FEATURE_DOCS[name]
        lines.append(f"| {i} | `{name}` | {unit} | {doc} |")
    lines += ["", "The goal-arc entries come only with `goal_arc`, the plaza ones only with `plaza_position` "
              "(after the goal-arc ones when both are on).", "",
              '`"pedestrians"` and `"vehicles"`: one row per agent, nearest first, padding rows all zero, '
              "in this order:", "", "| columns | entries | unit | meaning |", "|---|---|---|---|"]
    n_state, n_forecast = len(AGENT_STATE_FEATURES), len(FORECAST_FEATURES)
    spans = [(str(i), name) for i, name in enumerate(AGENT_STATE_FEATURES)] + [
        (f"{n_state}-{n_state + n_forecast - 1}", "x1, y1, ..., x6, y6"),
        (f"{n_state + n_forecast}-{n_state + n_forecast + len(COVARIANCE_FEATURES) - 1}",
         "var_x1, var_y1, cov_xy1, ..., cov_xy6"),
        ("F-2", "cpa_distance"), ("F-1", "cpa_time")]  # the last two columns, after any covariance ones
    for span, key in spans:
        unit, doc = FEATURE_DOCS[key]
        lines.append(f"| {span} | `{key}` | {unit} | {doc} |")
    lines += ["", f"Row width F: {row_width(False)} (plain), {row_width(True)} (forecast_covariance), + "
              f"{len(CLOSEST_APPROACH_FEATURES)} with closest_approach. Bounds: positions ±{POSITION_BOUND:g} m, "
              f"velocities ±{VELOCITY_BOUND:g} m/s (values are clipped into the space).", ""]
    return "\n".join(lines)


def row_width(forecast_covariance: bool, closest_approach: bool = False) -> int:
    base = PEDESTRIAN_FEATURES_WITH_COVARIANCE if forecast_covariance else PEDESTRIAN_FEATURES
    return len(base) + (len(CLOSEST_APPROACH_FEATURES) if closest_approach else 0)


def _row_bounds(cov: bool, cpa: bool = False) -> tuple[np.ndarray, np.ndarray]:
    hi = [POSITION_BOUND] * 2 + [VELOCITY_BOUND] * 2 + [POSITION_BOUND] * len(FORECAST_FEATURES)
    lo = [-h for h in hi]
    if cov:
        for _ in range(FORECAST_HORIZON):
            hi += [VARIANCE_BOUND, VARIANCE_BOUND, VARIANCE_BOUND]
            lo += [0.0, 0.0, -VARIANCE_BOUND]
    if cpa:
        hi += [4 * POSITION_BOUND, TIME_BOUND]
        lo += [0.0, 0.0]
    return np.array(lo, np.float32), np.array(hi, np.float32)


def closest_approach(future_rel: np.ndarray, ego_speed: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Closest approach of each agent's future to the ego driving straight on at ``ego_speed``.

    Args:
        future_rel: (K, H, 2) m, agent positions at steps 1..H in the current ego frame.
        ego_speed: m/s (negative when reversing).
        dt: s between steps.
    Returns:
        ``(distance (K,) m, time (K,) s)``: the smallest centre distance and ``k * dt`` of its step.
    """
    steps = np.arange(1, future_rel.shape[1] + 1)
    ego_x = ego_speed * dt * steps  # (H,)
    d = np.hypot(future_rel[..., 0] - ego_x, future_rel[..., 1])  # (K, H)
    return d.min(axis=1), (d.argmin(axis=1) + 1) * dt  # K = 0 gives empty arrays


def goal_arc(goal_rel: np.ndarray, speed: float) -> tuple[float, float]:
    """Curvature of the arc tangent to the ego's heading through the goal, and the yaw rate it needs.

    Args:
        goal_rel: (2,) m, the goal centre in the ego frame (x forward, y left).
        speed: m/s (negative when reversing).
    Returns:
        ``(curvature 1/m, yaw rate rad/s)``, curvature ``2 y / (x**2 + y**2)`` clipped to
        ``±CURVATURE_BOUND`` (0 with the goal at the ego's centre), yaw rate ``curvature * speed``.
    """
    x, y = float(goal_rel[0]), float(goal_rel[1])
    d2 = x * x + y * y
    curvature = 0.0 if d2 < 1e-12 else float(np.clip(2.0 * y / d2, -CURVATURE_BOUND, CURVATURE_BOUND))
    return curvature, curvature * float(speed)


class SharedSpaceObservation(ObservationType):
    """The ego, the nearest pedestrians and vehicles with their forecasts (see the module docstring for the layout)."""

    SCHEMA = Schema("config['observation']", (
        Option("max_pedestrians", 60, Integer(1), "rows of the pedestrians array (N)"),
        Option("max_vehicles", 10, Integer(1), "rows of the vehicles array (Nv)"),
        Option("sensor_range", 15.0, Number(0.0, lo_open=True), "agents farther from the ego centre are not observed",
               "m"),
        Option("forecast_covariance", False, Boolean(), "3 covariance columns per forecast step (F = 34, else 16)"),
        Option("flatten", False, Boolean(), "one flat Box instead of the Dict, in the order of OBSERVATION_KEYS"),
        Option("closest_approach", False, Boolean(), "2 more columns: cpa_distance (m), cpa_time (s)"),
        Option("goal_arc", False, Boolean(), "2 more ego entries: goal_curvature (1/m), goal_yaw_rate (rad/s)"),
        Option("plaza_position", False, Boolean(), "2 more ego entries: plaza_x, plaza_y (m from the plaza centre)"),
    ))

    def __init__(self, env: "SharedSpaceEnv", **options) -> None:
        super().__init__(env)
        options = self.SCHEMA.check({k: v for k, v in options.items() if k != "type"})
        self.options = options
        self.num_pedestrians = int(options["max_pedestrians"])
        self.num_vehicles = int(options["max_vehicles"])
        self.sensor_range = float(options["sensor_range"])
        self.covariance = bool(options["forecast_covariance"])
        self.closest_approach = bool(options["closest_approach"])
        self.goal_arc = bool(options["goal_arc"])
        self.plaza_position = bool(options["plaza_position"])
        self.flatten = bool(options["flatten"])
        self.width = row_width(self.covariance, self.closest_approach)
        rlo, rhi = _row_bounds(self.covariance, self.closest_approach)
        self._row_lo, self._row_hi = rlo, rhi
        ego_lo = [-SPEED_BOUND, -1, -1, -POSITION_BOUND, -POSITION_BOUND, 0, 0]
        ego_hi = [SPEED_BOUND, 1, 1, POSITION_BOUND, POSITION_BOUND, 2 * POSITION_BOUND, TIME_BOUND]
        if self.goal_arc:
            ego_lo += [-CURVATURE_BOUND, -CURVATURE_BOUND * SPEED_BOUND]
            ego_hi += [CURVATURE_BOUND, CURVATURE_BOUND * SPEED_BOUND]
        if self.plaza_position:
            ego_lo += [-POSITION_BOUND, -POSITION_BOUND]
            ego_hi += [POSITION_BOUND, POSITION_BOUND]
        self._ego_lo, self._ego_hi = np.array(ego_lo, np.float32), np.array(ego_hi, np.float32)
        self._dict_space = spaces.Dict(
            {
                "ego": spaces.Box(self._ego_lo, self._ego_hi, dtype=np.float32),
                "pedestrians": spaces.Box(
                    np.tile(rlo, (self.num_pedestrians, 1)), np.tile(rhi, (self.num_pedestrians, 1)), dtype=np.float32
                ),
                "pedestrians_mask": spaces.Box(0.0, 1.0, (self.num_pedestrians,), dtype=np.float32),
                "vehicles": spaces.Box(
                    np.tile(rlo, (self.num_vehicles, 1)), np.tile(rhi, (self.num_vehicles, 1)), dtype=np.float32
                ),
                "vehicles_mask": spaces.Box(0.0, 1.0, (self.num_vehicles,), dtype=np.float32),
            }
        )
        if self.flatten:
            lows = [np.ravel(self._dict_space[k].low) for k in OBSERVATION_KEYS]
            highs = [np.ravel(self._dict_space[k].high) for k in OBSERVATION_KEYS]
            self._flat_space = spaces.Box(np.concatenate(lows), np.concatenate(highs), dtype=np.float32)

    def space(self) -> spaces.Space:
        return self._flat_space if self.flatten else self._dict_space

    def _rows(self, group, capacity: int, ego_speed: float) -> tuple[np.ndarray, np.ndarray]:
        rows = np.zeros((capacity, self.width), np.float32)
        mask = np.zeros(capacity, np.float32)
        k = len(group.cols)
        if k:
            H2 = 2 * FORECAST_HORIZON
            rows[:k, 0:2] = group.rel_pos
            rows[:k, 2:4] = group.rel_vel
            rows[:k, 4 : 4 + H2] = group.forecast_rel.reshape(k, H2)
            if self.covariance and group.forecast_cov_rel is not None:
                c = group.forecast_cov_rel  # (k, H, 2, 2)
                rows[:k, 4 + H2 : 4 + H2 + 3 * FORECAST_HORIZON] = np.stack(
                    [c[..., 0, 0], c[..., 1, 1], c[..., 0, 1]], -1
                ).reshape(k, -1)
            if self.closest_approach:
                future = group.forecast_rel
                if not self.env.forecaster.provides_forecasts:  # the agent is taken to stay where it is
                    future = np.repeat(group.rel_pos[:, None, :], FORECAST_HORIZON, axis=1)
                rows[:k, -2], rows[:k, -1] = closest_approach(future, ego_speed, self.env.data_dt)
            np.clip(rows, self._row_lo, self._row_hi, out=rows)
            mask[:k] = 1.0
        return rows, mask

    def observe(self):
        p = self.env.perception
        speed = float(p.ego_features[0])
        ego = np.asarray(p.ego_features, np.float32)
        if self.goal_arc:
            ego = np.concatenate([ego, np.asarray(goal_arc(p.ego_features[3:5], speed), np.float32)])
        if self.plaza_position:
            centre = self.env.plaza_bounds.mean(axis=0)  # (2,) m
            ego = np.concatenate([ego, np.asarray(self.env.vehicle.position - centre, np.float32)])
        ego = np.clip(ego, self._ego_lo, self._ego_hi)
        peds, pmask = self._rows(p.pedestrians, self.num_pedestrians, speed)
        vehs, vmask = self._rows(p.vehicles, self.num_vehicles, speed)
        obs = {"ego": ego, "pedestrians": peds, "pedestrians_mask": pmask, "vehicles": vehs, "vehicles_mask": vmask}
        if self.flatten:
            return np.concatenate([np.ravel(obs[k]) for k in OBSERVATION_KEYS])
        return obs


#: registry: config["observation"]["type"] -> class
OBSERVATION_TYPES = {"SharedSpaceObservation": SharedSpaceObservation}


def make_observation_type(env, config: dict) -> ObservationType:
    """The observation type ``config["type"]`` with its options (checked by the type's ``SCHEMA``)."""
    from .config import OBSERVATION

    return OBSERVATION.type_of(config.get("type"), "config['observation']")(env, **config)
