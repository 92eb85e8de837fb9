"""``SharedSpace-v0``: drive a recorded HBS car's route among the recorded pedestrians.

A highway-env :class:`~highway_env.envs.common.abstract.AbstractEnv`: the plaza is one
``StraightLane`` as wide as the recorded area, the ego a highway-env ``Vehicle`` subclass driven by
an action type from :mod:`sharedspace_env.action`, the goal a ``Landmark``. Pedestrians, other cars
and cyclists are replayed from the recording (they do not react), interpolated on an integer clock
(:mod:`sharedspace_env.replay`); the dense crowd arrays are authoritative, and
:class:`ReplayedAgent` road objects mirror them whenever a viewer draws the scene. Collisions are
checked every simulation tick with a vectorised distance test (pedestrian radius 0.3 m; the ego a
rectangle, or a 1 m circle in paper mode).

Clock: decisions at the data rate (``policy_frequency`` = 2 Hz = 1 / data dt), kinematics at
``simulation_frequency`` (10 Hz). Decision step ``i`` moves the ego from data frame
``start + i - 1`` to ``start + i``.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.graphics import VehicleGraphics
from highway_env.vehicle.objects import Landmark, Obstacle

from predictor.data import AgentClass, Recording, load_csv, load_hbs

from .action import ACTION_TYPES, make_action_type
from .forecasters import DEFAULT_FORECASTER, FORECAST_HORIZON, make_forecaster
from .observation import make_observation_type
from .replay import ReplayWindow
from .reward import DEFAULT_REWARD_CONFIG, forecast_hit_step, reward_terms
from .scenarios import HISTORY_FRAMES, ScenarioSet, distance_to_polyline


def _is_real(value) -> bool:
    """A real number (Python or numpy), not a bool or a string."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


#: the published benchmark's rules: unicycle ego, 1 m circle, other vehicles ignored
PAPER_CONFIG = {
    "action": {"type": "Unicycle", "max_speed": 15 / 3.6, "max_heading_change": 0.1, "allow_reverse": True},
    "ego_shape": "circle",
    "ego_radius": 1.0,
    "other_vehicles": "ignore",
}
#: the human-driver reference: replay the recorded car; an overlap is an intrusion, not a collision
HUMAN_REPLAY_CONFIG = {
    "action": {"type": "Replay"},
    "ego_shape": "circle",
    "ego_radius": 1.0,
    "other_vehicles": "ignore",
    "pedestrian_overlap": "intrusion",
    "forecaster": "none",
}


EGO_COLOR = VehicleGraphics.EGO_COLOR


def merge_options(current: dict, update: dict) -> dict:
    """Options dict ``update`` on top of ``current`` (e.g. ``config["action"]``): merged when it keeps
    ``current``'s ``"type"`` (or names none), replacing ``current`` when it names another type."""
    kind = update.get("type", current.get("type"))
    merged = {**(current if kind == current.get("type") else {}), **update}
    if kind is not None:
        merged["type"] = kind
    return merged


def circle_distance(rel: np.ndarray, heading, cfg: dict) -> np.ndarray:
    """Distance from a circle of ``ego_radius`` at the origin to points ``rel (..., 2)`` m."""
    return np.hypot(rel[..., 0], rel[..., 1]) - cfg["ego_radius"]


def rectangle_distance(rel: np.ndarray, heading, cfg: dict) -> np.ndarray:
    """Signed distance from an ``ego_length x ego_width`` rectangle at the origin, rotated by ``heading``."""
    c, s = np.cos(heading), np.sin(heading)
    qx = np.abs(c * rel[..., 0] + s * rel[..., 1]) - 0.5 * cfg["ego_length"]
    qy = np.abs(-s * rel[..., 0] + c * rel[..., 1]) - 0.5 * cfg["ego_width"]
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    return outside + np.minimum(np.maximum(qx, qy), 0.0)


#: registry: config["ego_shape"] -> signed surface distance (rel (..., 2), heading, config) -> (...)
EGO_SHAPES = {"circle": circle_distance, "rectangle": rectangle_distance}


class ReplayedAgent(Obstacle):
    """A recorded pedestrian, car or cyclist as a highway-env road object (not collidable itself:
    the env's vectorised check handles collisions)."""

    def __init__(self, road, position, heading: float = 0.0, speed: float = 0.0, agent_class: int = 0) -> None:
        super().__init__(road, position, heading, speed)
        self.agent_class = agent_class
        self.collidable = False
        self.check_collisions = False


@dataclass
class AgentGroup:
    """Observed agents of one kind, nearest first. ``cols`` index the replay window's agents."""

    cols: np.ndarray  # (K,)
    rel_pos: np.ndarray  # (K, 2) m, ego frame
    rel_vel: np.ndarray  # (K, 2) m/s, ego frame
    forecast_world: np.ndarray  # (K, H, 2) m, world frame
    forecast_rel: np.ndarray  # (K, H, 2) m, ego frame
    forecast_cov_rel: np.ndarray | None  # (K, H, 2, 2) m^2, ego frame


@dataclass
class Perception:
    ego_features: np.ndarray  # (7,)
    pedestrians: AgentGroup
    vehicles: AgentGroup


_RECORDINGS: dict = {}


def resolve_recording(spec) -> Recording:
    """The ``recording`` config entry as a :class:`Recording`: None = HBS, a path = a CSV in the data
    layer's schema, or a Recording; loaded once per process (raises the data layer's errors)."""
    if isinstance(spec, Recording):
        return spec
    key = None if spec is None else str(Path(spec).expanduser())
    if key not in _RECORDINGS:
        _RECORDINGS[key] = load_hbs() if key is None else load_csv(key)
    return _RECORDINGS[key]


class SharedSpaceEnv(AbstractEnv):
    """Drive from where a recorded car entered the plaza to where it left, among the replayed crowd.

    ``reset(options={"scenario_id": k})`` picks scenario ``k``; otherwise one of the configured
    split's scenarios is drawn with ``self.np_random``. ``options={"start_frame": j}`` lets the ego
    take over at index ``j`` of the car's track instead of 5 (frames ``j-5..j`` are its history);
    the episode then lasts at most the remaining recorded steps plus 15 s. See :meth:`default_config` for every option,
    :mod:`sharedspace_env.observation` for the observation layout and :mod:`sharedspace_env.reward`
    for the reward.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.pop("other_vehicles_type", None)
        config.update(
            {
                # data and scenarios
                "recording": None,  # None = HBS via the data layer; or a CSV path; or a Recording
                "scenario_protocol": "hbs",  # "hbs" (published splits) or "all"
                "split": None,  # "train" | "validation" | "test" | "all"; None: "train" if the protocol has it, else "all"
                "scenario_id": None,  # fixed scenario for every reset (reset options override)
                # training augmentation: > 0 draws the take-over frame uniformly from 5..5+n (capped by
                # the car's track) when reset gets no start_frame; 0 = the published start, frame 5
                "random_start_frames": 0,
                "timeout_margin": 15.0,  # s after the recorded drive's end
                "goal_radius": 2.0,  # m, centre distance
                # training aid: the goal counts only within goal_radius - goal_margin, so a policy learns
                # to aim inside the region rather than at its edge; 0 = the published rule
                "goal_margin": 0.0,  # m
                "plaza_margin": 5.0,  # m around the recorded area before "out of bounds"
                # clock
                "simulation_frequency": 10,  # Hz, kinematics and collision checks
                "policy_frequency": 2,  # Hz, must equal 1 / data dt
                # ego
                "action": {"type": "ContinuousAction", "acceleration_range": (-3.0, 3.0), "steering_range": (-np.pi / 4, np.pi / 4), "speed_range": (0.0, 15 / 3.6)},
                "ego_shape": "rectangle",  # "rectangle" (ego_length x ego_width) or "circle" (ego_radius)
                "ego_length": 4.5,
                "ego_width": 1.8,
                "ego_radius": 1.0,
                # other agents
                "pedestrian_radius": 0.3,
                "vehicle_radius": 1.0,  # other cars as circles
                "cyclist_radius": 0.5,
                "other_vehicles": "collide",  # "collide" | "observe" (visible, no collisions) | "ignore"
                "pedestrian_overlap": "collision",  # "collision" | "intrusion" (human-replay rule)
                "discomfort_distance": 1.0,  # m surface distance: intrusion below it
                # observation
                # closest_approach: two more columns per row; goal_arc, plaza_position: two more ego entries each
                # (see sharedspace_env.observation)
                "observation": {"type": "SharedSpaceObservation", "closest_approach": False, "goal_arc": False,
                                "plaza_position": False},
                "sensor_range": 15.0,
                "max_pedestrians": 60,
                "max_vehicles": 10,
                "forecast_covariance": False,
                "flatten": False,
                # forecasts
                "forecaster": DEFAULT_FORECASTER,  # "pcg" (see sharedspace_env.forecasters for all and why)
                # the checkpoint trained without the env's test-scenario frames, so test episodes do not
                # see forecasts from a model that was fitted on their own pedestrians' futures
                "pcg_name": "pv-cg-env-holdout",
                "pcg_checkpoint": None,
                "pcg_predictor": None,  # an object with Predictor's interface (overrides loading)
                "pcg_context_range": 30.0,  # m: agents the PCG model sees around the ego
                "pcg_precompute": False,  # pcg_cached: forecast every row of the episode at reset
                # reward
                "reward": dict(DEFAULT_REWARD_CONFIG),
                # rendering
                "screen_width": 800,
                "screen_height": 600,
                "render_forecasts": True,
                "render_sensor_range": True,
                "render_reference_path": False,  # draw the recorded (human) car's path of the scenario
                # highway-env road objects of the crowd: written at every rendered frame; with this
                # switch at every sub-step too (for code that reads road.objects; slower)
                "sync_road_objects": False,
            }
        )
        return config

    # ------------------------------------------------------------------ construction and config
    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        self.metadata = dict(type(self).metadata)  # highway-env writes render_fps into it
        self._space_key = None
        self._forecaster_key = None
        self._scenario_key = None
        self._windows: OrderedDict = OrderedDict()
        self._requested_scenario = None
        self._requested_start = None
        self.scenario = None
        self.perception = None
        self._over = False
        super().__init__(config, render_mode)

    def configure(self, config: dict | None) -> None:
        """Merge ``config`` into the current config; unknown keys raise ``KeyError`` listing the valid ones."""
        if config:
            new = copy.copy(self.config)
            for key, value in config.items():
                if key not in new:
                    raise KeyError(f"unknown config key {key!r}; valid keys: {sorted(new)}")
                if key == "reward":
                    unknown = set(value) - set(DEFAULT_REWARD_CONFIG)
                    if unknown:
                        raise KeyError(f"unknown reward keys {sorted(unknown)}; valid: {sorted(DEFAULT_REWARD_CONFIG)}")
                    new["reward"] = {**new["reward"], **value}
                elif key == "action":
                    kind = value.get("type", new["action"]["type"])
                    if kind not in ACTION_TYPES:
                        raise ValueError(f"unknown action type {kind!r}; expected one of {sorted(ACTION_TYPES)}")
                    valid = ACTION_TYPES[kind].OPTIONS
                    unknown = set(value) - valid
                    if unknown:
                        raise KeyError(f"unknown options {sorted(unknown)} for action {kind!r}; valid: {sorted(valid)}")
                    new["action"] = merge_options(new["action"], value)
                elif key == "observation":  # options of the same type merge, like the action's
                    new["observation"] = merge_options(new["observation"], value)
                else:
                    new[key] = value
            self._validate(new)
            self.config = new
        super().configure(None)

    @staticmethod
    def _validate(cfg: dict) -> None:
        choices = {
            "ego_shape": tuple(EGO_SHAPES),
            "other_vehicles": ("collide", "observe", "ignore"),
            "pedestrian_overlap": ("collision", "intrusion"),
        }
        for key, allowed in choices.items():
            if cfg[key] not in allowed:
                raise ValueError(f"config[{key!r}] = {cfg[key]!r}; expected one of {allowed}")
        n = cfg["random_start_frames"]
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
            raise ValueError(f"config['random_start_frames'] must be an integer >= 0 (frames), got {n!r}")
        sim, pol = cfg["simulation_frequency"], cfg["policy_frequency"]
        if not (isinstance(sim, int) and isinstance(pol, int) and sim > 0 and pol > 0 and sim % pol == 0):
            raise ValueError(f"simulation_frequency ({sim}) must be a positive integer multiple of policy_frequency ({pol})")
        for key in ("sensor_range", "goal_radius", "pedestrian_radius", "ego_radius", "ego_length", "ego_width"):
            if not (np.isfinite(cfg[key]) and cfg[key] > 0):
                raise ValueError(f"config[{key!r}] must be a positive number, got {cfg[key]!r}")
        margin = cfg["goal_margin"]
        if not (_is_real(margin) and 0.0 <= margin < cfg["goal_radius"]):
            raise ValueError(f"config['goal_margin'] must be a number in [0, goal_radius = {cfg['goal_radius']!r}) "
                             f"(metres), got {margin!r}")
        for key in ("off_path_weight", "off_path_tolerance"):
            value = cfg["reward"][key]
            if not (_is_real(value) and np.isfinite(value) and value >= 0):
                raise ValueError(f"config['reward'][{key!r}] must be a number >= 0, got {value!r}")
        for key in ("max_pedestrians", "max_vehicles"):
            if not (isinstance(cfg[key], (int, np.integer)) and cfg[key] >= 1):
                raise ValueError(f"config[{key!r}] must be an integer >= 1, got {cfg[key]!r}")

    def define_spaces(self) -> None:
        """Build the observation and action types and spaces, only when their config changed."""
        key = repr(
            (
                self.config["observation"],
                self.config["action"],
                self.config["max_pedestrians"],
                self.config["max_vehicles"],
                self.config["forecast_covariance"],
                self.config["flatten"],
            )
        )
        if key == self._space_key:
            return
        self.observation_type = make_observation_type(self, self.config["observation"])
        self.action_type = make_action_type(self, self.config["action"])
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()
        self._space_key = key

    # ------------------------------------------------------------------ scenarios
    def _ensure_scenarios(self) -> None:
        cfg = self.config
        key = (id(cfg["recording"]) if isinstance(cfg["recording"], Recording) else cfg["recording"], cfg["scenario_protocol"], cfg["timeout_margin"])
        if key == self._scenario_key:
            return
        rec = resolve_recording(cfg["recording"])
        if abs(rec.dt * cfg["policy_frequency"] - 1.0) > 1e-9:
            raise ValueError(f"policy_frequency must equal the data rate 1/dt = {1 / rec.dt:g} Hz, got {cfg['policy_frequency']}")
        self.recording = rec
        self.scenarios = ScenarioSet(rec, cfg["scenario_protocol"], timeout_margin_steps=int(round(cfg["timeout_margin"] / rec.dt)))
        self.data_dt = float(rec.dt)
        pts = rec.positions[rec.present]
        lo, hi = pts.min(0) - cfg["plaza_margin"], pts.max(0) + cfg["plaza_margin"]
        self.plaza_bounds = np.stack([lo, hi])  # (2, 2): [[xmin, ymin], [xmax, ymax]]
        mid = 0.5 * (lo[1] + hi[1])
        lane = StraightLane([lo[0], mid], [hi[0], mid], width=float(hi[1] - lo[1]), line_types=(LineType.CONTINUOUS, LineType.CONTINUOUS), speed_limit=15 / 3.6)
        self._network = RoadNetwork()
        self._network.add_lane("plaza_west", "plaza_east", lane)
        self._windows.clear()
        self._scenario_key = key

    def _window(self, scenario) -> ReplayWindow:
        sid = scenario.scenario_id
        if sid in self._windows:
            self._windows.move_to_end(sid)
            return self._windows[sid]
        w = ReplayWindow.build(self.recording, scenario, FORECAST_HORIZON)
        self._windows[sid] = w
        while len(self._windows) > 64:
            self._windows.popitem(last=False)
        return w

    def _ensure_forecaster(self) -> None:
        cfg = self.config
        key = (cfg["forecaster"], cfg["pcg_name"], cfg["pcg_checkpoint"], id(cfg["pcg_predictor"]), cfg["pcg_context_range"], cfg["pcg_precompute"])
        if key != self._forecaster_key:
            self.forecaster = make_forecaster(cfg)
            self._forecaster_key = key

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = dict(options or {})
        self._requested_scenario = options.pop("scenario_id", None)
        self._requested_start = options.pop("start_frame", None)
        unknown = set(options) - {"config"}
        if unknown:
            raise KeyError(f"unknown reset options {sorted(unknown)}; valid: ['config', 'scenario_id', 'start_frame']")
        return super().reset(seed=seed, options=options or None)

    def _draw_start(self, sc) -> int:
        lo = HISTORY_FRAMES - 1
        hi = min(lo + int(self.config["random_start_frames"]), len(sc.track) - 2)
        return lo if hi <= lo else int(self.np_random.integers(lo, hi + 1))

    def _reset(self) -> None:
        self._ensure_scenarios()
        self._ensure_forecaster()
        cfg = self.config
        sid = self._requested_scenario if self._requested_scenario is not None else cfg["scenario_id"]
        if sid is None:
            split = cfg["split"] or ("train" if "train" in self.scenarios.protocol.splits else "all")
            ids = self.scenarios.split_ids(split)
            if len(ids) == 0:
                raise ValueError(f"split {split!r} has no scenarios in {self.recording.source}")
            sid = int(ids[self.np_random.integers(len(ids))])
        sc = self.scenarios[sid]
        start = sc.check_start(self._requested_start if self._requested_start is not None else self._draw_start(sc))
        self.scenario = sc
        self.start_frame = start  # index into the car's track where the ego takes over
        self.max_steps = sc.steps_from(start)
        self.replay = self._window(sc)
        self._substeps = cfg["simulation_frequency"] // cfg["policy_frequency"]
        self._radii = np.where(
            self.replay.is_pedestrian,
            cfg["pedestrian_radius"],
            np.where(self.replay.agent_class == int(AgentClass.CYCLIST), cfg["cyclist_radius"], cfg["vehicle_radius"]),
        )
        self._check_vehicles = cfg["other_vehicles"] == "collide"

        self.road = Road(network=self._network, vehicles=[], road_objects=[], np_random=self.np_random, record_history=cfg["show_trajectories"])
        pos, heading, speed = sc.start_state(self.data_dt, start)
        ego = self.action_type.vehicle_class(self.road, pos, heading, speed)
        self.action_type.prepare_ego(ego, self)
        ego.LENGTH, ego.WIDTH = (2 * cfg["ego_radius"],) * 2 if cfg["ego_shape"] == "circle" else (cfg["ego_length"], cfg["ego_width"])
        ego.color = EGO_COLOR
        self.road.vehicles.append(ego)
        self.vehicle = ego
        self.goal = Landmark(self.road, sc.goal.copy())
        self.goal.collidable = False
        self.road.objects.append(self.goal)
        self._agent_objects: list[ReplayedAgent] = []

        self._tick = 0
        self._step_count = 0
        self._distance = 0.0
        self._collision = self._vehicle_collision = False
        self._collision_appeared = False
        self._step_row = start
        self._success = self._out_of_bounds = False
        self._over = False
        self.ego_history = sc.track[start - HISTORY_FRAMES + 1 : start + 1].copy()
        self._update_crowd()
        self._goal_distance = float(np.hypot(*(sc.goal - ego.position)))
        self.forecaster.reset(self)
        self._last_terms = {}
        self._perceive()
        if cfg["sync_road_objects"]:
            self.sync_road_objects()

    # ------------------------------------------------------------------ dynamics
    @property
    def data_row(self) -> int:
        """Row of the replay window at the current decision (or the last passed data frame)."""
        return self.start_frame + self._tick // self._substeps

    def _surface_distance(self, points: np.ndarray, ego_pos: np.ndarray, heading) -> np.ndarray:
        """Metres from the ego's outline to ``points (..., M, 2)`` (negative inside).

        ``ego_pos (..., 1, 2)`` or ``(2,)`` and ``heading (..., 1)`` or a float broadcast against the points.
        """
        return EGO_SHAPES[self.config["ego_shape"]](points - ego_pos, heading, self.config)

    def _register_contacts(self, d: np.ndarray, is_ped: np.ndarray, idx: np.ndarray) -> None:
        """Collision flags from surface distances ``d (..., m)`` to window agents ``idx (m,)`` (``is_ped (m,)``).

        A first pedestrian collision whose pedestrians were all absent from the recording at the
        step's decision frame (they appear in it within reach of the car) sets ``collision_appeared``."""
        if self.config["pedestrian_overlap"] == "collision" and is_ped.any() and d[..., is_ped].min() < 0:
            if not self._collision:
                contact = (d[..., is_ped] < 0).reshape(-1, int(is_ped.sum())).any(0)
                new = ~self.replay.present[self._step_row, idx[is_ped]]
                self._collision_appeared = bool(new[contact].all())
            self._collision = True
        if self._check_vehicles and not is_ped.all() and d[..., ~is_ped].min() < 0:
            self._vehicle_collision = True

    def _update_crowd(self) -> None:
        """Crowd state at the current tick (present agents only), and the collision checks against it."""
        S = self._substeps
        w = self.replay
        idx, pos = w.state_at(self.start_frame + self._tick // S, (self._tick % S) / S)
        self._set_decision_crowd(idx, pos, self._surface_distance(pos, self.vehicle.position, self.vehicle.heading))

    def _set_decision_crowd(self, idx, pos, dist) -> None:
        d = dist - self._radii[idx]
        is_ped = self.replay.is_pedestrian[idx]
        self._crowd_idx, self._crowd_pos = idx, pos
        ped_d = d[is_ped]
        self._min_distance = float(ped_d.min()) if ped_d.size else float("inf")
        self._register_contacts(d, is_ped, idx)

    def _intermediate_frames_wanted(self) -> bool:
        if self.viewer is None or not self.enable_auto_render:
            return False
        wrapper = self._record_video_wrapper
        return bool(getattr(wrapper, "recording", False)) if wrapper is not None else self.render_mode == "human"

    def _simulate(self, action: np.ndarray | None = None) -> None:
        """One decision step: ``substeps`` ticks of ego kinematics, collision checks at every tick.

        Fast path: the ego is integrated first, then the crowd is checked at all ticks in one
        vectorised pass. While intermediate frames are rendered, the crowd is updated tick by tick
        instead (same arithmetic, same results).
        """
        dt = 1.0 / self.config["simulation_frequency"]
        if action is not None and not self.config["manual_control"]:
            self.action_type.act(action)
        ego, S, w = self.vehicle, self._substeps, self.replay
        row = self.start_frame + self._tick // S
        self._step_row = row
        track = np.empty((S + 1, 2))
        heading = np.empty(S)
        track[0] = ego.position
        sync = self.config["sync_road_objects"]
        tick_by_tick = sync or self._intermediate_frames_wanted()
        for frame in range(S):
            self.road.act()
            self.road.step(dt)
            self.steps += 1
            track[frame + 1] = ego.position
            heading[frame] = ego.heading
            if tick_by_tick:
                self._tick += 1
                self._update_crowd()
                if sync:
                    self.sync_road_objects()
                if frame < S - 1:
                    self._automatic_rendering()
        if not tick_by_tick:
            self._tick += S
            if S > 1:  # intermediate ticks: agents present at both data frames, interpolated
                idx = w.both_idx[row]
                frac = (np.arange(1, S) / S)[:, None, None]
                pos = w.positions[row, idx] + frac * w.step_delta[row, idx]  # (S-1, m, 2)
                d = self._surface_distance(pos, track[1:S, None, :], heading[: S - 1, None]) - self._radii[idx]
                self._register_contacts(d, w.is_pedestrian[idx], idx)
            idx = w.present_idx[row + 1]
            pos = w.positions[row + 1, idx]
            self._set_decision_crowd(idx, pos, self._surface_distance(pos, track[S], heading[S - 1]))
        self.enable_auto_render = False
        step = np.diff(track, axis=0)
        self._distance += float(np.hypot(step[:, 0], step[:, 1]).sum())
        # the decision state
        self.ego_history = np.concatenate([self.ego_history[1:], ego.position[None]], 0)
        prev = self._goal_distance
        self._goal_distance = float(np.hypot(*(self.scenario.goal - ego.position)))
        self._progress = prev - self._goal_distance
        self._success = self._goal_distance <= self.config["goal_radius"] - self.config["goal_margin"] and not (self._collision or self._vehicle_collision)
        self._out_of_bounds = not ego.on_road  # the plaza lane's own boundary test
        self._perceive()

    def step(self, action):
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        if self._over:
            raise RuntimeError("the episode is over (terminated or truncated); call reset() before step()")
        action = self.action_type.validate(action)
        self._step_count += 1
        obs, reward, terminated, truncated, info = super().step(action)
        self._over = terminated or truncated
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ perception, reward, info
    def _select(self, mask: np.ndarray, d2: np.ndarray, count: int) -> np.ndarray:
        idx = np.nonzero(mask)[0]
        if len(idx) > count:
            idx = idx[np.argpartition(d2[idx], count - 1)[:count]]
        return idx[np.argsort(d2[idx], kind="stable")]

    def _perceive(self) -> None:
        cfg, w, ego = self.config, self.replay, self.vehicle
        c, s = np.cos(ego.heading), np.sin(ego.heading)
        rot = np.array([[c, s], [-s, c]])  # world -> ego frame
        goal_rel = rot @ (self.scenario.goal - ego.position)
        time_left = (self.max_steps - self._step_count) * self.data_dt
        ego_features = np.array([ego.speed, c, s, goal_rel[0], goal_rel[1], self._goal_distance, time_left])

        idx = self._crowd_idx
        rel = self._crowd_pos - ego.position  # (m, 2), present agents only
        d2 = (rel * rel).sum(1)
        in_range = d2 <= cfg["sensor_range"] ** 2
        is_ped = w.is_pedestrian[idx]
        ped_sel = self._select(in_range & is_ped, d2, cfg["max_pedestrians"])
        if cfg["other_vehicles"] == "ignore":
            veh_sel = ped_sel[:0]
        else:
            veh_sel = self._select(in_range & ~is_ped, d2, cfg["max_vehicles"])
        sel = np.concatenate([ped_sel, veh_sel])
        cols = idx[sel]
        ped_cols = cols[: len(ped_sel)]
        mean, cov = self.forecaster.forecast(self, cols)
        row = self.data_row
        rel_pos = rel[sel] @ rot.T
        rel_vel = (w.velocities[row, cols] - ego.velocity) @ rot.T
        if mean is None:  # no forecaster: zero forecast columns
            mean = np.zeros((len(cols), FORECAST_HORIZON, 2))
            fc_rel = np.zeros_like(mean)
        else:
            fc_rel = (mean - ego.position) @ rot.T
        cov_rel = None if cov is None else rot @ cov @ rot.T
        k = len(ped_cols)

        def group(sl: slice) -> AgentGroup:
            return AgentGroup(cols[sl], rel_pos[sl], rel_vel[sl], mean[sl], fc_rel[sl], None if cov_rel is None else cov_rel[sl])

        self.perception = Perception(ego_features, group(slice(0, k)), group(slice(k, None)))

    def _reward(self, action) -> float:
        cfg = self.config
        use_forecast = self.forecaster.provides_forecasts
        hit = forecast_hit_step(self.perception.pedestrians.forecast_world, self.vehicle.position, cfg["reward"]["forecast_collision_distance"]) if use_forecast else 0
        self._last_terms = reward_terms(
            cfg["reward"],
            collision=self._collision,
            vehicle_collision=self._vehicle_collision,
            success=self._success,
            out_of_bounds=self._out_of_bounds,
            min_distance=self._min_distance,
            discomfort_distance=cfg["discomfort_distance"],
            speed=self.vehicle.speed,
            progress=self._progress,
            steering=self.action_type.steering_effort(action),
            reversing=self.action_type.reversing(),
            hit_step=hit,
            off_path=self._off_path(),
        )
        return float(sum(self._last_terms.values()))

    def _off_path(self) -> float:
        """Metres from the ego to the recorded car's track; 0 when the off-path term is off (saves the search)."""
        if not self.config["reward"]["off_path_weight"]:
            return 0.0
        return float(distance_to_polyline(self.vehicle.position, self.scenario.track)[0])

    def _is_terminated(self) -> bool:
        return bool(self._collision or self._vehicle_collision or self._success or self._out_of_bounds)

    def _is_truncated(self) -> bool:
        return bool(self._step_count >= self.max_steps and not self._is_terminated())

    def _info(self, obs, action=None) -> dict:
        sc = self.scenario
        return {
            "scenario_id": sc.scenario_id,
            "agent_id": sc.agent_id,
            "split": sc.split,
            "start_frame": self.start_frame,
            "step": self._step_count,
            "time": self._step_count * self.data_dt,
            "is_success": bool(self._success),
            "collision": bool(self._collision),
            # the pedestrians hit were not in the recording at this step's decision: no one could see them coming
            "collision_appeared": bool(self._collision_appeared),
            "vehicle_collision": bool(self._vehicle_collision),
            "out_of_bounds": bool(self._out_of_bounds),
            "timeout": self._is_truncated(),
            "min_distance": self._min_distance,
            "intrusion": bool(self._min_distance < self.config["discomfort_distance"]),
            "speed": float(self.vehicle.speed),
            "distance_travelled": self._distance,
            "distance_to_goal": self._goal_distance,
            "rewards": dict(self._last_terms),
        }

    # ------------------------------------------------------------------ rendering
    def sync_road_objects(self) -> list[ReplayedAgent]:
        """Write the current crowd into :class:`ReplayedAgent` road objects (for viewers and highway-env APIs)."""
        idx = self._crowd_idx
        while len(self._agent_objects) < len(idx):
            self._agent_objects.append(ReplayedAgent(self.road, np.zeros(2)))
        objs = self._agent_objects[: len(idx)]
        S = self._substeps
        vel = self.replay.velocities[self.start_frame + self._tick // S]
        pos = self._crowd_pos
        for i, (obj, j) in enumerate(zip(objs, idx)):
            obj.position = pos[i].copy()
            obj.agent_class = int(self.replay.agent_class[j])
            v = vel[j]
            obj.speed = float(np.hypot(v[0], v[1]))
            obj.heading = float(np.arctan2(v[1], v[0]))
            r = self._radii[j]
            obj.LENGTH = obj.WIDTH = 2 * r
        self.road.objects = [self.goal] + objs
        return objs

    def render(self):
        if self.render_mode is not None and self.viewer is None:
            from .rendering import SharedSpaceViewer

            self.viewer = SharedSpaceViewer(self)
        return super().render()

    def _automatic_rendering(self) -> None:
        """Intermediate frames only while a RecordVideo wrapper records (or in a human window)."""
        if self.viewer is None or not self.enable_auto_render:
            return
        wrapper = self._record_video_wrapper
        if wrapper is not None:
            if getattr(wrapper, "recording", False):
                wrapper._capture_frame()
        elif self.render_mode == "human":
            self.render()


def make(**config) -> gym.Env:
    """Shortcut: ``gymnasium.make("SharedSpace-v0", config=config)``."""
    return gym.make("SharedSpace-v0", config=config)
