"""``SharedSpace-v0``: drive a recorded HBS car's route among the recorded pedestrians.

A highway-env :class:`~highway_env.envs.common.abstract.AbstractEnv`: the plaza is one
``StraightLane`` as wide as the recorded area, the ego a highway-env ``Vehicle`` subclass driven by
an action type from :mod:`sharedspace_env.action`, the goal a ``Landmark``. Pedestrians, other cars
and cyclists are replayed from the recording, interpolated on an integer clock
(:mod:`sharedspace_env.replay`), unless ``config["pedestrians"]`` makes the pedestrians react to the ego
(:mod:`sharedspace_env.pedestrians`); the dense crowd arrays are authoritative, and
:class:`ReplayedAgent` road objects mirror them whenever a viewer draws the scene. Collisions are
checked every simulation tick with a vectorised distance test (pedestrian radius 0.3 m; the ego a
rectangle, or a 1 m circle in paper mode).

Clock: decisions at the data rate (``policy_frequency`` = 2 Hz = 1 / data dt), kinematics at
``simulation_frequency`` (10 Hz). Decision step ``i`` moves the ego from data frame
``start + i - 1`` to ``start + i``.
"""

from __future__ import annotations

import os
import sys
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

from predictor.data import DATASETS, AgentClass, Dataset, Recording, check_rate, load_dataset
from predictor.data.driving import timeout_steps

from .action import make_action_type
from .config import (
    OBSERVATION,
    PEDESTRIANS,
    ConfigError,
    apply_config,
    default_config,
    did_you_mean,
    merge_options,  # noqa: F401  (public here: agents.config imports it from this module)
)
from .forecasters import FORECAST_HORIZON, forecaster_options, make_forecaster
from .metrics import STANDING_SPEED
from .observation import make_observation_type
from .pedestrians import DEVIATED, CrowdRealism, EpisodeCrowd, make_pedestrian_model
from .replay import ReplayWindow
from .reward import forecast_hit_step, reward_terms
from .scenarios import HISTORY_FRAMES, ScenarioSet, distance_to_polyline, start_check
from .scoring import FORECAST_MISS_DISTANCE, ForecastLog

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


#: datasets loaded by name or path, once per process
_RECORDINGS: dict = {}


def resolve_dataset(spec) -> Dataset:
    """The ``dataset`` config entry as a :class:`~predictor.data.Dataset`: ``"hbs"`` (or None), ``"dut"``, a
    registered name, a CSV path (one or many ``scene_id``), a Recording, a list of Recordings or a Dataset;
    names and paths are loaded once per process (raises the data layer's one-line errors)."""
    if isinstance(spec, (Dataset, Recording)) or (isinstance(spec, (list, tuple)) and spec):
        return load_dataset(spec)
    key = "hbs" if spec is None else os.fspath(spec)
    if key.strip().lower() not in DATASETS:
        key = str(Path(key).expanduser())
    if key not in _RECORDINGS:
        _RECORDINGS[key] = load_dataset(key)
    return _RECORDINGS[key]


def resolve_recording(spec) -> Recording:
    """The recording of a single-scene ``dataset`` / ``recording`` config entry (None = HBS, a CSV path, a
    Recording); a dataset of several scenes is a ``ValueError`` (use :func:`resolve_dataset`)."""
    if isinstance(spec, Recording):
        return spec
    ds = resolve_dataset(spec)
    if len(ds) != 1:
        raise ValueError(f"{ds.name} has {len(ds)} scenes; resolve_recording needs one (use resolve_dataset)")
    return ds.scenes[0]


def start_check_of(config: dict):
    """The degenerate-start rule (:func:`sharedspace_env.scenarios.start_check`) with the env's ego
    outline, pedestrian radius and goal radius."""
    shape = EGO_SHAPES[config["ego_shape"]]

    def clearance(points: np.ndarray, position: np.ndarray, heading: float) -> np.ndarray:
        return shape(points - position, heading, config)

    return start_check(config["goal_radius"], clearance, config["pedestrian_radius"])


#: the config keys a ScenarioSet depends on (rebuilt when one changes)
SCENARIO_KEYS = ("scenario_protocol", "timeout_margin", "goal_radius", "ego_shape", "ego_length", "ego_width",
                 "ego_radius", "pedestrian_radius", "policy_frequency")


def build_scenarios(config: dict, dataset: Dataset | None = None) -> ScenarioSet:
    """The :class:`ScenarioSet` an env with ``config`` uses (``config["dataset"]`` unless ``dataset`` is
    given): the data-rate check, the protocol, the timeout margin and the degenerate-start rule."""
    ds = resolve_dataset(config["dataset"]) if dataset is None else dataset
    pf = config["policy_frequency"]
    check_rate(ds.dt, 1.0 / pf, what=f"SharedSpace-v0 (policy_frequency {pf} Hz: one decision per data frame)",
               source=f"dataset {ds.name}")
    protocol = config["scenario_protocol"] or ("scene" if ds.split_mode == "scene" else "hbs")
    return ScenarioSet(ds, protocol, timeout_margin_steps=timeout_steps(ds.dt, config["timeout_margin"]),
                       check_start=start_check_of(config))


class SharedSpaceEnv(AbstractEnv):
    """Drive from where a recorded car entered the plaza to where it left, among the replayed crowd.

    ``reset(options={"scenario_id": k})`` picks scenario ``k``; otherwise one of the configured
    split's scenarios is drawn with ``self.np_random``. ``options={"start_frame": j}`` lets the ego
    take over at index ``j`` of the car's track instead of 5 (frames ``j-5..j`` are its history);
    the episode then lasts at most the remaining recorded steps plus 15 s. See :meth:`default_config` for every option,
    :mod:`sharedspace_env.observation` for the observation layout and :mod:`sharedspace_env.reward`
    for the reward.
    """

    #: render_fps: frames of a human window and of gymnasium's RecordVideo come at every simulation tick
    #: (see :meth:`update_metadata`)
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    @classmethod
    def default_config(cls) -> dict:
        """Every config key's default, generated from :data:`sharedspace_env.config.ENV_SCHEMA`
        (``docs/environment.md`` lists them with types, ranges and units)."""
        return default_config()

    # ------------------------------------------------------------------ construction and config
    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        modes = type(self).metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ConfigError(f"render_mode = {render_mode!r}{did_you_mean(render_mode, modes)}: expected None or one "
                              f"of {', '.join(repr(m) for m in modes)}")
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
        """Apply ``config`` on top of the current config, every value checked
        (:func:`sharedspace_env.config.apply_config`): a bad value raises
        :class:`~sharedspace_env.config.ConfigError` (a ``ValueError``), an unknown key
        :class:`~sharedspace_env.config.UnknownConfigKey` (a ``KeyError``), each naming the key."""
        if config:
            self.config = apply_config(self.config, config)
        super().configure(None)

    def update_metadata(self, video_real_time_ratio: int = 1) -> None:
        """``render_fps`` = ``simulation_frequency``: a human window and a recording video wrapper get a
        frame at every simulation tick (real time; ``video_real_time_ratio`` > 1 plays faster)."""
        self.metadata["render_fps"] = video_real_time_ratio * self.config["simulation_frequency"]

    @property
    def observation_options(self) -> dict:
        """The observation's complete options (``config["observation"]``, defaults filled)."""
        return OBSERVATION.options(self.config["observation"])

    @property
    def forecaster_options(self) -> dict:
        """The forecaster's complete options: ``{"type": name, **options}`` (a name in the config is the type
        with its default options; ``checkpoint="auto"`` resolved for the configured dataset)."""
        return forecaster_options(self.config)

    def define_spaces(self) -> None:
        """Build the observation and action types and spaces, only when their config changed."""
        key = repr((self.config["observation"], self.config["action"]))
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
        spec = cfg["dataset"]
        data_key = id(spec) if isinstance(spec, (Dataset, Recording, list, tuple)) else spec
        key = (data_key, *(repr(cfg[k]) for k in SCENARIO_KEYS))
        if key == self._scenario_key:
            return
        self.dataset = resolve_dataset(spec)
        self.scenarios = build_scenarios(cfg, self.dataset)
        self.data_dt = float(self.dataset.dt)
        self._plazas: dict[int, tuple] = {}
        self._use_scene(0)
        self._windows.clear()
        self._scenario_key = key

    def _use_scene(self, index: int) -> None:
        """Make scene ``index`` of the dataset the current one: its recording, plaza bounds and road network."""
        if index not in self._plazas:
            rec = self.dataset.scenes[index]
            pts = rec.positions[rec.present]
            margin = self.config["plaza_margin"]
            lo, hi = pts.min(0) - margin, pts.max(0) + margin
            mid = 0.5 * (lo[1] + hi[1])
            lane = StraightLane([lo[0], mid], [hi[0], mid], width=float(hi[1] - lo[1]),
                                line_types=(LineType.CONTINUOUS, LineType.CONTINUOUS), speed_limit=15 / 3.6)
            network = RoadNetwork()
            network.add_lane("plaza_west", "plaza_east", lane)
            self._plazas[index] = (rec, np.stack([lo, hi]), network)
        # plaza_bounds (2, 2) m: [[xmin, ymin], [xmax, ymax]]
        self.recording, self.plaza_bounds, self._network = self._plazas[index]

    def _window(self, scenario) -> ReplayWindow:
        sid = scenario.scenario_id
        if sid in self._windows:
            self._windows.move_to_end(sid)
            return self._windows[sid]
        w = ReplayWindow.build(self.dataset.scenes[scenario.scene_index], scenario, FORECAST_HORIZON)
        self._windows[sid] = w
        while len(self._windows) > 64:
            self._windows.popitem(last=False)
        return w

    def _ensure_forecaster(self) -> None:
        options = self.forecaster_options
        key = repr({k: (id(v) if k == "predictor" and v is not None else v) for k, v in options.items()})
        if key != self._forecaster_key:
            self.forecaster = make_forecaster(self.config)
            self._forecaster_key = key

    @property
    def pedestrian_options(self) -> dict:
        """The pedestrian model's complete options: ``{"type": name, **options}``."""
        return PEDESTRIANS.options(self.config["pedestrians"])

    def _ensure_pedestrian_model(self) -> None:
        cfg = self.config
        key = repr((self.pedestrian_options, self.data_dt, cfg["ego_shape"], cfg["ego_length"], cfg["ego_width"],
                    cfg["ego_radius"], cfg["pedestrian_radius"], cfg["simulation_frequency"], cfg["policy_frequency"]))
        if key != getattr(self, "_pedestrian_key", None):
            self.pedestrian_model = make_pedestrian_model(cfg, self.data_dt)
            self._pedestrian_key = key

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
            split = cfg["split"] or ("train" if "train" in self.scenarios.split_names else "all")
            ids = self.scenarios.split_ids(split)
            if len(ids) == 0:
                raise ValueError(f"split {split!r} has no scenarios in {self.dataset.name}")
            sid = int(ids[self.np_random.integers(len(ids))])
        sc = self.scenarios[sid]
        self._use_scene(sc.scene_index)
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
        # the crowd as it actually is: the recording itself under "replay", else the episode's reactive crowd
        self._ensure_pedestrian_model()
        if self.pedestrian_model.reactive:
            self.crowd = EpisodeCrowd(self.pedestrian_model, self.replay, start, self._substeps, sc.track)
            self.crowd_positions, self.crowd_velocities = self.crowd.positions, self.crowd.velocities
        else:
            self.crowd = None
            self.crowd_positions, self.crowd_velocities = self.replay.positions, self.replay.velocities
        self._realism = CrowdRealism(self.replay.num_agents, DEVIATED)

        self.road = Road(network=self._network, vehicles=[], road_objects=[], np_random=self.np_random,
                         record_history=cfg["show_trajectories"])
        pos, heading, speed = sc.start_state(self.data_dt, start)
        ego = self.action_type.vehicle_class(self.road, pos, heading, speed)
        self.action_type.prepare_ego(ego, self)
        ego.LENGTH, ego.WIDTH = ((2 * cfg["ego_radius"],) * 2 if cfg["ego_shape"] == "circle"
                                 else (cfg["ego_length"], cfg["ego_width"]))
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
        self._contact = None
        self._step_row = start
        self._step_speeds = np.full(self._substeps, abs(float(ego.speed)))
        self._forecast_log = ForecastLog(FORECAST_HORIZON)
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

    def _register_contacts(self, d: np.ndarray, is_ped: np.ndarray, idx: np.ndarray, pos: np.ndarray,
                           ticks: np.ndarray) -> None:
        """Collision flags from surface distances ``d (T, m)`` to window agents ``idx (m,)`` (``is_ped (m,)``)
        at positions ``pos (T, m, 2)``, at ticks ``ticks (T,)`` of the step (1..S; 0 at a reset).

        The first pedestrian collision is recorded (:meth:`_first_contact`): ``collision_appeared`` when
        every pedestrian in contact was absent at the step's decision frame, ``collision_standing`` when
        the ego stood (below ``STANDING_SPEED``) through the step up to the contact."""
        if self.config["pedestrian_overlap"] == "collision" and is_ped.any() and d[:, is_ped].min() < 0:
            if not self._collision:
                self._first_contact(d[:, is_ped], idx[is_ped], pos[:, is_ped], ticks)
            self._collision = True
        if self._check_vehicles and not is_ped.all() and d[:, ~is_ped].min() < 0:
            self._vehicle_collision = True

    def _first_contact(self, d, cols, pos, ticks) -> None:
        inside = d < 0  # (T, m)
        t = int(np.argmax(inside.any(1)))
        hit = inside[t]
        tick = int(ticks[t])
        new = ~self.replay.present[self._step_row, cols]
        self._collision_appeared = bool(new[hit].all())
        speeds = self._step_speeds[: max(tick, 1)]
        self._contact = {"tick": tick, "cols": cols[hit], "positions": pos[t, hit],
                         "standing": bool(speeds.max() < STANDING_SPEED), "row": self._step_row}

    def _update_crowd(self) -> None:
        """Crowd state at the current tick (present agents only), and the collision checks against it."""
        S = self._substeps
        ego = self.vehicle
        if self.crowd is not None and self._tick > 0:
            idx, pos = self.crowd.tick(self._tick, ego.position, ego.heading, ego.velocity)
        else:
            idx, pos = self.replay.state_at(self.start_frame + self._tick // S, (self._tick % S) / S)
        self._set_decision_crowd(idx, pos, self._surface_distance(pos, ego.position, ego.heading),
                                 (self._tick - 1) % S + 1 if self._tick else 0)

    def _set_decision_crowd(self, idx, pos, dist, tick: int) -> None:
        d = dist - self._radii[idx]
        is_ped = self.replay.is_pedestrian[idx]
        self._crowd_idx, self._crowd_pos = idx, pos
        ped_d = d[is_ped]
        self._min_distance = float(ped_d.min()) if ped_d.size else float("inf")
        self._register_contacts(d[None], is_ped, idx, pos[None], np.array([tick]))
        if tick in (0, self._substeps):  # a decision state: how far the pedestrians are off their recording
            row = self.data_row
            cols = idx[is_ped]
            dev = self.crowd.deviation[row, cols] if self.crowd is not None else np.zeros(len(cols))
            self._realism.add(cols, dev)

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
        velocity = np.empty((S, 2))
        track[0] = ego.position
        sync = self.config["sync_road_objects"]
        tick_by_tick = sync or self._intermediate_frames_wanted()
        self._step_speeds[:] = np.inf
        for frame in range(S):
            self.road.act()
            self.road.step(dt)
            self.steps += 1
            track[frame + 1] = ego.position
            heading[frame] = ego.heading
            velocity[frame] = ego.velocity
            self._step_speeds[frame] = abs(float(ego.speed))
            if tick_by_tick:
                self._tick += 1
                self._update_crowd()
                if sync:
                    self.sync_road_objects()
                if frame < S - 1:
                    self._automatic_rendering()
        if not tick_by_tick:
            if self.crowd is not None:  # the reactive crowd, tick by tick after the ego's ticks
                ticks = [self.crowd.tick(self._tick + k, track[k], heading[k - 1], velocity[k - 1])
                         for k in range(1, S + 1)]
            self._tick += S
            if S > 1:  # intermediate ticks: agents present at both data frames, interpolated
                idx = w.both_idx[row]
                if self.crowd is not None:
                    pos = np.stack([p for _, p in ticks[:-1]])
                else:
                    frac = (np.arange(1, S) / S)[:, None, None]
                    pos = w.positions[row, idx] + frac * w.step_delta[row, idx]  # (S-1, m, 2)
                d = self._surface_distance(pos, track[1:S, None, :], heading[: S - 1, None]) - self._radii[idx]
                self._register_contacts(d, w.is_pedestrian[idx], idx, pos, np.arange(1, S))
            idx = w.present_idx[row + 1]
            pos = ticks[-1][1] if self.crowd is not None else w.positions[row + 1, idx]
            self._set_decision_crowd(idx, pos, self._surface_distance(pos, track[S], heading[S - 1]), S)
        self.enable_auto_render = False
        step = np.diff(track, axis=0)
        self._distance += float(np.hypot(step[:, 0], step[:, 1]).sum())
        # the decision state
        self.ego_history = np.concatenate([self.ego_history[1:], ego.position[None]], 0)
        prev = self._goal_distance
        self._goal_distance = float(np.hypot(*(self.scenario.goal - ego.position)))
        self._progress = prev - self._goal_distance
        self._success = (self._goal_distance <= self.config["goal_radius"] - self.config["goal_margin"]
                         and not (self._collision or self._vehicle_collision))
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
        if self._over:  # scored after the fact: what the pedestrians then did is known now
            info["forecast_scores"] = self.forecast_scores()
        return obs, reward, terminated, truncated, info

    def forecast_scores(self) -> dict:
        """How the forecasts the policy saw this episode compare with what the pedestrians then did
        (:meth:`sharedspace_env.scoring.ForecastLog.scores`): only frames the episode reached count."""
        return self._forecast_log.scores(self.crowd_positions, self.replay.present, self.data_row)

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

        sensing = self.observation_type
        idx = self._crowd_idx
        rel = self._crowd_pos - ego.position  # (m, 2), present agents only
        d2 = (rel * rel).sum(1)
        in_range = d2 <= sensing.sensor_range ** 2
        is_ped = w.is_pedestrian[idx]
        ped_sel = self._select(in_range & is_ped, d2, sensing.num_pedestrians)
        if cfg["other_vehicles"] == "ignore":
            veh_sel = ped_sel[:0]
        else:
            veh_sel = self._select(in_range & ~is_ped, d2, sensing.num_vehicles)
        sel = np.concatenate([ped_sel, veh_sel])
        cols = idx[sel]
        ped_cols = cols[: len(ped_sel)]
        mean, cov = self.forecaster.forecast(self, cols)
        row = self.data_row
        rel_pos = rel[sel] @ rot.T
        rel_vel = (self.crowd_velocities[row, cols] - ego.velocity) @ rot.T
        if mean is None:  # no forecaster: zero forecast columns
            mean = np.zeros((len(cols), FORECAST_HORIZON, 2))
            fc_rel = np.zeros_like(mean)
        else:
            fc_rel = (mean - ego.position) @ rot.T
        cov_rel = None if cov is None else rot @ cov @ rot.T
        k = len(ped_cols)
        if self.forecaster.provides_forecasts and k:
            self._forecast_log.add(row, ped_cols, mean[:k], None if cov is None else cov[:k])

        def group(sl: slice) -> AgentGroup:
            return AgentGroup(cols[sl], rel_pos[sl], rel_vel[sl], mean[sl], fc_rel[sl],
                              None if cov_rel is None else cov_rel[sl])

        self.perception = Perception(ego_features, group(slice(0, k)), group(slice(k, None)))

    def _reward(self, action) -> float:
        cfg = self.config
        use_forecast = self.forecaster.provides_forecasts
        hit = forecast_hit_step(self.perception.pedestrians.forecast_world, self.vehicle.position,
                                cfg["reward"]["forecast_collision_distance"]) if use_forecast else 0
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
        contact = self._contact
        return {
            "scenario_id": sc.scenario_id,
            "scene_id": sc.scene_id,
            "agent_id": sc.agent_id,
            "split": sc.split,
            "start_frame": self.start_frame,
            "step": self._step_count,
            "time": self._step_count * self.data_dt,
            "is_success": bool(self._success),
            "collision": bool(self._collision),
            # the pedestrians hit were not in the recording at this step's decision: no one could see them coming
            "collision_appeared": bool(self._collision_appeared),
            "collision_standing": bool(contact is not None and contact["standing"]),
            "collision_unavoidable": bool(contact is not None and (self._collision_appeared or contact["standing"])),
            "collision_forecast": self._collision_forecast(),
            "vehicle_collision": bool(self._vehicle_collision),
            "out_of_bounds": bool(self._out_of_bounds),
            "timeout": self._is_truncated(),
            "min_distance": self._min_distance,
            "intrusion": bool(self._min_distance < self.config["discomfort_distance"]),
            "speed": float(self.vehicle.speed),
            "distance_travelled": self._distance,
            "distance_to_goal": self._goal_distance,
            "rewards": dict(self._last_terms),
            "pedestrians": {"model": self.pedestrian_model.name, **self._realism.summary()},
        }

    def _collision_forecast(self) -> dict:
        """What the forecast of the contact step's decision said about the pedestrians of the first
        collision: ``observed``, how many of them that decision observed (and forecast); ``error`` m, the
        smallest distance between a colliding pedestrian's forecast position at the contact time
        (interpolated between its position at the decision and the first forecast step) and where it was
        at the contact (inf: none forecast); ``missed``: a forecaster ran and ``error`` exceeds
        :data:`~sharedspace_env.scoring.FORECAST_MISS_DISTANCE` or none of them was forecast. 0 / inf /
        False without a collision."""
        out = {"observed": 0, "error": float("inf"), "missed": False}
        contact = self._contact
        if contact is None or not self.forecaster.provides_forecasts:
            return out
        error = self._forecast_log.contact_error(contact["row"], contact["cols"], contact["positions"],
                                                 contact["tick"] / self._substeps, self.crowd_positions)
        observed = int(np.isfinite(error).sum())
        out["observed"] = observed
        if observed:
            out["error"] = float(np.nanmin(error))
        out["missed"] = not observed or out["error"] > FORECAST_MISS_DISTANCE
        return out

    # ------------------------------------------------------------------ rendering
    def sync_road_objects(self) -> list[ReplayedAgent]:
        """Write the current crowd into :class:`ReplayedAgent` road objects (for viewers and highway-env APIs)."""
        idx = self._crowd_idx
        while len(self._agent_objects) < len(idx):
            self._agent_objects.append(ReplayedAgent(self.road, np.zeros(2)))
        objs = self._agent_objects[: len(idx)]
        S = self._substeps
        vel = self.crowd_velocities[self.start_frame + self._tick // S]
        pos = self._crowd_pos
        for i, (obj, j) in enumerate(zip(objs, idx, strict=True)):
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
        if self._record_video_wrapper is None and self.render_mode == "rgb_array":
            wrapper = _calling_video_recorder(self)
            if wrapper is not None:  # gymnasium's RecordVideo: hand it every simulation tick too
                self._record_video_wrapper = wrapper  # its fps (render_fps at its construction) stays
        frame = super().render()
        if self.viewer is not None:
            self.viewer.check_frame(frame)
        return frame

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


def _calling_video_recorder(env) -> object | None:
    """The gymnasium ``RecordVideo`` wrapper of ``env`` whose frame capture is calling ``render()``, if any.

    gymnasium's wrapper renders once per step; highway-env's hook (``set_record_video_wrapper``) lets
    the env hand it the frames between decisions too. Attaching the hook when the wrapper first
    captures a frame gives every recording the simulation's frame rate without user code."""
    try:
        from gymnasium.wrappers import RecordVideo
    except ImportError:  # pragma: no cover - gymnasium without the wrapper
        return None
    frame = sys._getframe(2)
    for _ in range(16):  # the wrapper's _capture_frame, through any wrappers in between
        if frame is None:
            return None
        caller = frame.f_locals.get("self")
        if isinstance(caller, RecordVideo) and caller.unwrapped is env:
            return caller
        frame = frame.f_back
    return None


class SharedSpacePaperEnv(SharedSpaceEnv):
    """``SharedSpacePaper-v0``: ``SharedSpace-v0`` under the published benchmark's rules (:data:`PAPER_CONFIG`:
    unicycle ego, 1 m circle, other vehicles ignored), highway-env's variant convention."""

    @classmethod
    def default_config(cls) -> dict:
        return apply_config(super().default_config(), PAPER_CONFIG)


def make(**config) -> gym.Env:
    """Shortcut: ``gymnasium.make("SharedSpace-v0", config=config)``."""
    return gym.make("SharedSpace-v0", config=config)
