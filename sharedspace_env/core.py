"""The batched simulation core of ``SharedSpace-v0``: N episodes stepped at once in numpy.

:class:`SharedSpaceCore` holds the state of N independent episodes as arrays (the ego of episode
``i`` is row ``i``) and steps them all in one pass: ego kinematics for every action type of
:mod:`sharedspace_env.action` (the kinematic bicycle of ``ContinuousAction`` as the env's
``BicycleEgo`` integrates it, the paper's ``Unicycle`` with its options, the recorded human driver
``Replay``), the crowd through a :class:`~sharedspace_env.crowd.CrowdModel`, collision checks at
every simulation tick (ego circle or rectangle, the ``pedestrian_overlap`` and ``other_vehicles``
rules, ``collision_appeared``), intrusion and minimum distance, goal, out of bounds, timeout, every
reward term of :mod:`sharedspace_env.reward`, the observation of :mod:`sharedspace_env.observation`
(every option) and the info dict. The only Python loops on the step path run over the ticks of one
decision (5) and the forecast horizon (6); per-episode Python work happens at resets only (drawing a
scenario from the episode's own ``np.random.Generator``, which is what reproduces the single env's
draws for the same seeds).

It reproduces the single env (:class:`sharedspace_env.env.SharedSpaceEnv`) value for value:
``python -m sharedspace_env.equivalence`` checks every observation, reward and info entry on the HBS
test scenarios. Its configuration is the env's: :meth:`CoreSpec.from_env_config` builds a
single env from the same config dict (so validation, defaults, scenarios, spaces and the forecaster's
model are the env's own) and reads what the core needs from it.

>>> spec = CoreSpec.from_env_config({**PAPER_CONFIG, "forecaster": "pcg_cached", "split": "test"})
>>> core = SharedSpaceCore(spec, num_envs=64)
>>> out = core.reset(seeds=list(range(64)))             # out.obs["pedestrians"]: (64, 60, 16)
>>> step = core.step(np.zeros((64, 2)), autoreset="same_step")

Most users want the vector envs of :mod:`sharedspace_env.vector` instead.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from predictor.data import AgentClass

from .crowd import CROWD_MODELS, CrowdModel, CrowdState, CrowdTable, EgoTrack
from .forecast_cache import BATCH_FORECASTERS
from .forecasters import FORECAST_HORIZON
from .metrics import STANDING_SPEED
from .observation import CURVATURE_BOUND, OBSERVATION_KEYS
from .pedestrians import DEVIATED
from .replay import ReplayWindow
from .scenarios import HISTORY_FRAMES
from .scoring import FORECAST_MISS_DISTANCE, BatchForecastLog

#: the autoreset modes of :meth:`SharedSpaceCore.step`
AUTORESET_MODES = ("next_step", "same_step", "disabled")


def _pair(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``np.stack([x, y], -1)`` for two arrays of one shape (less overhead on the step path)."""
    out = np.empty(x.shape + (2,))
    out[..., 0] = x
    out[..., 1] = y
    return out


def _did_you_mean(name: str, valid) -> str:
    close = difflib.get_close_matches(str(name), [str(v) for v in valid], n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


# ---------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LaneGeometry:
    """The plaza lane of every scene: highway-env's ``StraightLane.on_lane`` test, metres.

    Attributes (leading axis: the dataset's scenes): ``start``, ``direction``, ``direction_lateral``
    (S, 2); ``length``, ``width`` (S,); ``vehicle_length`` highway-env's ``VEHICLE_LENGTH``.
    """

    start: np.ndarray
    direction: np.ndarray
    direction_lateral: np.ndarray
    length: np.ndarray
    width: np.ndarray
    vehicle_length: float

    @classmethod
    def of_lanes(cls, lanes) -> "LaneGeometry":
        """From the ``StraightLane`` of each scene."""
        return cls(np.array([ln.start for ln in lanes], float), np.array([ln.direction for ln in lanes], float),
                   np.array([ln.direction_lateral for ln in lanes], float),
                   np.array([ln.length for ln in lanes], float), np.array([ln.width for ln in lanes], float),
                   float(lanes[0].VEHICLE_LENGTH))

    def on_lane(self, positions: np.ndarray, scenes: np.ndarray) -> np.ndarray:
        """``positions (n, 2)`` on the lanes of ``scenes (n,)`` -> (n,) bool, as ``lane.on_lane(position)``."""
        delta = positions - self.start[scenes]
        d, dl = self.direction[scenes], self.direction_lateral[scenes]
        lon = delta[:, 0] * d[:, 0] + delta[:, 1] * d[:, 1]
        lat = delta[:, 0] * dl[:, 0] + delta[:, 1] * dl[:, 1]
        on_width = np.abs(lat) <= self.width[scenes] / 2 + 0
        return on_width & (-self.vehicle_length <= lon) & (lon < self.length[scenes] + self.vehicle_length)


#: the single envs the core can mirror, by name (``CoreSpec.from_env_config(..., env=name)``)
ENV_CLASSES = {"SharedSpace-v0": "SharedSpaceEnv", "SharedSpacePaper-v0": "SharedSpacePaperEnv"}


@dataclass(frozen=True, eq=False)
class CoreSpec:
    """Everything the core needs from an env config, resolved by the single env itself.

    Build with :meth:`from_env_config`; ``config`` is the single env's resolved config dict,
    ``dataset`` its :class:`~predictor.data.Dataset` (each scenario runs on the recording of its own
    scene), ``plaza_bounds (S, 2, 2)`` m and ``lane`` the plaza of each scene.
    """

    config: dict
    dataset: Any
    scenarios: Any
    data_dt: float
    substeps: int
    sim_dt: float
    plaza_bounds: np.ndarray
    lane: LaneGeometry
    action_type: str
    action_params: dict
    ego_shape: str
    ego_length: float
    ego_width: float
    ego_radius: float
    ego_model_length: float  # the bicycle's wheelbase-like LENGTH: the rectangle's length, or 2 * radius
    pedestrian_radius: float
    vehicle_radius: float
    cyclist_radius: float
    other_vehicles: str
    pedestrian_overlap: str
    discomfort_distance: float
    goal_radius: float
    goal_margin: float
    split: str
    scenario_id: int | None
    random_start_frames: int
    max_pedestrians: int
    max_vehicles: int
    sensor_range: float
    forecast_covariance: bool
    flatten: bool
    closest_approach: bool
    goal_arc: bool
    plaza_position: bool
    observation_space: Any
    action_space: Any
    forecaster: str
    provides_forecasts: bool
    predictor: Any
    context_range: float
    reward: dict
    pedestrians: dict | None = None  # {"type": crowd model name, **options}
    env_id: str = "SharedSpace-v0"

    @property
    def recordings(self) -> tuple:
        """The recording of every scene of the dataset."""
        return tuple(self.dataset.scenes)

    @property
    def recording(self):
        """The first scene's recording (the only one of a single-recording dataset)."""
        return self.dataset.scenes[0]

    @classmethod
    def from_env_config(cls, config: dict | None = None, *, env: str = "SharedSpace-v0") -> "CoreSpec":
        """The spec of the single env ``env`` (``"SharedSpace-v0"`` or ``"SharedSpacePaper-v0"``) made
        with ``config``.

        A single :class:`~sharedspace_env.env.SharedSpaceEnv` is made from the same config, so the
        env's schema (nested options, the deprecated flat keys with their warning, the ``dataset`` key
        and its alias), validation, defaults, scenario set, spaces and forecaster model are the core's.
        Raises the env's own errors for a bad config.
        """
        from . import env as env_module

        if env not in ENV_CLASSES:
            raise ValueError(f"env {env!r}{_did_you_mean(env, ENV_CLASSES)}: the batched core mirrors one of "
                             f"{', '.join(repr(e) for e in ENV_CLASSES)}")
        env_class = getattr(env_module, ENV_CLASSES[env])
        user = dict(config or {})
        own = user.get("pedestrians")  # a crowd model only the core has (registered in CROWD_MODELS)
        own = dict(own) if isinstance(own, dict) else ({"type": own} if isinstance(own, str) else None)
        from .pedestrians import PEDESTRIAN_MODELS

        core_only = own is not None and own.get("type") in CROWD_MODELS and own.get("type") not in PEDESTRIAN_MODELS
        template = env_class(config={**user, "pedestrians": "replay"} if core_only else user)
        try:
            # the env's checked options with its defaults filled (a core-only model's options as given)
            pedestrians = own if core_only else dict(template.pedestrian_options)
            kind = pedestrians.get("type")
            if kind not in CROWD_MODELS:
                raise ValueError(f"the batched core does not implement pedestrian model {kind!r}"
                                 f"{_did_you_mean(kind, CROWD_MODELS)}; it has {sorted(CROWD_MODELS)}")
            return cls._from_env(template, pedestrians, env)
        finally:
            template.close()

    @classmethod
    def _from_env(cls, env, pedestrians: dict, env_id: str) -> "CoreSpec":
        cfg = env.config
        kind = env.config["action"]["type"]
        at = env.action_type
        if kind == "ContinuousAction":
            params = {"acceleration_range": tuple(float(v) for v in at.acceleration_range),
                      "steering_range": tuple(float(v) for v in at.steering_range),
                      "speed_range": tuple(float(v) for v in at.speed_range)}
        elif kind == "Unicycle":
            params = {"speed_range": tuple(float(v) for v in at.speed_range),
                      "max_heading_change": float(at.max_heading_change)}
        elif kind == "Replay":
            params = {}
        else:
            raise ValueError(f"the batched core does not implement action type {kind!r}; it has {sorted(KINEMATICS)}")
        forecast = env.forecaster_options
        forecaster = forecast["type"]
        if forecaster not in BATCH_FORECASTERS:
            raise ValueError(f"the batched core does not implement forecaster {forecaster!r}; "
                             f"it has {sorted(BATCH_FORECASTERS)}")
        obs = env.observation_options
        lanes, bounds = [], []
        for index in range(len(env.dataset.scenes)):  # the env's own plaza of every scene
            env._use_scene(index)
            lanes.append(env._network.get_lane(("plaza_west", "plaza_east", 0)))
            bounds.append(np.array(env.plaza_bounds, dtype=np.float64))
        env._use_scene(env.scenario.scene_index)
        circle = cfg["ego_shape"] == "circle"
        return cls(
            config=dict(cfg),
            dataset=env.dataset,
            scenarios=env.scenarios,
            data_dt=float(env.data_dt),
            substeps=int(cfg["simulation_frequency"] // cfg["policy_frequency"]),
            sim_dt=1.0 / cfg["simulation_frequency"],
            plaza_bounds=np.stack(bounds),
            lane=LaneGeometry.of_lanes(lanes),
            action_type=kind,
            action_params=params,
            ego_shape=cfg["ego_shape"],
            ego_length=float(cfg["ego_length"]),
            ego_width=float(cfg["ego_width"]),
            ego_radius=float(cfg["ego_radius"]),
            ego_model_length=float(2 * cfg["ego_radius"] if circle else cfg["ego_length"]),
            pedestrian_radius=float(cfg["pedestrian_radius"]),
            vehicle_radius=float(cfg["vehicle_radius"]),
            cyclist_radius=float(cfg["cyclist_radius"]),
            other_vehicles=cfg["other_vehicles"],
            pedestrian_overlap=cfg["pedestrian_overlap"],
            discomfort_distance=float(cfg["discomfort_distance"]),
            goal_radius=float(cfg["goal_radius"]),
            goal_margin=float(cfg["goal_margin"]),
            split=cfg["split"] or ("train" if "train" in env.scenarios.split_names else "all"),
            scenario_id=cfg["scenario_id"],
            random_start_frames=int(cfg["random_start_frames"]),
            max_pedestrians=int(obs["max_pedestrians"]),
            max_vehicles=int(obs["max_vehicles"]),
            sensor_range=float(obs["sensor_range"]),
            forecast_covariance=bool(obs["forecast_covariance"]),
            flatten=bool(obs["flatten"]),
            closest_approach=bool(obs["closest_approach"]),
            goal_arc=bool(obs["goal_arc"]),
            plaza_position=bool(obs["plaza_position"]),
            observation_space=env.observation_space,
            action_space=env.action_space,
            forecaster=forecaster,
            provides_forecasts=bool(env.forecaster.provides_forecasts),
            predictor=getattr(env.forecaster, "predictor", None),
            context_range=float(forecast.get("context_range", 30.0)),
            reward=dict(cfg["reward"]),
            pedestrians=pedestrians,
            env_id=env_id,
        )


# ---------------------------------------------------------------------------------------------
# scenarios
# ---------------------------------------------------------------------------------------------
class ScenarioTable:
    """The scenarios of a :class:`~sharedspace_env.scenarios.ScenarioSet` as arrays (index = position
    in ascending scenario id).

    Attributes:
        ids, agent_id, column, first_frame, max_steps, length: (S,) int.
        scene: (S,) int, the scene of each scenario (index into the dataset's scenes).
        split, scene_id: (S,) object (str or None; str).
        track: (S, L_max, 2) metres, each car's track padded with its last position.
        goal: (S, 2) metres.
    """

    def __init__(self, scenarios) -> None:
        self.scenario_set = scenarios
        self.ids = np.asarray(scenarios.ids, dtype=np.int64)
        self.scenarios = [scenarios[int(i)] for i in self.ids]
        self.index_of = {int(i): k for k, i in enumerate(self.ids)}
        self.agent_id = np.array([sc.agent_id for sc in self.scenarios], dtype=np.int64)
        self.column = np.array([sc.column for sc in self.scenarios], dtype=np.int64)
        self.first_frame = np.array([sc.first_frame for sc in self.scenarios], dtype=np.int64)
        self.max_steps = np.array([sc.max_steps for sc in self.scenarios], dtype=np.int64)
        self.length = np.array([len(sc.track) for sc in self.scenarios], dtype=np.int64)
        self.split = np.array([sc.split for sc in self.scenarios], dtype=object)
        self.scene = np.array([sc.scene_index for sc in self.scenarios], dtype=np.int64)
        self.scene_id = np.array([sc.scene_id for sc in self.scenarios], dtype=object)
        L = int(self.length.max())
        self.track = np.empty((len(self.ids), L, 2))
        for k, sc in enumerate(self.scenarios):
            self.track[k, : len(sc.track)] = sc.track
            self.track[k, len(sc.track) :] = sc.track[-1]
        self.goal = self.track[np.arange(len(self.ids)), self.length - 1].copy()

    def __len__(self) -> int:
        return len(self.ids)


# ---------------------------------------------------------------------------------------------
# ego kinematics, one class per action type
# ---------------------------------------------------------------------------------------------
class _Kinematics:
    """Ego kinematics of one action type over the core's state arrays."""

    def __init__(self, spec: CoreSpec) -> None:
        self.spec = spec

    def reset(self, core: "SharedSpaceCore", envs: np.ndarray) -> None:
        """After the recorded start state was written for ``envs``."""

    def act(self, core: "SharedSpaceCore", actions: np.ndarray) -> None:
        """A new decision: ``actions (N, 2)`` validated and clipped."""

    def tick(self, core: "SharedSpaceCore", k: int) -> None:
        """Sub-tick ``k`` (0-based) of the decision: update ``core.position/heading/speed``."""
        raise NotImplementedError

    def steering_effort(self, actions: np.ndarray) -> np.ndarray:
        return np.abs(actions[:, 1])

    def reversing(self, core: "SharedSpaceCore") -> np.ndarray:
        return core.speed < 0


class BicycleKinematics(_Kinematics):
    """``ContinuousAction`` on the env's ``BicycleEgo``: highway-env's kinematic bicycle, the speed
    clamped into the speed range after every sub-step."""

    def __init__(self, spec) -> None:
        super().__init__(spec)
        p = spec.action_params
        self.acc_range, self.steer_range = p["acceleration_range"], p["steering_range"]
        self.v_min, self.v_max = p["speed_range"]
        self.half_length = spec.ego_model_length / 2

    def reset(self, core, envs):
        core.speed[envs] = np.clip(core.speed[envs], self.v_min, self.v_max)
        core.acceleration[envs] = 0.0
        core.steering[envs] = 0.0

    def act(self, core, actions):
        a, s = self.acc_range, self.steer_range
        core.acceleration = a[0] + (actions[:, 0] - -1.0) * (a[1] - a[0]) / (1.0 - -1.0)  # highway-env's lmap
        core.steering = s[0] + (actions[:, 1] - -1.0) * (s[1] - s[0]) / (1.0 - -1.0)

    def tick(self, core, k):
        dt = self.spec.sim_dt
        v = core.speed
        # highway-env's clip_actions (it rewrites the stored action)
        acc = core.acceleration
        acc = np.where(v > self.v_max, np.minimum(acc, 1.0 * (self.v_max - v)),
                       np.where(v < self.v_min, np.maximum(acc, 1.0 * (self.v_min - v)), acc))
        core.acceleration = acc
        beta = np.arctan(0.5 * np.tan(core.steering))
        h = core.heading + beta
        core.position = core.position + _pair(v * np.cos(h) * dt, v * np.sin(h) * dt)
        core.heading = core.heading + v * np.sin(beta) / self.half_length * dt
        core.speed = np.minimum(np.maximum(v + acc * dt, self.v_min), self.v_max)


class UnicycleKinematics(_Kinematics):
    """The paper's unicycle: each decision sets the speed and turns the heading at its first tick."""

    def __init__(self, spec) -> None:
        super().__init__(spec)
        self.lo, self.hi = spec.action_params["speed_range"]
        self.max_turn = spec.action_params["max_heading_change"]

    def reset(self, core, envs):
        core.pending_turn[envs] = 0.0

    def act(self, core, actions):
        core.speed = self.lo + (actions[:, 0] + 1.0) * (self.hi - self.lo) / 2.0
        core.pending_turn = actions[:, 1] * self.max_turn

    def tick(self, core, k):
        if k == 0:  # the decision's turn, at its first tick
            turn = core.pending_turn
            core.heading = np.where(turn != 0, core.heading + turn, core.heading)
            core.pending_turn = np.zeros_like(turn)
        step = core.speed * self.spec.sim_dt
        core.position = core.position + _pair(step * np.cos(core.heading), step * np.sin(core.heading))


class ReplayKinematics(_Kinematics):
    """The recorded car (the human-driver reference), interpolated between data frames; it stays at
    its last position once its track ends. Actions are ignored."""

    def tick(self, core, k):
        S = self.spec.substeps
        table = core.scenario_table
        scn = core.scenario
        L = table.length[scn]
        t = core.tick + k + 1  # ticks since reset, this one included
        seg = core.start + (t - 1) // S
        row = core.start + t // S
        frac = (t % S) / S
        track = table.track
        last = L - 1
        p_row = track[scn, np.minimum(row, last)]
        p_next = track[scn, np.minimum(row + 1, last)]
        interp = np.where((frac == 0.0)[:, None], p_row, p_row + frac[:, None] * (p_next - p_row))
        d = track[scn, np.minimum(seg + 1, last)] - track[scn, np.minimum(seg, last)]
        speed = np.hypot(d[:, 0], d[:, 1]) / self.spec.data_dt
        ended = seg + 1 >= L
        core.position = np.where(ended[:, None], track[scn, last], interp)
        core.speed = np.where(ended, 0.0, speed)
        core.heading = np.where(~ended & (speed > 0), np.arctan2(d[:, 1], d[:, 0]), core.heading)

    def steering_effort(self, actions):
        return np.zeros(len(actions))

    def reversing(self, core):
        return np.zeros(core.num_envs, dtype=bool)


#: registry: config["action"]["type"] -> kinematics class
KINEMATICS: dict[str, type[_Kinematics]] = {
    "ContinuousAction": BicycleKinematics,
    "Unicycle": UnicycleKinematics,
    "Replay": ReplayKinematics,
}


# ---------------------------------------------------------------------------------------------
# the batch outputs
# ---------------------------------------------------------------------------------------------
@dataclass
class Scene:
    """The perception inputs of ``n`` envs at their current decision state (gathered, so the state
    may change afterwards, e.g. by a reset).

    The observed agents are ``R`` rows over all envs, in env order and nearest first within an env:
    row ``r`` is crowd slot ``row_slot[r]`` of env ``row_env[r]`` (an index into this scene's ``n``
    envs), observation row ``row_out[r]`` of its group (pedestrians or vehicles).
    """

    envs: np.ndarray  # (n,) env indices of the core
    ego_position: np.ndarray  # (n, 2) m
    heading: np.ndarray  # (n,) rad
    speed: np.ndarray  # (n,) m/s
    ego_history: np.ndarray  # (n, O, 2) m
    goal: np.ndarray  # (n, 2) m
    plaza_centre: np.ndarray  # (n, 2) m, the centre of the scenario's plaza
    goal_distance: np.ndarray  # (n,) m
    time_left: np.ndarray  # (n,) s
    crowd: CrowdState  # (n, K) slots
    row_env: np.ndarray  # (R,) int
    row_slot: np.ndarray  # (R,) int
    row_out: np.ndarray  # (R,) int
    row_is_pedestrian: np.ndarray  # (R,) bool
    row_positions: np.ndarray  # (R, 2) m world
    row_velocities: np.ndarray  # (R, 2) m/s world


@dataclass
class ResetBatch:
    """What ``reset`` returns for the reset envs ``envs (k,)``: observations (leading axis k) and the
    info dict as arrays (k,) (``"rewards"`` is empty at a reset, as in the single env)."""

    envs: np.ndarray
    obs: Any
    info: dict


@dataclass
class StepBatch:
    """What ``step`` returns.

    ``stepped (n,)``: envs that took a step; ``obs``, ``reward``, ``terminated``, ``truncated`` and
    ``info`` have leading axis n (the state after the step, before any reset). ``reset``: the envs
    reset in this call (``ResetBatch``, or None): with ``"next_step"`` the envs whose episode had
    ended (they did not step); with ``"same_step"`` the envs whose episode ended in this step (their
    final observation is in ``obs``).
    """

    stepped: np.ndarray
    obs: Any
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict
    reset: ResetBatch | None


#: info keys of the single env, in its order
INFO_KEYS = ("scenario_id", "scene_id", "agent_id", "split", "start_frame", "step", "time", "is_success", "collision",
             "collision_appeared", "collision_standing", "collision_unavoidable", "collision_forecast",
             "vehicle_collision", "out_of_bounds", "timeout", "min_distance", "intrusion", "speed",
             "distance_travelled", "distance_to_goal", "rewards", "pedestrians", "forecast_scores")
#: reward terms, in the single env's order (the reward is their sum in this order)
REWARD_TERMS = ("event", "intrusion", "progress", "forecast_collision", "steering", "reversing", "off_path")


# ---------------------------------------------------------------------------------------------
# the core
# ---------------------------------------------------------------------------------------------
class SharedSpaceCore:
    """N episodes of ``SharedSpace-v0`` as arrays.

    :param spec: from :meth:`CoreSpec.from_env_config`.
    :param num_envs: N.
    :param forecast_cache_dir: directory of the ``pcg_cached`` forecast table (default: the user
        cache; False: memory only).
    :param progress: show a progress bar while the forecast table is computed.
    :param forecast_diagnostics: True (default): the in-loop forecast diagnostics of the single env:
        every forecast scored against what the pedestrians then did (``forecast_scores`` in an ended
        episode's info) and the forecast error at a collision (``collision_forecast``). False: neither
        is computed nor in the info (training reads neither, and they are nearly half of a step with
        precomputed forecasts). Observations, rewards and every other info are the same.

    State arrays (leading axis N): ``position (N, 2)`` m, ``heading`` rad, ``speed`` m/s, ...
    An episode that has ended may be stepped once more (e.g. inside a vector env's step); its values
    are then meaningless until it is reset.
    """

    def __init__(self, spec: CoreSpec, num_envs: int, *, forecast_cache_dir=None, progress: bool = False,
                 forecast_diagnostics: bool = True) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.spec = spec
        self.num_envs = N = int(num_envs)
        self.forecast_cache_dir = forecast_cache_dir
        self.progress = progress
        self.forecast_diagnostics = bool(forecast_diagnostics)
        self.scenario_table = ScenarioTable(spec.scenarios)
        scenes = spec.recordings  # each scenario replays its own scene's recording
        windows = [ReplayWindow.build(scenes[sc.scene_index], sc, FORECAST_HORIZON)
                   for sc in self.scenario_table.scenarios]
        crowd = dict(spec.pedestrians or {"type": "replay"})
        self.crowd: CrowdModel = CROWD_MODELS[crowd.pop("type")](CrowdTable(windows), N, spec.substeps, spec, **crowd)
        self.kinematics = KINEMATICS[spec.action_type](spec)
        # radius by agent class + 1 (padding slots -1 get 0)
        radius = np.zeros(max(int(c) for c in AgentClass) + 2)
        radius[int(AgentClass.PEDESTRIAN) + 1] = spec.pedestrian_radius
        radius[int(AgentClass.VEHICLE) + 1] = spec.vehicle_radius
        radius[int(AgentClass.CYCLIST) + 1] = spec.cyclist_radius
        self._radius = radius
        # the farthest an agent's centre can be from the ego's centre in contact (+ 1 mm against rounding)
        circle = spec.ego_shape == "circle"
        extent = spec.ego_radius if circle else 0.5 * float(np.hypot(spec.ego_length, spec.ego_width))
        self._tick_reach = extent + float(radius.max()) + 1e-3
        split_ids = spec.scenarios.split_ids(spec.split) if spec.split else spec.scenarios.ids
        self._split_ids = np.asarray(split_ids, dtype=np.int64)
        self._rngs: list = [None] * N
        self._init_observation()
        # state
        self.scenario = np.zeros(N, np.int64)
        self.start = np.full(N, HISTORY_FRAMES - 1, np.int64)
        self.max_steps = np.ones(N, np.int64)
        self.step_count = np.zeros(N, np.int64)
        self.tick = np.zeros(N, np.int64)
        self.position = np.zeros((N, 2))
        self.heading = np.zeros(N)
        self.speed = np.zeros(N)
        self.acceleration = np.zeros(N)
        self.steering = np.zeros(N)
        self.pending_turn = np.zeros(N)
        self.ego_history = np.zeros((N, HISTORY_FRAMES, 2))
        self.distance = np.zeros(N)
        self.goal_distance = np.zeros(N)
        self.progress_made = np.zeros(N)
        self.min_distance = np.full(N, np.inf)
        self.collision = np.zeros(N, bool)
        self.vehicle_collision = np.zeros(N, bool)
        self.collision_appeared = np.zeros(N, bool)
        self.collision_standing = np.zeros(N, bool)
        self.collision_fc_observed = np.zeros(N, np.int64)
        self.collision_fc_error = np.full(N, np.inf)
        self.collision_fc_missed = np.zeros(N, bool)
        self._contact_tick = np.zeros(N, np.int64)
        self._reset_contacts: dict[int, np.ndarray] = {}
        self._step_speeds = np.zeros((spec.substeps, N))
        M1 = self.crowd.table.max_agents + 1
        self.dev_sum, self.dev_count, self.dev_max = np.zeros(N), np.zeros(N, np.int64), np.zeros(N)
        self.seen, self.peak = np.zeros((N, M1), bool), np.zeros((N, M1))
        self.success = np.zeros(N, bool)
        self.out_of_bounds = np.zeros(N, bool)
        self.over = np.ones(N, bool)  # no episode yet
        self.started = np.zeros(N, bool)
        self._crowd_state: CrowdState | None = None
        self.forecaster = BATCH_FORECASTERS[spec.forecaster](self)
        self.forecast_log = BatchForecastLog(N, FORECAST_HORIZON, spec.max_pedestrians, M1 - 1,
                                             self.forecaster.provides_covariance)

    # -------------------------------------------------------------------------- observation setup
    def _init_observation(self) -> None:
        spec = self.spec
        space = spec.observation_space
        P, V = spec.max_pedestrians, spec.max_vehicles
        ego_len = 7 + 2 * spec.goal_arc + 2 * spec.plaza_position
        H = FORECAST_HORIZON
        self.row_width = 4 + 2 * H + 3 * H * spec.forecast_covariance + 2 * spec.closest_approach
        W = self.row_width
        if spec.flatten:
            lo, hi = space.low, space.high
            sizes = {"ego": ego_len, "pedestrians": P * W, "pedestrians_mask": P, "vehicles": V * W, "vehicles_mask": V}
            bounds, at = {}, 0
            for key in OBSERVATION_KEYS:
                bounds[key] = (lo[at : at + sizes[key]], hi[at : at + sizes[key]])
                at += sizes[key]
            ego_lo, ego_hi = bounds["ego"]
            rows = bounds["pedestrians" if P else "vehicles"]
            row_lo, row_hi = rows[0][:W], rows[1][:W]
        else:
            ego_lo, ego_hi = space["ego"].low, space["ego"].high
            rows = space["pedestrians" if P else "vehicles"]
            row_lo, row_hi = (rows.low[0], rows.high[0]) if rows.shape[0] else (np.zeros(W), np.zeros(W))
        self._ego_lo, self._ego_hi = np.asarray(ego_lo, np.float32), np.asarray(ego_hi, np.float32)
        self._row_lo, self._row_hi = np.asarray(row_lo, np.float32), np.asarray(row_hi, np.float32)
        self._plaza_centre = spec.plaza_bounds.mean(axis=1)  # (S, 2) m, the centre of each scene's plaza

    # -------------------------------------------------------------------------- geometry
    def surface_distance(self, rel: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Metres from the ego's outline to points at ``rel (..., 2)`` from its centre (negative
        inside); ``heading`` broadcast against ``rel[..., 0]``."""
        spec = self.spec
        if spec.ego_shape == "circle":
            return np.hypot(rel[..., 0], rel[..., 1]) - spec.ego_radius
        c, s = np.cos(heading), np.sin(heading)
        qx = np.abs(c * rel[..., 0] + s * rel[..., 1]) - 0.5 * spec.ego_length
        qy = np.abs(-s * rel[..., 0] + c * rel[..., 1]) - 0.5 * spec.ego_width
        outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
        return outside + np.minimum(np.maximum(qx, qy), 0.0)

    def _contacts(self, d: np.ndarray, env: np.ndarray, agent_class: np.ndarray, appeared: np.ndarray | None,
                  envs=None, *, agents: np.ndarray, positions: np.ndarray, ticks: np.ndarray) -> None:
        """Collision flags from surface distances ``d (T, P)`` or ``(P,)`` m (ticks first) to ``P`` agents
        (window columns ``agents (P,)``, at ``positions (T, P, 2)`` / ``(P, 2)``) of envs ``env (P,)``
        (indices into ``envs``, default all), at ticks ``ticks (T,)`` of the step (1..S; 0: a reset).

        ``appeared (P,)`` at a step's decision tick: a first pedestrian collision counts as
        ``collision_appeared`` when every pedestrian hit was absent at the step's decision frame.
        None: the agents were all present at that frame (ticks between frames, a reset state). A first
        collision also records ``collision_standing`` and what the step's forecast said
        (:meth:`_first_contacts`)."""
        n = self.num_envs if envs is None else len(envs)
        ix = slice(None) if envs is None else envs
        inside = (d < 0).any(axis=tuple(range(d.ndim - 1))) if d.ndim > 1 else d < 0  # (P,)
        is_ped = agent_class == int(AgentClass.PEDESTRIAN)
        if self.spec.pedestrian_overlap == "collision":
            ped = inside & is_ped
            hit = np.zeros(n, bool)
            hit[env[ped]] = True
            before = self.collision[ix]
            first = hit & ~before
            if first.any():
                new = np.zeros(n, bool)
                if appeared is not None:  # every pedestrian hit had just appeared
                    old = np.zeros(n, bool)
                    old[env[ped & ~appeared]] = True
                    new = ~old
                self.collision_appeared[ix] = np.where(first, new, self.collision_appeared[ix])
                self._first_contacts(d, env, is_ped, first, ix, agents, positions, ticks)
            self.collision[ix] = before | hit
        if self.spec.other_vehicles == "collide":
            veh = inside & ~is_ped
            if veh.any():
                hit = np.zeros(n, bool)
                hit[env[veh]] = True
                self.vehicle_collision[ix] = self.vehicle_collision[ix] | hit

    def _first_contacts(self, d, env, is_ped, first, ix, agents, positions, ticks) -> None:
        """The first pedestrian collision of the envs ``first`` (over the ``ix`` envs): its tick, whether
        the ego stood through the step up to it, and the forecast of the step's decision about the
        pedestrians in contact (as the single env's ``_first_contact`` and ``_collision_forecast``)."""
        S = self.spec.substeps
        d2 = d[None] if d.ndim == 1 else d
        pos = positions[None] if positions.ndim == 2 else positions
        inside = (d2 < 0) & is_ped[None] & first[env][None]  # (T, P)
        pairs = np.nonzero(inside.any(0))[0]
        t_pair = inside[:, pairs].argmax(0)  # each pair's first tick row
        n = len(first)
        t_env = np.full(n, d2.shape[0], np.int64)
        np.minimum.at(t_env, env[pairs], t_pair)
        hit = pairs[inside[t_env[env[pairs]], pairs]]  # the pairs in contact at their env's first contact tick
        idx = np.nonzero(first)[0]
        tick = np.asarray(ticks, np.int64)[t_env[idx]]
        envs = np.arange(self.num_envs)[ix][idx]  # core env indices
        speeds = np.maximum.accumulate(self._step_speeds, axis=0)[np.maximum(tick - 1, 0), envs]
        speeds = np.where(tick == 0, np.abs(self.speed[envs]), speeds)
        self.collision_standing[envs] = speeds < STANDING_SPEED
        self._contact_tick[envs] = tick
        he = np.arange(self.num_envs)[ix][env[hit]]
        if tick.min() == 0:  # at a reset: the forecasts come after the contacts (:meth:`_reset_contact_forecasts`)
            for e in np.unique(he).tolist():
                self._reset_contacts[e] = agents[hit][he == e]
        if not self.spec.provides_forecasts or not self.forecast_diagnostics or tick.max() == 0:
            return
        at = ~np.isin(he, envs[tick == 0])
        he, hit = he[at], hit[at]
        err = self.forecast_log.contact_errors(he, self.step_count[he], agents[hit],
                                               pos[t_env[env[hit]], hit], self._contact_tick[he] / S)
        best = np.full(self.num_envs, np.inf)
        np.minimum.at(best, he, err)
        observed = np.zeros(self.num_envs, np.int64)
        np.add.at(observed, he, np.isfinite(err))
        done = envs[tick > 0]
        self.collision_fc_error[done] = best[done]
        self.collision_fc_observed[done] = observed[done]
        self.collision_fc_missed[done] = (observed[done] == 0) | (best[done] > FORECAST_MISS_DISTANCE)

    def _reset_contact_forecasts(self, scene: "Scene") -> None:
        """The collision forecast of envs that start in contact: the reset decision's forecast of the
        pedestrians in contact puts them where they are (error 0) if it forecast them."""
        if not self._reset_contacts:
            return
        for j, e in enumerate(scene.envs.tolist()):  # the few envs that started in contact
            cols = self._reset_contacts.pop(e, None)
            if cols is None or not self.spec.provides_forecasts:
                continue
            rows = (scene.row_env == j) & scene.row_is_pedestrian
            seen = np.isin(cols, scene.crowd.agent[j, scene.row_slot[rows]])
            n = int(seen.sum())
            self.collision_fc_observed[e] = n
            self.collision_fc_error[e] = 0.0 if n else np.inf
            self.collision_fc_missed[e] = n == 0

    def _decision_contacts(self, state: CrowdState, envs, appeared: bool) -> None:
        """Minimum pedestrian distance and contacts at the decision state of ``envs`` (None: all)."""
        ix = slice(None) if envs is None else envs
        e, k = np.nonzero(state.present)
        cls = state.agent_class[e, k]
        rel = state.positions[e, k] - self.position[ix][e]
        d = self.surface_distance(rel, self.heading[ix][e]) - self._radius[cls + 1]
        n = len(state.present)
        ped = cls == int(AgentClass.PEDESTRIAN)
        nearest = np.full(n, np.inf)
        if ped.any():  # pairs are env-major: one minimum per run of an env's pedestrians
            pe, pd = e[ped], d[ped]
            starts = np.concatenate([[0], np.nonzero(pe[1:] != pe[:-1])[0] + 1])
            nearest[pe[starts]] = np.minimum.reduceat(pd, starts)
        self.min_distance[ix] = nearest
        self._contacts(d, e, cls, state.appeared[e, k] if appeared else None, envs, agents=state.agent[e, k],
                       positions=state.positions[e, k], ticks=np.array([self.spec.substeps if appeared else 0]))
        self._realism(state, ix)

    def _realism(self, state: CrowdState, ix) -> None:
        """How far the pedestrians of a decision state are off their recording (``info["pedestrians"]``)."""
        ped = state.present & (state.agent_class == int(AgentClass.PEDESTRIAN))
        envs = np.arange(self.num_envs)[ix]
        self.dev_count[envs] += ped.sum(1)
        e, k = np.nonzero(ped)
        self.seen[envs[e], state.agent[e, k]] = True
        moved = ped & (state.deviation > 0)
        if not moved.any():  # a replayed crowd: the sums, maxima and peaks stay as they are
            return
        dev = np.where(moved, state.deviation, 0.0)  # == where(ped, deviation, 0): deviations are >= 0
        self.dev_sum[envs] += dev.sum(1)
        self.dev_max[envs] = np.maximum(self.dev_max[envs], dev.max(1))
        e, k = np.nonzero(moved)
        np.maximum.at(self.peak, (envs[e], state.agent[e, k]), dev[e, k])

    # -------------------------------------------------------------------------- reset
    def _resolve(self, envs: np.ndarray, seeds, scenario_ids, start_frames) -> tuple[np.ndarray, np.ndarray]:
        """(scenario index (k,), start track index (k,)) for each reset env, drawn from its own
        generator as the single env draws them."""
        from gymnasium.utils import seeding

        spec, table = self.spec, self.scenario_table
        scn = np.empty(len(envs), np.int64)
        start = np.empty(len(envs), np.int64)
        for j, e in enumerate(envs):  # per reset only: each env's own random stream
            e = int(e)
            seed = seeds[j]
            if seed is not None or self._rngs[e] is None:
                self._rngs[e], _ = seeding.np_random(seed)
            rng = self._rngs[e]
            sid = scenario_ids[j] if scenario_ids[j] is not None else spec.scenario_id
            if sid is None:
                if len(self._split_ids) == 0:
                    raise ValueError(f"split {spec.split!r} has no scenarios in {spec.dataset.name}")
                sid = int(self._split_ids[rng.integers(len(self._split_ids))])
            try:
                sc = spec.scenarios[sid]
            except KeyError as exc:
                raise KeyError(f"env {e}: {exc.args[0]}") from None
            s = start_frames[j]
            if s is None:
                lo = HISTORY_FRAMES - 1
                hi = min(lo + spec.random_start_frames, len(sc.track) - 2)
                s = lo if hi <= lo else int(rng.integers(lo, hi + 1))
            try:
                s = sc.check_start(s)
            except ValueError as exc:
                raise ValueError(f"env {e}: {exc}") from None
            scn[j] = table.index_of[int(sc.scenario_id)]
            start[j] = s
        return scn, start

    def _reset_state(self, envs: np.ndarray, scn: np.ndarray, start: np.ndarray) -> None:
        table, spec = self.scenario_table, self.spec
        self.scenario[envs] = scn
        self.start[envs] = start
        self.max_steps[envs] = table.max_steps[scn] - (start - (HISTORY_FRAMES - 1))
        track = table.track
        d = track[scn, start] - track[scn, start - 1]
        self.position[envs] = track[scn, start]
        self.heading[envs] = np.arctan2(d[:, 1], d[:, 0])
        self.speed[envs] = np.hypot(d[:, 0], d[:, 1]) / spec.data_dt
        self.kinematics.reset(self, envs)
        self.ego_history[envs] = track[scn[:, None], start[:, None] + np.arange(-(HISTORY_FRAMES - 1), 1)[None, :]]
        self.step_count[envs] = 0
        self.tick[envs] = 0
        self.distance[envs] = 0.0
        for flag in (self.collision, self.vehicle_collision, self.collision_appeared, self.success, self.out_of_bounds,
                     self.collision_standing, self.collision_fc_missed):
            flag[envs] = False
        self.collision_fc_observed[envs] = 0
        self.collision_fc_error[envs] = np.inf
        for a in (self.dev_sum, self.dev_count, self.dev_max, self.seen, self.peak):
            a[envs] = 0
        for e in np.asarray(envs).tolist():
            self._reset_contacts.pop(e, None)
        self.forecast_log.reset(envs)
        self.over[envs] = False
        self.started[envs] = True
        self.progress_made[envs] = 0.0
        self.crowd.reset(envs, scn, start)
        state = self.crowd.decision_state(envs)
        if self._crowd_state is None:
            self._crowd_state = self.crowd.decision_state()
        fields = {}
        for name in state.__dataclass_fields__:  # fresh arrays: a scene gathered before may still read the old ones
            value = getattr(self._crowd_state, name).copy()
            value[envs] = getattr(state, name)
            fields[name] = value
        self._crowd_state = CrowdState(**fields)
        self._decision_contacts(state, envs, appeared=False)
        g = table.goal[scn] - self.position[envs]
        self.goal_distance[envs] = np.hypot(g[:, 0], g[:, 1])

    def reset(self, envs: Sequence[int] | np.ndarray | None = None, *, seeds: Sequence[int | None] | int | None = None,
              scenario_ids: Sequence[int | None] | None = None,
              start_frames: Sequence[int | None] | None = None) -> ResetBatch:
        """Start new episodes in ``envs`` (default all).

        :param seeds: one per env (None: keep the env's generator, or make a random one); an int
            ``s`` means ``s, s + 1, ...`` (Gymnasium's convention).
        :param scenario_ids: one per env (None: the config's ``scenario_id``, else a draw from the split).
        :param start_frames: one per env (None: 5, or a draw within ``random_start_frames``).
        """
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs, dtype=np.int64).reshape(-1)
        k = len(envs)
        if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
            seeds = [int(seeds) + i for i in range(k)]
        seeds = [None] * k if seeds is None else list(seeds)
        scenario_ids = [None] * k if scenario_ids is None else list(scenario_ids)
        start_frames = [None] * k if start_frames is None else list(start_frames)
        for name, values in (("seeds", seeds), ("scenario_ids", scenario_ids), ("start_frames", start_frames)):
            if len(values) != k:
                raise ValueError(f"{name} must have one entry per reset env ({k}), got {len(values)}")
        scn, start = self._resolve(envs, seeds, scenario_ids, start_frames)
        self._reset_state(envs, scn, start)
        scene = self._scene(envs)
        mean, cov = self.forecaster.compute(self.forecaster.request(scene))
        self._log_forecasts(scene, mean, cov)
        return ResetBatch(envs, self._observe(scene, mean, cov), self._info(scene, None))

    # -------------------------------------------------------------------------- forecasts scored in the loop
    def _log_forecasts(self, scene: "Scene", mean, cov, keep: np.ndarray | None = None) -> None:
        """The forecasts of the scene's observed pedestrians (of its envs ``keep``, default all), into the
        in-loop scoring log."""
        if mean is None or not self.forecaster.provides_forecasts or not self.forecast_diagnostics:
            return
        keep = np.ones(len(scene.envs), bool) if keep is None else keep
        index = np.cumsum(keep) - 1  # scene env -> kept env
        ped = scene.row_is_pedestrian & keep[scene.row_env]
        e = scene.row_env[ped]
        self.forecast_log.add(scene.envs[keep], self.step_count[scene.envs[keep]], index[e], scene.row_out[ped],
                              scene.crowd.agent[e, scene.row_slot[ped]], mean[ped],
                              None if cov is None else cov[ped], scene.row_positions[ped])
        self._reset_contact_forecasts(scene)

    def _score_decision(self, scene: "Scene") -> None:
        """The scene's decision frame reached: the logged forecasts' steps at it are scored."""
        if not self.forecaster.provides_forecasts:
            return
        st = scene.crowd
        n, M1 = len(scene.envs), self.forecast_log.M1
        cols = np.where(st.agent >= 0, st.agent, M1 - 1)
        positions = np.zeros((n, M1, 2))
        present = np.zeros((n, M1), bool)
        rows = np.arange(n)[:, None]
        positions[rows, cols] = st.positions
        present[rows, cols] = st.present
        present[:, M1 - 1] = False
        self.forecast_log.observe(scene.envs, self.step_count[scene.envs], positions, present)

    # -------------------------------------------------------------------------- step
    def check_actions(self, actions, envs: np.ndarray | None = None) -> np.ndarray:
        """``actions (N, 2)`` as float64 clipped into [-1, 1]; a wrong shape or a non-finite action of
        one of ``envs`` (default all) raises ``ValueError`` naming the env."""
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"actions must be a numeric array of shape ({self.num_envs}, 2): {exc}") from None
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2) (num_envs, 2), got {a.shape}")
        finite = np.isfinite(a).all(axis=1)
        check = np.ones(self.num_envs, bool)
        if envs is not None:
            check[:] = False
            check[envs] = True
        bad = np.nonzero(~finite & check)[0]
        if len(bad):
            e = int(bad[0])
            raise ValueError(f"the action of env {e} must be finite, got {a[e].tolist()} "
                             "(NaN/inf would corrupt the ego state)")
        return np.clip(np.where(finite[:, None], a, 0.0), -1.0, 1.0)

    def _advance(self, actions: np.ndarray) -> None:
        """One decision step of every env (kinematics, crowd, contacts, decision state)."""
        spec = self.spec
        S, N = spec.substeps, self.num_envs
        track = np.empty((S + 1, N, 2))
        headings = np.empty((S, N))
        speeds = np.empty((S, N))
        track[0] = self.position
        self.kinematics.act(self, actions)
        for k in range(S):  # the ticks of one decision
            self.kinematics.tick(self, k)
            track[k + 1] = self.position
            headings[k] = self.heading
            speeds[k] = self.speed
        self.tick += S
        self._step_speeds = np.abs(speeds)
        step = self.crowd.advance(EgoTrack(track[1:], headings, speeds, self._tick_reach))
        if S > 1 and len(step.tick_env):  # the ticks between the decision frames
            e = step.tick_env
            rel = step.tick_positions - track[1:S, e, :]
            d = self.surface_distance(rel, headings[: S - 1, e]) - self._radius[step.tick_class + 1]
            self._contacts(np.where(step.tick_present, d, np.inf), e, step.tick_class, None,
                           agents=self._crowd_state.agent[e, step.tick_slot], positions=step.tick_positions,
                           ticks=np.arange(1, S))
        self._crowd_state = step.decision
        self._decision_contacts(step.decision, None, appeared=True)
        moved = np.diff(track, axis=0)  # (S, N, 2)
        self.distance += np.ascontiguousarray(np.hypot(moved[..., 0], moved[..., 1]).T).sum(axis=1)
        self.ego_history = np.concatenate([self.ego_history[:, 1:], self.position[:, None, :]], axis=1)
        g = self.scenario_table.goal[self.scenario] - self.position
        prev = self.goal_distance
        self.goal_distance = np.hypot(g[:, 0], g[:, 1])
        self.progress_made = prev - self.goal_distance
        reached = self.goal_distance <= spec.goal_radius - spec.goal_margin
        self.success = reached & ~(self.collision | self.vehicle_collision)
        self.out_of_bounds = ~spec.lane.on_lane(self.position, self.scenario_table.scene[self.scenario])
        self.step_count += 1

    def step(self, actions, *, autoreset: str = "next_step") -> StepBatch:
        """Step every live env with ``actions (N, 2)`` in [-1, 1] (clipped; non-finite refused).

        ``autoreset``: ``"next_step"`` (Gymnasium's default: an env whose episode ended at the
        previous call is reset instead of stepped, its action ignored), ``"same_step"`` (an env whose
        episode ends now is reset in this call; SB3's convention) or ``"disabled"`` (stepping an ended
        episode is an error).
        """
        if autoreset not in AUTORESET_MODES:
            raise ValueError(f"autoreset must be one of {AUTORESET_MODES}, got {autoreset!r}")
        if not self.started.all():
            e = int(np.nonzero(~self.started)[0][0])
            raise RuntimeError(f"env {e} was never reset; call reset() before step()")
        if autoreset == "next_step":
            reset_envs = np.nonzero(self.over)[0]
            stepped = np.nonzero(~self.over)[0]
        else:
            if self.over.any():
                e = int(np.nonzero(self.over)[0][0])
                raise RuntimeError(f"the episode of env {e} is over (terminated or truncated); "
                                   "reset it before stepping")
            reset_envs = np.zeros(0, np.int64)
            stepped = np.arange(self.num_envs)
        actions = self.check_actions(actions, stepped)
        self._advance(actions)
        terminated = self.collision | self.vehicle_collision | self.success | self.out_of_bounds
        truncated = (self.step_count >= self.max_steps) & ~terminated
        all_stepped = len(stepped) == self.num_envs
        sel = slice(None) if all_stepped else stepped
        scene = self._scene(None if all_stepped else stepped)
        ended = stepped[(terminated | truncated)[stepped]]
        final_scores = {}
        if self.forecast_diagnostics:
            self._score_decision(scene)
            if len(ended):
                final_scores = dict(zip(ended.tolist(), self.forecast_log.scores(ended), strict=True))
        request = self.forecaster.request(scene)
        terms_in = {"actions": actions[sel], "reversing": self.kinematics.reversing(self)[sel]}
        info_state = self._info_state(sel)
        term, trunc = terminated[sel].copy(), truncated[sel].copy()
        self.over[stepped] = (terminated | truncated)[stepped]
        if autoreset == "same_step":
            reset_envs = np.nonzero(self.over)[0]
        reset_scene = None
        if len(reset_envs):
            none = [None] * len(reset_envs)
            scn, start = self._resolve(reset_envs, none, none, none)
            self._reset_state(reset_envs, scn, start)
            reset_scene = self._scene(reset_envs)
            joined = self.forecaster.join([request, self.forecaster.request(reset_scene)])
            mean, cov = self.forecaster.compute(joined)  # one forecast computation for both
            n = len(scene.row_env)
            split = lambda x: (None, None) if x is None else (x[:n], x[n:])  # noqa: E731
            (mean, r_mean), (cov, r_cov) = split(mean), split(cov)
            self._log_forecasts(reset_scene, r_mean, r_cov)
        else:
            mean, cov = self.forecaster.compute(request)
        live = ~np.isin(scene.envs, reset_envs)  # the envs reset in this step have their reset's forecasts
        if live.any():
            self._log_forecasts(scene, mean, cov, live)
        obs = self._observe(scene, mean, cov)
        rewards, terms = self._reward(scene, mean, terms_in, info_state)
        info = self._info(scene, terms, info_state, truncated=trunc)
        if final_scores:
            info["forecast_scores"] = np.array([final_scores.get(int(e)) for e in scene.envs], dtype=object)
        reset = None
        if reset_scene is not None:
            reset = ResetBatch(reset_envs, self._observe(reset_scene, r_mean, r_cov), self._info(reset_scene, None))
        return StepBatch(scene.envs, obs, rewards, term, trunc, info, reset)

    # -------------------------------------------------------------------------- perception
    def _scene(self, envs: np.ndarray | None) -> Scene:
        """Perception inputs of ``envs`` (None: all): the nearest pedestrians and vehicles in range."""
        spec = self.spec
        ix = slice(None) if envs is None else envs
        st = self._crowd_state if envs is None else _subset(self._crowd_state, envs)
        pos = self.position[ix]
        rel = st.positions - pos[:, None, :]
        d2 = rel[..., 0] * rel[..., 0] + rel[..., 1] * rel[..., 1]
        visible = st.present & (d2 <= spec.sensor_range**2)
        is_ped = st.agent_class == int(AgentClass.PEDESTRIAN)
        K = st.present.shape[1]
        groups = [(visible & is_ped, min(spec.max_pedestrians, K), True)]
        if spec.other_vehicles != "ignore":
            groups.append((visible & ~is_ped, min(spec.max_vehicles, K), False))
        envs_r, slots_r, out_r, ped_r = [], [], [], []
        for cand, count, ped in groups:  # nearest first; ties by slot, i.e. by window column
            if count == 0:
                continue
            order = np.argsort(np.where(cand, d2, np.inf), axis=1, kind="stable")[:, :count]
            e, j = np.nonzero(np.take_along_axis(cand, order, 1))
            envs_r.append(e)
            slots_r.append(order[e, j])
            out_r.append(j)
            ped_r.append(np.full(len(e), ped))
        if len(envs_r) == 2:  # env order, pedestrians before vehicles within an env
            key = np.concatenate([envs_r[0] * 2, envs_r[1] * 2 + 1])
            order = np.argsort(key, kind="stable")
            envs_r, slots_r, out_r, ped_r = ([np.concatenate(x)[order]] for x in (envs_r, slots_r, out_r, ped_r))
        row_env = envs_r[0] if envs_r else np.zeros(0, np.int64)
        row_slot = slots_r[0] if slots_r else np.zeros(0, np.int64)
        time_left = (self.max_steps[ix] - self.step_count[ix]) * spec.data_dt
        return Scene(
            envs=np.arange(self.num_envs) if envs is None else np.asarray(envs),
            ego_position=pos.copy(),
            heading=self.heading[ix].copy(),
            speed=self.speed[ix].copy(),
            ego_history=self.ego_history[ix].copy(),
            goal=self.scenario_table.goal[self.scenario[ix]],
            plaza_centre=self._plaza_centre[self.scenario_table.scene[self.scenario[ix]]],
            goal_distance=self.goal_distance[ix].copy(),
            time_left=time_left,
            crowd=st,
            row_env=row_env,
            row_slot=row_slot,
            row_out=out_r[0] if out_r else np.zeros(0, np.int64),
            row_is_pedestrian=ped_r[0] if ped_r else np.zeros(0, bool),
            row_positions=st.positions[row_env, row_slot],
            row_velocities=st.velocities[row_env, row_slot],
        )

    def _observe(self, scene: Scene, mean: np.ndarray | None, cov: np.ndarray | None):
        """The observations of the scene's envs (leading axis n); ``mean (R, H, 2)`` / ``cov (R, H, 2, 2)``
        the forecasts of its rows (None: no forecasts / point forecasts)."""
        spec = self.spec
        n = len(scene.envs)
        H = FORECAST_HORIZON
        pos, h, speed = scene.ego_position, scene.heading, scene.speed
        c, s = np.cos(h), np.sin(h)
        g = scene.goal - pos  # the goal in the ego frame: rot @ (goal - position), rot = [[c, s], [-s, c]]
        goal_x = c * g[:, 0] + s * g[:, 1]
        goal_y = -s * g[:, 0] + c * g[:, 1]
        ego = [speed, c, s, goal_x, goal_y, scene.goal_distance, scene.time_left]
        if spec.goal_arc:  # observation.goal_arc, vectorised
            d2 = goal_x * goal_x + goal_y * goal_y
            at_goal = d2 < 1e-12
            curv = np.clip(2.0 * goal_y / np.where(at_goal, 1.0, d2), -CURVATURE_BOUND, CURVATURE_BOUND)
            curv = np.where(at_goal, 0.0, curv)
            ego += [curv, curv * speed]
        ego = np.stack(ego, axis=1).astype(np.float32)
        if spec.plaza_position:
            ego = np.concatenate([ego, (pos - scene.plaza_centre).astype(np.float32)], axis=1)
        ego = np.clip(ego, self._ego_lo, self._ego_hi)

        e = scene.row_env
        R = len(e)
        cr, sr = c[e], s[e]  # (R,)

        def rotate(v, cb, sb):  # world -> ego frame, (v @ rot.T)
            return _pair(v[..., 0] * cb + v[..., 1] * sb, v[..., 0] * -sb + v[..., 1] * cb)

        W = self.row_width
        rows = np.empty((R, W))
        rel_pos = rotate(scene.row_positions - pos[e], cr, sr)
        rows[:, 0:2] = rel_pos
        ego_vel = _pair(speed * c, speed * s)
        rows[:, 2:4] = rotate(scene.row_velocities - ego_vel[e], cr, sr)
        fc_rel = None
        if mean is not None:
            fc_rel = rotate(mean - pos[e][:, None, :], cr[:, None], sr[:, None])  # (R, H, 2)
            rows[:, 4 : 4 + 2 * H] = fc_rel.reshape(R, 2 * H)
        else:
            rows[:, 4 : 4 + 2 * H] = 0.0
        if spec.forecast_covariance:
            if cov is not None:  # rot @ cov @ rot.T, entry by entry in matmul's order
                c4, s4 = cr[:, None], sr[:, None]
                a00, a01, a10, a11 = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 0], cov[..., 1, 1]
                t00, t01 = c4 * a00 + s4 * a10, c4 * a01 + s4 * a11
                t10, t11 = -s4 * a00 + c4 * a10, -s4 * a01 + c4 * a11
                var_x, var_y, cov_xy = t00 * c4 + t01 * s4, t10 * -s4 + t11 * c4, t00 * -s4 + t01 * c4
                rows[:, 4 + 2 * H : 4 + 5 * H] = np.stack([var_x, var_y, cov_xy], axis=-1).reshape(R, 3 * H)
            else:
                rows[:, 4 + 2 * H : 4 + 5 * H] = 0.0
        if spec.closest_approach:
            if self.forecaster.provides_forecasts and fc_rel is not None:
                future = fc_rel
            else:  # without forecasts the agent is taken to stay where it is
                future = np.repeat(rel_pos[:, None, :], H, axis=1)
            ego_x = speed[e][:, None] * spec.data_dt * np.arange(1, H + 1)[None, :]  # (R, H)
            dist = np.hypot(future[..., 0] - ego_x, future[..., 1])
            rows[:, -2] = dist.min(axis=1)
            rows[:, -1] = (dist.argmin(axis=1) + 1) * spec.data_dt
        rows = rows.astype(np.float32)
        np.clip(rows, self._row_lo, self._row_hi, out=rows)
        ped = scene.row_is_pedestrian
        peds = np.zeros((n, spec.max_pedestrians, W), np.float32)
        pmask = np.zeros((n, spec.max_pedestrians), np.float32)
        peds[e[ped], scene.row_out[ped]] = rows[ped]
        pmask[e[ped], scene.row_out[ped]] = 1.0
        vehs = np.zeros((n, spec.max_vehicles, W), np.float32)
        vmask = np.zeros((n, spec.max_vehicles), np.float32)
        if not ped.all():
            veh = ~ped
            vehs[e[veh], scene.row_out[veh]] = rows[veh]
            vmask[e[veh], scene.row_out[veh]] = 1.0
        obs = {"ego": ego, "pedestrians": peds, "pedestrians_mask": pmask, "vehicles": vehs, "vehicles_mask": vmask}
        if spec.flatten:
            return np.concatenate([obs[k].reshape(n, -1) for k in OBSERVATION_KEYS], axis=1)
        return obs

    # -------------------------------------------------------------------------- reward and info
    def _off_path(self, envs) -> np.ndarray:
        """Metres from the ego to its scenario's recorded track (the polyline)."""
        table = self.scenario_table
        scn = self.scenario[envs]
        track = table.track[scn]  # (n, L, 2)
        a, b = track[:, :-1], track[:, 1:]
        ab = b - a
        length2 = np.maximum((ab**2).sum(-1), 1e-12)
        p = self.position[envs][:, None, :]
        t = np.clip(((p - a) * ab).sum(-1) / length2, 0.0, 1.0)
        nearest = a + t[..., None] * ab
        diff = p - nearest
        d = np.hypot(diff[..., 0], diff[..., 1])
        segments = np.arange(track.shape[1] - 1)[None, :] < (table.length[scn] - 1)[:, None]
        return np.where(segments, d, np.inf).min(axis=1)

    def _reward(self, scene: Scene, mean, terms_in: dict, st: dict) -> tuple[np.ndarray, dict]:
        cfg = self.spec.reward
        n = len(scene.envs)
        if self.forecaster.provides_forecasts and mean is not None:
            # earliest forecast step at which an observed pedestrian's forecast is within reach of the ego
            ped = scene.row_is_pedestrian
            rel = mean[ped] - scene.ego_position[scene.row_env[ped]][:, None, :]
            d2 = (rel**2).sum(-1)  # (Rp, H)
            reach = cfg["forecast_collision_distance"] * cfg["forecast_collision_distance"]
            H = d2.shape[1]
            hits = np.nonzero((d2 < reach).ravel())[0]
            hit = np.zeros(n * H, bool)
            hit[scene.row_env[ped][hits // H] * H + hits % H] = True
            hit = hit.reshape(n, H)
            hit_step = np.where(hit.any(1), hit.argmax(1) + 1, 0)
        else:
            hit_step = np.zeros(n, np.int64)
        collision, vehicle, success, oob = st["collision"], st["vehicle_collision"], st["success"], st["out_of_bounds"]
        event = np.where(collision, cfg["collision"], np.where(vehicle, cfg["vehicle_collision"],
                         np.where(success, cfg["goal"], np.where(oob, cfg["out_of_bounds"], 0.0))))
        min_d = st["min_distance"]
        disc = self.spec.discomfort_distance
        intruding = min_d < disc
        with np.errstate(invalid="ignore"):
            intrusion = np.where(intruding & ~collision, cfg["intrusion_weight"] * (min_d - disc), 0.0)
        if cfg["speed_dependent_intrusion"]:
            factor = 1.0 + np.abs(st["speed"]) / cfg["intrusion_max_speed"]
            intrusion = np.where(intruding & ~collision, intrusion * factor, 0.0)
        progress = np.where(intruding, 0.0, cfg["progress_weight"] * st["progress"])
        with np.errstate(over="ignore"):
            decay = np.power(float(cfg["forecast_collision_decay"]), -(hit_step - 1.0))
            forecast = np.where(hit_step > 0, cfg["forecast_collision"] * decay, 0.0)
        steering = -cfg["steering_weight"] * self.kinematics.steering_effort(terms_in["actions"])
        reversing = np.where(terms_in["reversing"], -cfg["reverse_penalty"], 0.0)
        off_path = st["off_path"]
        off = -cfg["off_path_weight"] * np.maximum(0.0, off_path - cfg["off_path_tolerance"])
        terms = {"event": event, "intrusion": intrusion, "progress": progress, "forecast_collision": forecast,
                 "steering": steering, "reversing": reversing, "off_path": off}
        total = np.zeros(n)
        for name in REWARD_TERMS:  # the single env's order of summation
            total = total + terms[name]
        return total, {k: np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy() for k, v in terms.items()}

    def _info_state(self, ix) -> dict:
        """The per-env values the step's info and reward report (copied before any reset)."""
        out = {
            "collision": self.collision[ix].copy(),
            "vehicle_collision": self.vehicle_collision[ix].copy(),
            "collision_appeared": self.collision_appeared[ix].copy(),
            "collision_standing": self.collision_standing[ix].copy(),
            "collision_fc_observed": self.collision_fc_observed[ix].copy(),
            "collision_fc_error": self.collision_fc_error[ix].copy(),
            "collision_fc_missed": self.collision_fc_missed[ix].copy(),
            "realism": self._realism_summary(ix),
            "success": self.success[ix].copy(),
            "out_of_bounds": self.out_of_bounds[ix].copy(),
            "min_distance": self.min_distance[ix].copy(),
            "speed": self.speed[ix].copy(),
            "progress": self.progress_made[ix].copy(),
            "distance": self.distance[ix].copy(),
            "step": self.step_count[ix].copy(),
            "scenario": self.scenario[ix].copy(),
            "start": self.start[ix].copy(),
        }
        if self.spec.reward["off_path_weight"]:
            envs = np.arange(self.num_envs)[ix]
            out["off_path"] = self._off_path(envs)
        else:
            out["off_path"] = np.zeros(len(out["speed"]))
        return out

    def _info(self, scene: Scene, terms: dict | None, st: dict | None = None,
              truncated: np.ndarray | None = None) -> dict:
        """The single env's info dict as arrays (leading axis n)."""
        if st is None:
            st = self._info_state(scene.envs)
            truncated = np.zeros(len(scene.envs), bool)  # a reset state is never over by time
        table = self.scenario_table
        scn = st["scenario"]
        info = {
            "scenario_id": table.ids[scn],
            "scene_id": table.scene_id[scn],
            "agent_id": table.agent_id[scn],
            "split": table.split[scn],
            "start_frame": st["start"],
            "step": st["step"],
            "time": st["step"] * self.spec.data_dt,
            "is_success": st["success"],
            "collision": st["collision"],
            "collision_appeared": st["collision_appeared"],
            "collision_standing": st["collision_standing"],
            "collision_unavoidable": st["collision"] & (st["collision_appeared"] | st["collision_standing"]),
            "collision_forecast": {"observed": st["collision_fc_observed"], "error": st["collision_fc_error"],
                                   "missed": st["collision_fc_missed"]},
            "vehicle_collision": st["vehicle_collision"],
            "out_of_bounds": st["out_of_bounds"],
            "timeout": truncated,
            "min_distance": st["min_distance"],
            "intrusion": st["min_distance"] < self.spec.discomfort_distance,
            "speed": st["speed"],
            "distance_travelled": st["distance"],
            "distance_to_goal": scene.goal_distance,
            "rewards": {} if terms is None else terms,
            "pedestrians": st["realism"],
        }
        if not self.forecast_diagnostics:
            del info["collision_forecast"]
        return info

    def _realism_summary(self, ix) -> dict:
        """``info["pedestrians"]`` of the ``ix`` envs (arrays): the single env's ``CrowdRealism.summary``."""
        n_seen = self.seen[ix].sum(1)
        count = self.dev_count[ix]
        moved = (self.seen[ix] & (self.peak[ix] > DEVIATED)).sum(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(count > 0, self.dev_sum[ix] / np.maximum(count, 1), 0.0)
            share = np.where(n_seen > 0, moved / np.maximum(n_seen, 1), 0.0)
        return {"model": np.full(len(count), str(self.spec.pedestrians["type"]), dtype=object),
                "mean_deviation": mean, "max_deviation": self.dev_max[ix].copy(), "deviated_share": share,
                "pedestrians": n_seen}


def _subset(state: CrowdState, idx) -> CrowdState:
    return CrowdState(**{k: getattr(state, k)[idx] for k in state.__dataclass_fields__})


def info_dicts(info: dict, n: int) -> list[dict]:
    """The info arrays of a batch (leading axis ``n``) as ``n`` single-env info dicts, with the
    single env's Python types (int, float, bool, str); ``forecast_scores`` only where an episode ended."""
    keys = [k for k in INFO_KEYS if k not in ("rewards", "forecast_scores") and k in info]
    rewards = info.get("rewards") or {}
    columns = [_dict_column(info[k], n) if isinstance(info[k], dict) else info[k].tolist() for k in keys]
    columns.append(_dict_column({k: rewards[k] for k in REWARD_TERMS if k in rewards}, n))
    keys.append("rewards")
    out = _dicts(keys, columns, n)
    scores = info.get("forecast_scores")
    if scores is not None:
        for i, s in enumerate(list(scores)):
            if s is not None:
                out[i]["forecast_scores"] = s
    return out


def _dict_column(arrays: dict[str, np.ndarray], n: int) -> list[dict]:
    """``n`` dicts, dict ``i`` mapping each key of ``arrays`` (each (n,)) to element ``i`` as a Python value."""
    return _dicts(list(arrays), [v.tolist() for v in arrays.values()], n)


def _dicts(keys: list[str], columns: list[list], n: int) -> list[dict]:
    """``n`` dicts with ``keys`` in order, dict ``i`` mapping ``keys[j]`` to ``columns[j][i]``.

    This runs for every env at every step: copies of a dict that already holds the keys (no resizing
    while filling) filled column by column are ~2x faster than ``dict(zip(keys, row))`` per env."""
    copy = dict.fromkeys(keys).copy
    out = [copy() for _ in range(n)]
    for key, column in zip(keys, columns, strict=True):
        for d, value in zip(out, column, strict=True):
            d[key] = value
    return out
