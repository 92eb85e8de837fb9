"""The typed configuration of ``SharedSpace-v0``: every key with its default, type, range, unit and meaning.

:data:`ENV_SCHEMA` is the one source of the env's configuration. ``SharedSpaceEnv.default_config()``
is generated from it (a plain dict, highway-env's convention), every update (the constructor,
``configure``, ``reset(options={"config": ...})``) goes through :func:`apply_config`, and the
reference tables in ``docs/environment.md`` are written from it (``python -m sharedspace_env
config-reference``). Option dicts of strategy objects (``"action"``, ``"observation"``,
``"forecaster"``) are checked by the schema of the type they name (``SCHEMA`` on each class of
:data:`~sharedspace_env.action.ACTION_TYPES`, :data:`~sharedspace_env.observation.OBSERVATION_TYPES`,
:data:`~sharedspace_env.forecasters.FORECASTERS`), and ``"reward"`` by
:data:`~sharedspace_env.reward.REWARD_SCHEMA`.

A bad value is one :class:`ConfigError` (a ``ValueError``) naming the key, the value and what was
expected; an unknown key is an :class:`UnknownConfigKey` (also a ``KeyError``) with "did you mean"
when a known key is close. The flat keys of earlier releases (:data:`DEPRECATED_KEYS`) are mapped
onto their new place with a ``DeprecationWarning``.
"""

from __future__ import annotations

import copy
import difflib
import os
import sys
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import numpy as np


class ConfigError(ValueError):
    """A config value of the wrong type or outside its range (one line: key, value, what was expected)."""


class UnknownConfigKey(ConfigError, KeyError):
    """A config key (or option name) that does not exist; a ``KeyError`` and a ``ValueError``."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


def did_you_mean(name: Any, valid: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest valid name, or ``""``."""
    if not isinstance(name, str):
        return ""
    valid = [v for v in valid if isinstance(v, str)]
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.6)
    prefixed = [v for v in valid if len(name) >= 2 and v.startswith(name)]
    if not close and len(prefixed) == 1:  # "rgb" -> "rgb_array"
        close = prefixed
    return f" (did you mean {close[0]!r}?)" if close else ""


def _is_real(value: Any) -> bool:
    """A real number (Python or numpy), not a bool or a string."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _fmt(value: Any) -> str:
    """A bound in words: ``0``, ``0.5``, ``4.16667``."""
    return f"{value:.6g}" if _is_real(value) else repr(value)


def _literal(value: Any) -> str:
    """A default as Python source, floats shortened: ``2.0``, ``4.16667``, ``(-3.0, 3.0)``."""
    if isinstance(value, float):
        text = repr(value)
        return text if len(text) <= 8 else f"{value:.6g}"
    if isinstance(value, (tuple, list)):
        inner = ", ".join(_literal(v) for v in value)
        return f"({inner})" if isinstance(value, tuple) else f"[{inner}]"
    return repr(value)


# ---------------------------------------------------------------------------------------------- value kinds
class Kind:
    """What a value must be. ``accepts`` tests it, ``describe`` says it in words (for errors and docs)."""

    def accepts(self, value: Any) -> bool:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def hint(self, value: Any) -> str:
        """A "did you mean" for a rejected value, or ``""``."""
        return ""

    def check(self, value: Any, where: str) -> Any:
        """``value`` when accepted; else a :class:`ConfigError` naming ``where``."""
        if not self.accepts(value):
            raise ConfigError(f"{where} = {value!r}{self.hint(value)}: expected {self.describe()}")
        return value

    def update(self, current: Any, value: Any, where: str) -> Any:
        """The new stored value when ``value`` is configured on top of ``current``."""
        return self.check(value, where)


@dataclass(frozen=True)
class Number(Kind):
    """A finite real number (not a bool), optionally bounded; ``open`` bounds exclude the end."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def accepts(self, value: Any) -> bool:
        if not _is_real(value) or not np.isfinite(value):
            return False
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            return False
        return not (self.hi is not None and (value > self.hi or (self.hi_open and value == self.hi)))

    def describe(self) -> str:
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"a number in {left}{_fmt(lo)}, {_fmt(hi)}{right}"
        if lo is not None:
            return f"a number {'>' if self.lo_open else '>='} {_fmt(lo)}"
        if hi is not None:
            return f"a number {'<' if self.hi_open else '<='} {_fmt(hi)}"
        return "a finite number"


@dataclass(frozen=True)
class Integer(Kind):
    lo: int | None = None
    hi: int | None = None

    def accepts(self, value: Any) -> bool:
        if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
            return False
        return (self.lo is None or value >= self.lo) and (self.hi is None or value <= self.hi)

    def describe(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"an integer in [{self.lo}, {self.hi}]"
        if self.lo is not None:
            return f"an integer >= {self.lo}"
        return "an integer"


@dataclass(frozen=True)
class Boolean(Kind):
    def accepts(self, value: Any) -> bool:
        return isinstance(value, (bool, np.bool_))

    def describe(self) -> str:
        return "true or false (a bool)"


@dataclass(frozen=True)
class Choice(Kind):
    choices: tuple

    def accepts(self, value: Any) -> bool:
        try:
            return value in self.choices
        except TypeError:  # unhashable / incomparable values
            return False

    def describe(self) -> str:
        return "one of " + ", ".join(repr(c) for c in self.choices)

    def hint(self, value: Any) -> str:
        return did_you_mean(value, self.choices)


@dataclass(frozen=True)
class Nullable(Kind):
    """``None`` (meaning ``none_means``) or a value of ``inner``."""

    inner: Kind
    none_means: str = ""

    def accepts(self, value: Any) -> bool:
        return value is None or self.inner.accepts(value)

    def describe(self) -> str:
        return f"None{f' ({self.none_means})' if self.none_means else ''} or {self.inner.describe()}"

    def hint(self, value: Any) -> str:
        return self.inner.hint(value)


@dataclass(frozen=True)
class Interval(Kind):
    """A pair ``(low, high)`` of finite numbers with ``low <= high`` (a list or tuple)."""

    def accepts(self, value: Any) -> bool:
        if not isinstance(value, (tuple, list)) or len(value) != 2:
            return False
        lo, hi = value
        return Number().accepts(lo) and Number().accepts(hi) and lo <= hi

    def describe(self) -> str:
        return "a pair (low, high) of numbers with low <= high"


@dataclass(frozen=True)
class Described(Kind):
    """Any value ``predicate`` accepts; ``description`` says which."""

    description: str
    predicate: Callable[[Any], bool]

    def accepts(self, value: Any) -> bool:
        return bool(self.predicate(value))

    def describe(self) -> str:
        return self.description


# ---------------------------------------------------------------------------------------------- schemas
@dataclass(frozen=True)
class Option:
    """One config key: ``name``, ``default``, ``kind`` (type and range), ``unit`` and a one-line ``doc``."""

    name: str
    default: Any
    kind: Kind
    doc: str
    unit: str = ""
    group: str = ""
    #: builds the default when it lives elsewhere (the reward constants); ``default`` is then unused
    factory: Callable[[], Any] | None = None

    def make_default(self) -> Any:
        return self.factory() if self.factory is not None else copy.deepcopy(self.default)


@dataclass(frozen=True)
class Schema:
    """The options of one dict (the env config, or one strategy type's options).

    ``where`` names the dict in errors (``"config['reward']"``); ``cross_check(options, where)``
    checks constraints between options after each one passed its own check.
    """

    where: str
    options: tuple[Option, ...]
    cross_check: Callable[[dict, str], None] | None = None
    #: keys accepted in the dict beside the options (e.g. "type" of a strategy)
    extra_keys: tuple[str, ...] = ()

    def __getitem__(self, name: str) -> Option:
        return self.by_name[name]

    @property
    def by_name(self) -> dict[str, Option]:
        return {o.name: o for o in self.options}

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.options]

    def defaults(self) -> dict:
        return {o.name: o.make_default() for o in self.options}

    def unknown(self, key: Any, what: str = "option") -> UnknownConfigKey:
        valid = list(self.extra_keys) + self.names
        hint = did_you_mean(key, valid)
        return UnknownConfigKey(f"{self.where}: unknown {what} {key!r}{hint}; valid: {', '.join(valid)}")

    def check(self, values: Mapping, *, fill: bool = True) -> dict:
        """``values`` checked option by option (unknown names raise), then the cross checks; with
        ``fill`` the missing options get their defaults."""
        by_name = self.by_name
        out = self.defaults() if fill else {}
        for key, value in values.items():
            if key in self.extra_keys:
                out[key] = value
                continue
            if key not in by_name:
                raise self.unknown(key)
            out[key] = by_name[key].kind.check(value, f"{self.where}[{key!r}]")
        if self.cross_check is not None:
            self.cross_check({**self.defaults(), **out}, self.where)
        return out


def merge_options(current: dict, update: dict) -> dict:
    """Options dict ``update`` on top of ``current`` (e.g. ``config["action"]``): merged when it keeps
    ``current``'s ``"type"`` (or names none), replacing ``current`` when it names another type."""
    kind = update.get("type", current.get("type"))
    merged = {**(current if kind == current.get("type") else {}), **update}
    if kind is not None:
        merged["type"] = kind
    return merged


@dataclass(frozen=True)
class OptionsDict(Kind):
    """A dict of options checked by ``schema`` (e.g. ``"reward"``); an update merges into the current dict."""

    schema_of: Callable[[], Schema]
    example: str = ""

    def accepts(self, value: Any) -> bool:
        return isinstance(value, Mapping)

    def describe(self) -> str:
        return f"a dict of options{f' such as {self.example}' if self.example else ''}"

    def update(self, current: Any, value: Any, where: str) -> dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} = {value!r}: expected {self.describe()}")
        return self.schema_of().check({**(current or {}), **value})


@dataclass(frozen=True)
class Strategy(Kind):
    """highway-env's ``{"type": name, **options}`` strategy dict, checked by the named type's ``SCHEMA``.

    ``registry()`` gives ``{name: class}``; each class has a :class:`Schema` ``SCHEMA``. With
    ``shorthand``, a plain type name is accepted and stored as given (the type with default options).
    An update of the same type merges into the current options, another type replaces them.
    """

    what: str  # "action type"
    registry: Callable[[], Mapping[str, Any]]
    shorthand: bool = False
    example: str = ""

    def accepts(self, value: Any) -> bool:
        return isinstance(value, Mapping) or (self.shorthand and isinstance(value, str))

    def describe(self) -> str:
        names = ", ".join(repr(n) for n in self.registry())
        form = "a type name or " if self.shorthand else ""
        return f"{form}a dict {{'type': name, **options}} with name one of {names}"

    def type_of(self, name: Any, where: str):
        registry = self.registry()
        if not (isinstance(name, str) and name in registry):
            raise ConfigError(f"{where}: unknown {self.what} {name!r}{did_you_mean(name, registry)}; "
                              f"expected one of {', '.join(repr(n) for n in registry)}")
        return registry[name]

    def update(self, current: Any, value: Any, where: str) -> Any:
        if self.shorthand and isinstance(value, str):
            self.type_of(value, where)
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} = {value!r}: expected {self.describe()}")
        base = {"type": current} if isinstance(current, str) else dict(current or {})
        merged = merge_options(base, dict(value))
        schema = self.schema(merged.get("type"), where)
        return {"type": merged["type"], **schema.check({k: v for k, v in merged.items() if k != "type"})}

    def schema(self, name: Any, where: str = "config") -> Schema:
        """The option schema of type ``name`` (empty for a registered class without ``SCHEMA``)."""
        return getattr(self.type_of(name, where), "SCHEMA", None) or Schema(where, ())

    def options(self, value: Any) -> dict:
        """The complete options (``"type"`` and every option, defaults filled) of a stored value."""
        if isinstance(value, str):
            value = {"type": value}
        schema = self.schema(value["type"])
        return {"type": value["type"], **schema.defaults(), **{k: v for k, v in value.items() if k != "type"}}


# ---------------------------------------------------------------------------------------------- the env schema
def _action_types():
    from .action import ACTION_TYPES

    return ACTION_TYPES


def _observation_types():
    from .observation import OBSERVATION_TYPES

    return OBSERVATION_TYPES


def _forecasters():
    from .forecasters import FORECASTERS

    return FORECASTERS


def _pedestrian_models():
    from .pedestrians import PEDESTRIAN_MODELS

    return PEDESTRIAN_MODELS


def _reward_schema() -> Schema:
    from .reward import REWARD_SCHEMA

    return REWARD_SCHEMA


def _protocols():
    from .scenarios import PROTOCOLS

    return PROTOCOLS


def _is_dataset_spec(value: Any) -> bool:
    from predictor.data import Dataset, Recording

    if isinstance(value, (list, tuple)):
        return bool(value) and all(isinstance(v, Recording) for v in value)
    return isinstance(value, (str, os.PathLike, Recording, Dataset)) and (not isinstance(value, str) or bool(value))


ACTION = Strategy("action type", _action_types,
                  example='{"type": "Unicycle", "max_speed": 4.17}')
OBSERVATION = Strategy("observation type", _observation_types,
                       example='{"type": "SharedSpaceObservation", "max_pedestrians": 60}')
FORECASTER = Strategy("forecaster", _forecasters, shorthand=True,
                      example='"pcg" or {"type": "pcg_cached", "precompute": True}')
PEDESTRIANS = Strategy("pedestrian model", _pedestrian_models, shorthand=True,
                       example='"yield" or {"type": "social_force", "strength": 5.0}')


@dataclass(frozen=True)
class RegisteredName(Kind):
    """A name in a registry that can grow (e.g. the scenario protocols)."""

    names: Callable[[], Iterable[str]]

    def accepts(self, value: Any) -> bool:
        return isinstance(value, str) and value in tuple(self.names())

    def describe(self) -> str:
        return "one of " + ", ".join(repr(c) for c in self.names())

    def hint(self, value: Any) -> str:
        return did_you_mean(value, self.names())


def _env_cross_check(cfg: dict, where: str) -> None:
    sim, pol = cfg["simulation_frequency"], cfg["policy_frequency"]
    if sim % pol:
        raise ConfigError(f"{where}['simulation_frequency'] = {sim!r}: expected a multiple of "
                          f"policy_frequency = {pol!r} (whole simulation ticks per decision)")
    if not cfg["goal_margin"] < cfg["goal_radius"]:
        raise ConfigError(f"{where}['goal_margin'] = {cfg['goal_margin']!r}: expected a number in "
                          f"[0, goal_radius = {cfg['goal_radius']!r}) (metres)")


_GROUPS = ("data and scenarios", "episode", "clock", "ego", "other agents", "observation and forecasts",
           "reward", "rendering", "highway-env")


def _o(group: str, name: str, default: Any, kind: Kind, unit: str, doc: str, factory=None) -> Option:
    return Option(name=name, default=default, kind=kind, doc=doc, unit=unit, group=group, factory=factory)


ENV_OPTIONS: tuple[Option, ...] = (
    # data and scenarios
    _o("data and scenarios", "dataset", "hbs",
       Described("'hbs', 'dut', a registered dataset name, a CSV path in the data layer's schema, a Recording, "
                 "a list of Recordings or a Dataset", _is_dataset_spec),
       "", "the data whose cars become the scenarios (alias: 'recording'; None means 'hbs')"),
    _o("data and scenarios", "scenario_protocol", None,
       Nullable(RegisteredName(_protocols), "'scene' for a dataset split by scene, else 'hbs'"), "",
       "how cars become numbered scenarios and splits (predictor.data.driving.PROTOCOLS)"),
    _o("data and scenarios", "split", None, Nullable(Choice(("train", "validation", "test", "all")),
                                                     "'train' if the protocol has it, else 'all'"), "",
       "the split reset() draws scenarios from"),
    _o("data and scenarios", "scenario_id", None, Nullable(Integer(0), "draw one of the split's"), "",
       "a fixed scenario for every reset (reset options override)"),
    # episode
    _o("episode", "random_start_frames", 0, Integer(0), "frames",
       "training aid: the take-over frame drawn from 5..5+n (capped by the track); 0 = the published start"),
    _o("episode", "timeout_margin", 15.0, Number(0.0), "s", "time allowed after the recorded drive's end"),
    _o("episode", "goal_radius", 2.0, Number(0.0, lo_open=True), "m",
       "goal reached within this centre distance of the car's last recorded position"),
    _o("episode", "goal_margin", 0.0, Number(0.0), "m",
       "training aid: the goal counts within goal_radius - goal_margin only; 0 = the published rule"),
    _o("episode", "plaza_margin", 5.0, Number(0.0), "m",
       "margin around the recorded area before the ego is out of bounds"),
    # clock
    _o("clock", "simulation_frequency", 10, Integer(1), "Hz", "kinematics and collision checks"),
    _o("clock", "policy_frequency", 2, Integer(1), "Hz", "decisions; must equal the data rate 1 / dt"),
    # ego
    _o("ego", "action", None, ACTION, "", "the ego's action type and its options (see the action types below)",
       factory=lambda: ACTION.options("ContinuousAction")),
    _o("ego", "ego_shape", "rectangle", Choice(("rectangle", "circle")), "",
       "collision outline: ego_length x ego_width rectangle or ego_radius circle"),
    _o("ego", "ego_length", 4.5, Number(0.0, lo_open=True), "m", "rectangle length"),
    _o("ego", "ego_width", 1.8, Number(0.0, lo_open=True), "m", "rectangle width"),
    _o("ego", "ego_radius", 1.0, Number(0.0, lo_open=True), "m", "circle radius"),
    # other agents
    _o("other agents", "pedestrian_radius", 0.3, Number(0.0, lo_open=True), "m", "pedestrians as circles"),
    _o("other agents", "vehicle_radius", 1.0, Number(0.0), "m", "other cars as circles"),
    _o("other agents", "cyclist_radius", 0.5, Number(0.0), "m", "cyclists as circles"),
    _o("other agents", "other_vehicles", "collide", Choice(("collide", "observe", "ignore")), "",
       "other cars and cyclists: collide with the ego, only observed, or absent from the observation"),
    _o("other agents", "pedestrian_overlap", "collision", Choice(("collision", "intrusion")), "",
       "an overlap with a pedestrian ends the episode, or counts as an intrusion (human-replay rule)"),
    _o("other agents", "discomfort_distance", 1.0, Number(0.0), "m",
       "surface distance to a pedestrian below which a state is an intrusion"),
    _o("other agents", "pedestrians", "replay", PEDESTRIANS, "",
       "how pedestrians move: 'replay' (the recording, the published rule), 'yield' or 'social_force' (react to "
       "the ego); a name or {'type': name, **options} (see the pedestrian models below)"),
    # observation and forecasts
    _o("observation and forecasts", "observation", None, OBSERVATION, "",
       "the observation type and its options (see the observation types below)",
       factory=lambda: OBSERVATION.options("SharedSpaceObservation")),
    _o("observation and forecasts", "forecaster", "pcg", FORECASTER, "",
       "where observed agents will be: a forecaster name or {'type': name, **options} (see below)"),
    # reward
    _o("reward", "reward", None, OptionsDict(_reward_schema, '{"goal": 10.0, "collision": -20.0}'), "",
       "reward constants (see the reward options below); an update merges into the current ones",
       factory=lambda: _reward_schema().defaults()),
    # rendering
    _o("rendering", "screen_width", 800, Integer(1), "px", "frame width"),
    _o("rendering", "screen_height", 600, Integer(1), "px", "frame height"),
    _o("rendering", "render_forecasts", True, Boolean(), "", "draw the observed pedestrians' forecasts"),
    _o("rendering", "render_sensor_range", True, Boolean(), "", "draw the sensor range circle"),
    _o("rendering", "render_reference_path", False, Boolean(), "",
       "draw the recorded (human) car's path of the scenario"),
    _o("rendering", "render_legend", True, Boolean(), "", "draw a legend of the colours on every frame"),
    _o("rendering", "render_zoom", 1.0, Number(1.0), "",
       "1: the whole plaza; above 1 that much closer, the camera following the ego"),
    _o("rendering", "sync_road_objects", False, Boolean(), "",
       "write the crowd into highway-env road objects at every sub-step (for code reading road.objects)"),
    # highway-env's own keys, same meaning
    _o("highway-env", "show_trajectories", False, Boolean(), "", "highway-env: draw the ego's recent positions"),
    _o("highway-env", "render_agent", True, Boolean(), "", "highway-env: frames of the window (True) or the scene"),
    _o("highway-env", "offscreen_rendering", None, Nullable(Boolean(), "highway-env's default"), "",
       "highway-env: render without a window"),
    _o("highway-env", "manual_control", False, Boolean(), "",
       "highway-env: keyboard control in a human window (ContinuousAction)"),
    _o("highway-env", "real_time_rendering", False, Boolean(), "",
       "highway-env: a human window waits to show simulation time in real time"),
    _o("highway-env", "neighbour_vehicles_connected_lanes", False, Boolean(), "",
       "highway-env: no effect on the one-lane plaza (highway-env's reset reads it)"),
)

ENV_SCHEMA = Schema("config", ENV_OPTIONS, cross_check=_env_cross_check)

#: flat keys of earlier releases -> (the option dict they moved into, the option's new name)
DEPRECATED_KEYS: dict[str, tuple[str, str]] = {
    "max_pedestrians": ("observation", "max_pedestrians"),
    "max_vehicles": ("observation", "max_vehicles"),
    "sensor_range": ("observation", "sensor_range"),
    "forecast_covariance": ("observation", "forecast_covariance"),
    "flatten": ("observation", "flatten"),
    "pcg_name": ("forecaster", "checkpoint"),
    "pcg_checkpoint": ("forecaster", "checkpoint"),
    "pcg_predictor": ("forecaster", "predictor"),
    "pcg_context_range": ("forecaster", "context_range"),
    "pcg_precompute": ("forecaster", "precompute"),
}
#: other names of keys (same meaning, no warning)
ALIASES: dict[str, str] = {"recording": "dataset"}
#: highway-env keys that SharedSpace-v0 does not have, and why
REMOVED_KEYS: dict[str, str] = {
    "scaling": "the viewer fits the whole plaza into screen_width x screen_height",
    "centering_position": "the viewer fits the whole plaza into screen_width x screen_height",
    "other_vehicles_type": "other agents are replayed from the recording",
}


def _stacklevel() -> int:
    """Stack level of the first caller outside this package, gymnasium and highway-env (for warnings)."""
    frame, level = sys._getframe(1), 1
    while frame is not None:
        module = frame.f_globals.get("__name__", "")
        if not module.startswith(("sharedspace_env", "gymnasium", "highway_env")):
            return level
        frame, level = frame.f_back, level + 1
    return 2


def default_config(schema: Schema = ENV_SCHEMA) -> dict:
    """A fresh dict of every key's default (option dicts complete)."""
    return schema.defaults()


def apply_config(current: Mapping, update: Any, schema: Schema = ENV_SCHEMA, *, warn: bool = True) -> dict:
    """The config ``current`` with ``update`` applied, every value checked.

    Option dicts (``"action"``, ``"observation"``, ``"forecaster"``, ``"reward"``) merge into the
    current ones (same type) or replace them (another type). Deprecated flat keys are applied after the
    others (so ``{"forecaster": "pcg_cached", "pcg_precompute": True}`` keeps the option), each with a
    ``DeprecationWarning`` naming its new place. Raises :class:`ConfigError` / :class:`UnknownConfigKey`.
    """
    if update is None:
        return dict(current)
    if not isinstance(update, Mapping):
        raise ConfigError(f"config = {update!r}: expected a dict of options, e.g. {{'forecaster': 'pcg'}}")
    by_name = schema.by_name
    new = dict(current)
    moved = []
    if schema is ENV_SCHEMA:
        update = _resolve_aliases(update)
    for key, value in update.items():
        if key in DEPRECATED_KEYS:
            moved.append((key, value))
            continue
        if key not in by_name:
            if key in REMOVED_KEYS:
                raise UnknownConfigKey(f"config key {key!r} does not exist in SharedSpace-v0: {REMOVED_KEYS[key]}")
            valid = schema.names
            raise UnknownConfigKey(f"unknown config key {key!r}{did_you_mean(key, list(valid) + list(DEPRECATED_KEYS))}"
                                   f"; valid keys: {', '.join(valid)}")
        new[key] = by_name[key].kind.update(new.get(key), value, f"config[{key!r}]")
    moved.sort(key=lambda item: item[0] == "pcg_checkpoint")  # as before: a checkpoint path beats pcg_name
    for key, value in moved:
        new = _apply_deprecated(new, key, value, warn)
    if schema.cross_check is not None:
        schema.cross_check(new, schema.where)
    return new


def _resolve_aliases(update: Mapping) -> dict:
    """``update`` with alias keys under their key (``"recording"`` -> ``"dataset"``; ``None`` -> ``"hbs"``)."""
    out = {}
    for key, value in update.items():
        name = ALIASES.get(key, key)
        if name in out:
            raise ConfigError(f"config[{key!r}] and config[{name!r}] name the same option ({key!r} is an alias): "
                              f"give one of them")
        if name == "dataset" and value is None:
            value = "hbs"
        out[name] = value
    return out


def _apply_deprecated(cfg: dict, key: str, value: Any, warn: bool) -> dict:
    """``cfg`` with the deprecated flat ``key`` moved into its option dict.

    The old config had every ``pcg_*`` key whatever the forecaster; one the current forecaster type
    does not take (or ``pcg_checkpoint = None``, the old "no path") is ignored, as it was then."""
    section, name = DEPRECATED_KEYS[key]
    kind = ENV_SCHEMA[section].kind
    current = kind.options(cfg[section])
    takes = name in kind.schema(current["type"]).names
    ignored = ""
    if section == "forecaster" and key == "pcg_checkpoint" and value is None:
        ignored = "None keeps the checkpoint"
    elif section == "forecaster" and not takes:
        ignored = f"forecaster {current['type']!r} has no option {name!r}"
    elif not takes:
        raise UnknownConfigKey(f"config[{key!r}]: {section} type {current['type']!r} has no option {name!r}")
    if warn:
        place = f"config[{section!r}][{name!r}]" if section == "observation" else \
            f"config['forecaster'] = {{'type': ..., {name!r}: ...}}"
        note = f" (ignored here: {ignored})" if ignored else ""
        warnings.warn(f"config key {key!r} is deprecated and will be removed: use {place}{note}", DeprecationWarning,
                      stacklevel=_stacklevel())
    if not ignored:
        cfg[section] = kind.update(cfg[section], {name: value}, f"config[{key!r}] (now config[{section!r}][{name!r}])")
    return cfg


def option_groups(schema: Schema = ENV_SCHEMA) -> dict[str, list[Option]]:
    """The schema's options by group, in the documented order."""
    out: dict[str, list[Option]] = {g: [] for g in _GROUPS}
    for o in schema.options:
        out.setdefault(o.group, []).append(o)
    return {g: opts for g, opts in out.items() if opts}


@dataclass
class _Reference:
    """Markdown tables of the schemas (written into docs/environment.md)."""

    lines: list[str] = field(default_factory=list)

    def table(self, options: Iterable[Option], default_of: Callable[[Option], Any] | None = None) -> None:
        self.lines += ["| key | default | type and range | unit | meaning |", "|---|---|---|---|---|"]
        for o in options:
            default = default_of(o) if default_of else o.default
            self.lines.append(f"| `{o.name}` | {_md_default(default, o)} | {_md(o.kind.describe())} | {o.unit} | "
                              f"{_md(o.doc)} |")
        self.lines.append("")


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def _md_default(value: Any, option: Option) -> str:
    if option.factory is not None:
        value = option.make_default()
    if isinstance(value, dict):
        return f"`{{'type': {value['type']!r}, ...}}`" if "type" in value else "see below"
    return f"`{_md(_literal(value))}`"


def config_reference() -> str:
    """The configuration reference (markdown) generated from the schemas."""
    ref = _Reference()
    ref.lines += ["All keys of `SharedSpaceEnv.default_config()`, by topic. Option dicts (`action`, `observation`, "
                  "`forecaster`, `pedestrians`, `reward`) merge into the current options when they keep the type (or "
                  "name none) and replace them when they name another type; a plain forecaster or pedestrian model "
                  "name is that type with its default options.", ""]
    for group, options in option_groups().items():
        ref.lines += [f"#### {group[0].upper() + group[1:]}", ""]
        ref.table(options)
    sections = (("Observation types (`config['observation']`)", OBSERVATION),
                ("Action types (`config['action']`)", ACTION),
                ("Forecasters (`config['forecaster']`)", FORECASTER),
                ("Pedestrian models (`config['pedestrians']`)", PEDESTRIANS))
    for title, strategy in sections:
        ref.lines += [f"#### {title}", ""]
        for name, cls in strategy.registry().items():
            summary = (cls.__doc__ or "").strip().splitlines()[0].replace("``", "`") if cls.__doc__ else ""
            ref.lines += [f"`{{'type': '{name}'}}`: {_md(summary)}", ""]
            schema = strategy.schema(name)
            if schema.options:
                ref.table(schema.options)
            else:
                ref.lines += ["No options.", ""]
    ref.lines += ["#### Reward (`config['reward']`)", ""]
    ref.table(_reward_schema().options)
    ref.lines += ["#### Aliases", "", "Accepted under another name, with the same meaning: "
                  + ", ".join(f"`{a}` = `{k}`" for a, k in ALIASES.items()) + ".", ""]
    ref.lines += ["#### Deprecated keys", "",
                  "Accepted for one release with a `DeprecationWarning`, and mapped onto their new place:", "",
                  "| old key | new place |", "|---|---|"]
    for old, (section, name) in DEPRECATED_KEYS.items():
        place = f"`config['{section}']['{name}']`"
        if old == "pcg_name":
            place += " (a bundled name)"
        elif old == "pcg_checkpoint":
            place += " (a path)"
        ref.lines.append(f"| `{old}` | {place} |")
    ref.lines.append("")
    return "\n".join(ref.lines)


#: the marks around each generated block of docs/environment.md
BLOCK_BEGIN, BLOCK_END = "<!-- BEGIN GENERATED: {} (python -m sharedspace_env config-reference) -->", \
    "<!-- END GENERATED: {} -->"


def reference_blocks() -> dict[str, str]:
    """Name -> generated markdown of every generated block of docs/environment.md."""
    from .observation import layout_reference

    return {"observation-layout": layout_reference(), "config-reference": config_reference()}


def regenerate(text: str, source: str = "the document") -> str:
    """``text`` with every generated block replaced by its current content (each block must be present)."""
    for name, body in reference_blocks().items():
        begin, end = BLOCK_BEGIN.format(name), BLOCK_END.format(name)
        i, j = text.find(begin), text.find(end)
        if i < 0 or j < i:
            raise ValueError(f"{source}: no generated block {name!r} (a line {begin!r}, later {end!r})")
        text = text[: i + len(begin)] + "\n" + body.rstrip("\n") + "\n" + text[j:]
    return text
