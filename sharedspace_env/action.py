"""Action types of the ego, selected by ``config["action"]["type"]`` from :data:`ACTION_TYPES`.

All spaces are ``Box(-1, 1, (2,), float32)``. Each type lists its config options (``OPTIONS``),
names its ego class (``vehicle_class``) and prepares it at reset (``prepare_ego``), so adding a type
to :data:`ACTION_TYPES` needs no change to the env. Non-finite actions or a wrong shape raise
``ValueError``; finite values outside [-1, 1] are clipped (documented behaviour).

- ``"ContinuousAction"`` (default): highway-env's ``ContinuousAction`` on a kinematic bicycle:
  ``[acceleration, steering]`` mapped onto ``acceleration_range`` (m/s^2) and ``steering_range``
  (rad); the speed stays in ``speed_range`` (m/s; default no reversing, at most 15 km/h).
- ``"Unicycle"``: the published benchmark's kinematics: ``[speed, heading change]`` mapped onto
  ``[-max_speed, max_speed]`` (15/3.6 m/s) and ``[-max_heading_change, max_heading_change]`` (0.1 rad
  per 0.5 s decision); ``max_reverse_speed`` (m/s, default ``max_speed``) maps speed onto
  ``[-max_reverse_speed, max_speed]`` instead, and ``allow_reverse=False`` onto ``[0, max_speed]``.
- ``"Replay"``: the ego follows the recorded car (the human-driver reference); the action is ignored.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.action import ActionType, ContinuousAction

from .ego import BicycleEgo, ReplayEgo, UnicycleEgo


def _checked(action, size: int) -> np.ndarray:
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (size,):
        raise ValueError(f"action must have shape ({size},), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite, got {a.tolist()} (NaN/inf would corrupt the ego state)")
    return np.clip(a, -1.0, 1.0)


class PlazaContinuousAction(ContinuousAction):
    """``[acceleration, steering]`` in [-1, 1] on a :class:`BicycleEgo`."""

    OPTIONS = frozenset({"type", "acceleration_range", "steering_range", "speed_range", "clip"})

    def __init__(self, env, speed_range=(0.0, 15 / 3.6), **kwargs) -> None:
        kwargs.pop("type", None)
        super().__init__(env, speed_range=tuple(speed_range), **kwargs)
        self.size = 2

    @property
    def vehicle_class(self):
        return BicycleEgo

    def validate(self, action) -> np.ndarray:
        return _checked(action, 2)

    def prepare_ego(self, ego: BicycleEgo, env) -> None:
        """At reset: the speed limits, and the recorded start speed clipped into them."""
        ego.MIN_SPEED, ego.MAX_SPEED = (float(v) for v in self.speed_range)
        ego.speed = float(np.clip(ego.speed, ego.MIN_SPEED, ego.MAX_SPEED))

    def steering_effort(self, action: np.ndarray) -> float:
        return abs(float(action[1]))

    def reversing(self) -> bool:
        return self.controlled_vehicle.speed < 0


class UnicycleAction(ActionType):
    """``[speed, heading change]`` in [-1, 1] on a :class:`UnicycleEgo`."""

    OPTIONS = frozenset({"type", "max_speed", "max_heading_change", "allow_reverse", "max_reverse_speed"})

    def __init__(self, env, max_speed: float = 15 / 3.6, max_heading_change: float = 0.1, allow_reverse: bool = True,
                 max_reverse_speed: float | None = None, **kwargs) -> None:
        kwargs.pop("type", None)
        if kwargs:
            raise ValueError(f"unknown Unicycle action options {sorted(kwargs)}; valid: {sorted(self.OPTIONS - {'type'})}")
        super().__init__(env)
        self.max_speed = float(max_speed)
        self.max_heading_change = float(max_heading_change)
        reverse = self.max_speed if max_reverse_speed is None else max_reverse_speed
        if isinstance(reverse, bool) or not isinstance(reverse, (int, float)) or not 0.0 <= reverse <= self.max_speed:
            raise ValueError(f"action option max_reverse_speed must be None or a number of m/s in [0, max_speed = "
                             f"{self.max_speed:g}], got {max_reverse_speed!r}")
        self.max_reverse_speed = float(reverse) if allow_reverse else 0.0
        self.last_action = np.zeros(2)

    @property
    def speed_range(self) -> tuple[float, float]:
        """(slowest, fastest) commanded speed in m/s, i.e. action[0] = -1 and +1 (negative: reversing)."""
        return -self.max_reverse_speed, self.max_speed

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def commanded_speed(self, speed_action):
        """m/s commanded by ``action[0]`` values in [-1, 1] (array or float): the linear map onto
        :attr:`speed_range`."""
        lo, hi = self.speed_range
        return lo + (np.asarray(speed_action, dtype=np.float64) + 1.0) * (hi - lo) / 2.0  # highway-env's lmap, same rounding

    def speed_action(self, speed):
        """The ``action[0]`` value that commands ``speed`` m/s (array or float; the inverse of
        :meth:`commanded_speed`, not clipped)."""
        lo, hi = self.speed_range
        return 2.0 * (np.asarray(speed, dtype=np.float64) - lo) / (hi - lo) - 1.0

    @property
    def vehicle_class(self):
        return UnicycleEgo

    def validate(self, action) -> np.ndarray:
        return _checked(action, 2)

    def get_action(self, action: np.ndarray) -> dict:
        return {
            "speed": float(self.commanded_speed(action[0])),
            "heading_change": float(action[1] * self.max_heading_change),
        }

    def act(self, action: np.ndarray) -> None:
        self.controlled_vehicle.act(self.get_action(action))
        self.last_action = action

    def prepare_ego(self, ego: UnicycleEgo, env) -> None:
        """At reset: nothing; the recorded start speed holds until the first decision."""

    def steering_effort(self, action: np.ndarray) -> float:
        return abs(float(action[1]))

    def reversing(self) -> bool:
        return self.controlled_vehicle.speed < 0


class ReplayAction(ActionType):
    """The ego replays the recorded car; actions (any finite ``(2,)`` array) are ignored."""

    OPTIONS = frozenset({"type"})

    def __init__(self, env, **kwargs) -> None:
        kwargs.pop("type", None)
        super().__init__(env)
        self.last_action = np.zeros(2)

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    @property
    def vehicle_class(self):
        return ReplayEgo

    def validate(self, action) -> np.ndarray:
        return _checked(action, 2)

    def act(self, action: np.ndarray) -> None:
        self.last_action = action

    def prepare_ego(self, ego: ReplayEgo, env) -> None:
        """At reset: give the ego the recorded track from the take-over frame."""
        ego.bind(env.scenario.track, env.start_frame, env._substeps, env.data_dt)

    def steering_effort(self, action: np.ndarray) -> float:
        return 0.0

    def reversing(self) -> bool:
        return False


#: registry: config["action"]["type"] -> class(env, **options)
ACTION_TYPES = {
    "ContinuousAction": PlazaContinuousAction,
    "Unicycle": UnicycleAction,
    "Replay": ReplayAction,
}


def make_action_type(env, config: dict) -> ActionType:
    kind = config.get("type")
    if kind not in ACTION_TYPES:
        raise ValueError(f"unknown action type {kind!r}; expected one of {sorted(ACTION_TYPES)}")
    return ACTION_TYPES[kind](env, **config)
