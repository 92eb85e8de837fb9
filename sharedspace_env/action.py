"""Action types of the ego, selected by ``config["action"]["type"]`` from :data:`ACTION_TYPES`.

All spaces are ``Box(-1, 1, (2,), float32)``. Each type lists its config options (``SCHEMA``, a
:class:`~sharedspace_env.config.Schema` with defaults, types and ranges; ``OPTIONS`` their names),
names its ego class (``vehicle_class``) and prepares it at reset (``prepare_ego``), so adding a type
to :data:`ACTION_TYPES` needs no change to the env. Non-finite actions or a wrong shape raise
``ValueError``; finite values outside [-1, 1] are clipped (documented behaviour).

- ``"ContinuousAction"`` (default): highway-env's ``ContinuousAction`` on a kinematic bicycle:
  ``[acceleration, steering]`` mapped onto ``acceleration_range`` (m/s^2, default ±3) and
  ``steering_range`` (rad, default ±pi/4); the speed stays in ``speed_range`` (m/s; default no
  reversing, at most 15 km/h).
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

from .config import Boolean, ConfigError, Interval, Nullable, Number, Option, Schema
from .ego import BicycleEgo, ReplayEgo, UnicycleEgo

MAX_SPEED = 15 / 3.6  # m/s, 15 km/h: the published benchmark's speed limit


def _checked(action, size: int) -> np.ndarray:
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (size,):
        raise ValueError(f"action must have shape ({size},), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite, got {a.tolist()} (NaN/inf would corrupt the ego state)")
    return np.clip(a, -1.0, 1.0)


class PlazaContinuousAction(ContinuousAction):
    """highway-env's kinematic bicycle: ``[acceleration, steering]`` in [-1, 1]."""

    SCHEMA = Schema("config['action']", (
        Option("acceleration_range", (-3.0, 3.0), Interval(), "action[0] = -1 .. 1 maps onto this range", "m/s^2"),
        Option("steering_range", (-np.pi / 4, np.pi / 4), Interval(), "action[1] = -1 .. 1 maps onto this range",
               "rad"),
        Option("speed_range", (0.0, MAX_SPEED), Interval(), "the speed is kept in this range (no reversing at 0)",
               "m/s"),
        Option("clip", True, Boolean(), "highway-env: clip actions into [-1, 1]"),
    ))
    OPTIONS = frozenset({"type", *SCHEMA.names})

    def __init__(self, env, acceleration_range=(-3.0, 3.0), steering_range=(-np.pi / 4, np.pi / 4),
                 speed_range=(0.0, MAX_SPEED), clip: bool = True, **kwargs) -> None:
        kwargs.pop("type", None)
        super().__init__(env, acceleration_range=tuple(acceleration_range), steering_range=tuple(steering_range),
                         speed_range=tuple(speed_range), clip=clip, **kwargs)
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


def _unicycle_cross_check(options: dict, where: str) -> None:
    reverse = options["max_reverse_speed"]
    if reverse is not None and reverse > options["max_speed"]:
        raise ConfigError(f"{where}['max_reverse_speed'] = {reverse!r}: expected None or a number in "
                          f"[0, max_speed = {options['max_speed']:g}] (m/s)")


class UnicycleAction(ActionType):
    """The published benchmark's unicycle: ``[speed, heading change]`` in [-1, 1], set at each decision."""

    SCHEMA = Schema("config['action']", (
        Option("max_speed", MAX_SPEED, Number(0.0, lo_open=True), "action[0] = 1 commands this speed", "m/s"),
        Option("max_heading_change", 0.1, Number(0.0), "action[1] = +-1 turns the heading by this per decision",
               "rad"),
        Option("allow_reverse", True, Boolean(), "action[0] < 0 reverses; false maps action[0] onto [0, max_speed]"),
        Option("max_reverse_speed", None, Nullable(Number(0.0), "max_speed"),
               "action[0] = -1 commands this reverse speed (with allow_reverse)", "m/s"),
    ), cross_check=_unicycle_cross_check)
    OPTIONS = frozenset({"type", *SCHEMA.names})

    def __init__(self, env, max_speed: float = MAX_SPEED, max_heading_change: float = 0.1, allow_reverse: bool = True,
                 max_reverse_speed: float | None = None, **kwargs) -> None:
        kwargs.pop("type", None)
        options = self.SCHEMA.check({"max_speed": max_speed, "max_heading_change": max_heading_change,
                                     "allow_reverse": allow_reverse, "max_reverse_speed": max_reverse_speed, **kwargs})
        super().__init__(env)
        self.max_speed = float(options["max_speed"])
        self.max_heading_change = float(options["max_heading_change"])
        reverse = self.max_speed if max_reverse_speed is None else max_reverse_speed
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
        # highway-env's lmap, same rounding
        return lo + (np.asarray(speed_action, dtype=np.float64) + 1.0) * (hi - lo) / 2.0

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
    """The ego replays the recorded car (the human-driver reference); actions (finite ``(2,)`` arrays) are ignored."""

    SCHEMA = Schema("config['action']", ())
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
    """The action type ``config["type"]`` with its options (checked by the type's ``SCHEMA``)."""
    from .config import ACTION

    cls = ACTION.type_of(config.get("type"), "config['action']")
    return cls(env, **cls.SCHEMA.check({k: v for k, v in config.items() if k != "type"}))
