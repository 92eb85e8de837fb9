"""Driving policies and loading a trained one with everything it was trained with.

A policy has ``reset(env, obs, info)`` at the start of an episode and ``act(obs) -> action`` every step.
Baselines need no model: ``human`` (the recorded driver), ``constant-speed``, ``stopped``. A trained
PPO policy (:class:`TrainedPolicy`) carries the env it was trained on (:class:`PolicyEnv`: env id,
rules, env config) and its observation normalisation, so that an evaluation cannot run it on other
rules, another action meaning or raw observations without being told to. :func:`load_policy` reads:

- a policy directory written by ``agents.train`` (``model.zip`` or ``policy.zip``, ``normalization.json``,
  ``config.json``), a run directory (its ``best/``) or a bundled policy's name (``agents/policies/``);
- a stable-baselines3 model ``.zip`` as SB3 users save it (``model.save("ppo")``), with its
  ``VecNormalize`` pickle beside it (``ppo_vecnormalize.pkl``) and ``ppo_env.json`` saying which env it
  was trained on (:func:`save_policy_env`; ``examples/train_ppo.py`` writes both).
"""

from __future__ import annotations

import json
import math
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from agents.config import RULES, TrainConfig
from agents.errors import UserError, did_you_mean
from predictor.data.atomic import atomic_write_text

#: policies that need no trained model, by their ``--policy`` name
BASELINES = ("human", "constant-speed", "stopped")
#: beside an SB3 ``<stem>.zip``: the files saying how it was trained
VECNORMALIZE_SUFFIX = "_vecnormalize.pkl"
POLICY_ENV_SUFFIX = "_env.json"


# ---------------------------------------------------------------------------------------------
# Baselines
# ---------------------------------------------------------------------------------------------
class Policy:
    """A driving policy: ``reset`` at the start of an episode, then ``act`` every step."""

    name = "policy"

    def reset(self, env, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:  # noqa: B027 - optional hook
        pass

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError


class ConstantActionPolicy(Policy):
    """Always the same action (for tests and sanity checks)."""

    def __init__(self, action: Sequence[float], name: str = "constant-action"):
        self.action = np.asarray(action, dtype=np.float32)
        self.name = name

    def act(self, obs):
        return self.action.copy()


class ConstantSpeedPolicy(Policy):
    """Keep the starting speed and turn toward the goal; ignores everyone (a lower bound on safety).

    Reads the action semantics from the env (``config["action"]["type"]`` and its action type): with
    ``"Unicycle"`` action[0] commands a speed through the action type's ``speed_action(m/s)`` and
    action[1] a heading change of ``action[1] * max_heading_change`` rad per step; with
    ``"ContinuousAction"`` (bicycle) action[0] is an acceleration (0 holds the speed) and action[1] the
    steering angle on ``steering_range`` (rad).
    """

    name = "constant-speed"

    def reset(self, env, obs, info):
        base = env.unwrapped
        self.kind = (getattr(base, "config", {}) or {}).get("action", {}).get("type", "ContinuousAction")
        action_type = base.action_type
        if self.kind == "Unicycle":
            self.speed_action = float(np.clip(action_type.speed_action(self.start_speed(obs)), -1, 1))
            self.turn_scale = float(action_type.max_heading_change)
        else:
            self.speed_action = self.bicycle_speed_action()
            steering = action_type.steering_range  # rad
            self.turn_scale = float(max(abs(steering[0]), abs(steering[1])))

    def start_speed(self, obs) -> float:
        """The speed (m/s) this policy holds: the ego's speed at the start."""
        return float(obs["ego"][0])

    def bicycle_speed_action(self) -> float:
        return 0.0  # zero acceleration holds the speed

    def act(self, obs):
        bearing = math.atan2(float(obs["ego"][4]), float(obs["ego"][3]))  # goal direction in the ego frame
        return np.array([self.speed_action, np.clip(bearing / self.turn_scale, -1.0, 1.0)], dtype=np.float32)


class StoppedPolicy(ConstantSpeedPolicy):
    """Stop at the first decision and stay put: how often the replayed pedestrians, who do not react
    to the ego, walk into a car that does nothing (a diagnostic, not a driver: it never arrives).

    Unicycle: speed 0 at once; bicycle: full braking (its speed range stops at 0)."""

    name = "stopped"

    def start_speed(self, obs) -> float:
        return 0.0

    def bicycle_speed_action(self) -> float:
        return -1.0

    def act(self, obs):
        return np.array([self.speed_action, 0.0], dtype=np.float32)


class HumanPolicy(Policy):
    """The recorded driver: :class:`sharedspace_env.human.HumanDriver` (the env's ``"Replay"`` action type
    moves the ego along the recorded car's track and ignores the action). Runs under
    :func:`human_env_config` only."""

    name = "human"

    def reset(self, env, obs, info):
        from sharedspace_env.human import HumanDriver

        try:
            self.driver = HumanDriver(env)
        except ValueError as exc:
            raise UserError(f"--policy human: {exc}") from None

    def act(self, obs):
        action, _ = self.driver.predict(obs, deterministic=True)
        return action


def human_env_config() -> dict[str, Any]:
    """The human-driver reference rules (replayed car, 1 m circle, overlaps are intrusions)."""
    from sharedspace_env.env import HUMAN_REPLAY_CONFIG

    return dict(HUMAN_REPLAY_CONFIG)


# ---------------------------------------------------------------------------------------------
# Trained policies
# ---------------------------------------------------------------------------------------------
@dataclass
class PolicyEnv:
    """The env a policy was trained on: ``gymnasium.make(env_id, config=resolve_env_config(rules, env_config, split))``.

    ``source``: the file that says so (``config.json`` or ``<stem>_env.json``)."""

    env_id: str
    rules: str
    env_config: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    @classmethod
    def from_train_config(cls, cfg: TrainConfig, source: str) -> "PolicyEnv":
        return cls(cfg.env_id, cfg.rules, dict(cfg.env_config), source)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "PolicyEnv":
        """Read ``<stem>_env.json`` (:func:`save_policy_env`); a bad file is a :class:`UserError` naming it."""
        data = _read_json(Path(path), "a JSON object {\"env_id\", \"rules\", \"env_config\"}")
        missing = [k for k in ("env_id", "rules", "env_config") if k not in data]
        unknown = sorted(set(data) - {"env_id", "rules", "env_config"})
        if missing or unknown or not isinstance(data.get("env_config"), dict):
            raise UserError(f"{path}: expected the keys env_id, rules and env_config (a JSON object); "
                            f"missing {missing}, unknown {unknown}")
        if data["rules"] not in RULES:
            raise UserError(f"{path}: rules {data['rules']!r}: expected one of {', '.join(RULES)}"
                            + did_you_mean(data["rules"], RULES))
        return cls(str(data["env_id"]), data["rules"], dict(data["env_config"]), str(path))


def save_policy_env(model_path: str | os.PathLike, env_id: str, rules: str, env_config: dict[str, Any]) -> Path:
    """Write ``<stem>_env.json`` beside an SB3 model ``<stem>.zip`` (atomically): the env id, the rules
    (``"paper"`` or ``"highway"``, see :data:`agents.config.RULES`) and the env config on top of them that
    the model was trained with, so that ``agents.evaluate`` runs it on the same env. Returns the path."""
    if rules not in RULES:
        raise ValueError(f"rules must be one of {RULES}, got {rules!r}")
    model_path = Path(model_path)
    stem = model_path.name[:-4] if model_path.name.endswith(".zip") else model_path.name
    path = model_path.with_name(stem + POLICY_ENV_SUFFIX)
    payload = {"env_id": env_id, "rules": rules, "env_config": env_config}
    atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=True, default=str) + "\n")
    return path


class TrainedPolicy(Policy):
    """A trained stable-baselines3 policy acting deterministically (the mean action) on observations
    normalised as in training.

    :param model: an SB3 ``PPO`` or a ``MultiInputActorCriticPolicy`` (anything with ``predict``).
    :param normalizer: ``obs -> normalised obs`` (None: the policy reads raw observations).
    :param trained_on: the env the policy was trained on (None: unknown).
    """

    def __init__(self, model, normalizer: Callable | None = None, name: str = "policy", *,
                 trained_on: PolicyEnv | None = None, model_path: Path | None = None,
                 normalization_path: Path | None = None, train_config: TrainConfig | None = None):
        self.model = model
        self.normalizer = normalizer
        self.name = name
        self.trained_on = trained_on
        self.model_path = model_path
        self.normalization_path = normalization_path
        self.config = train_config

    @classmethod
    def from_model(cls, model, normalizer=None, name: str = "policy") -> "TrainedPolicy":
        """Wrap an in-memory model (used for validation during training)."""
        return cls(model, normalizer, name)

    def check_observation_space(self, space) -> None:
        """A :class:`UserError` when the env's Dict observation ``space`` does not have the shapes the
        policy was trained on (another ``forecast_covariance`` or observation option, more rows)."""
        trained = getattr(self.model, "observation_space", None)
        if trained is None or not hasattr(trained, "spaces") or not hasattr(space, "spaces"):
            return
        want = {k: tuple(s.shape) for k, s in trained.spaces.items()}
        got = {k: tuple(s.shape) for k, s in space.spaces.items()}
        if want != got:
            diff = {k: (want.get(k), got.get(k)) for k in sorted(set(want) | set(got)) if want.get(k) != got.get(k)}
            raise UserError(f"policy {self.name}: trained on observations of shapes {want}, the env gives {got} "
                            f"(differs in {diff}); evaluate it with the env config it was trained with")

    def act(self, obs):
        if self.normalizer is not None:
            obs = self.normalizer(obs)
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def bundled_policies() -> list[str]:
    """Names of the trained policies shipped in ``agents/policies/`` (each a directory)."""
    from importlib.resources import files

    root = files("agents") / "policies"
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir()
                  if p.is_dir() and ((p / "policy.zip").is_file() or (p / "model.zip").is_file()))


def _bundled_dir(name: str) -> Path:
    from importlib.resources import files

    return Path(str(files("agents") / "policies" / name))


def _model_in(directory: Path) -> Path | None:
    return next((directory / n for n in ("model.zip", "policy.zip") if (directory / n).is_file()), None)


def resolve_policy_path(spec: str) -> Path:
    """The model file of ``spec``: a policy directory's ``model.zip`` / ``policy.zip``, a run directory's
    ``best/``, a bundled policy's name, or an SB3 ``.zip`` (the suffix may be left out, as SB3 allows).
    Anything else is a :class:`UserError` listing what was expected."""
    path = Path(spec)
    if path.is_dir():
        for directory in (path, path / "best"):
            model = _model_in(directory)
            if model is not None:
                return model
    elif path.is_file() and path.suffix == ".zip":
        return path
    elif not path.suffix and Path(spec + ".zip").is_file():
        return Path(spec + ".zip")
    bundled = bundled_policies()
    if spec in bundled:
        return _model_in(_bundled_dir(spec))  # type: ignore[return-value]
    raise UserError(
        f"no trained policy at {spec!r}: expected a directory with model.zip (agents.train's run "
        f"directory, its best/ or final/), an SB3 model .zip, a bundled policy ({', '.join(bundled)}) or "
        f"one of {', '.join(BASELINES)}" + did_you_mean(spec, [*bundled, *BASELINES])
    )


def policy_name(spec: str, model_path: Path) -> str:
    """A name for result files: the bundled name; a run's name for its ``best/`` (``<run>_final`` for
    ``final/``, ``<run>_step_<N>`` for a checkpoint); a directory's name; an SB3 ``.zip``'s stem."""
    if spec in bundled_policies() and not Path(spec).exists():
        return spec
    if model_path.name not in ("model.zip", "policy.zip"):
        return model_path.stem
    directory = model_path.resolve().parent
    if directory.name == "best":
        return directory.parent.name
    if directory.name == "final":
        return f"{directory.parent.name}_final"
    if directory.parent.name == "checkpoints":
        return f"{directory.parent.parent.name}_{directory.name}"
    return directory.name


def _read_json(path: Path, expected: str) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise UserError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(
            f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); expected {expected}"
        ) from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected {expected}, found a JSON {type(data).__name__}")
    return data


def load_normalizer(path: Path, observation_space) -> Callable:
    """The observation normalisation in ``path``: ``normalization.json`` (``agents.train``'s
    :class:`agents.normalize.ObservationNormalizer` statistics) or an SB3 ``VecNormalize`` pickle
    (``*.pkl``, as ``VecNormalize.save`` writes it). A bad file is a :class:`UserError` naming it."""
    from agents.normalize import STATS_FORMAT, ObservationNormalizer

    if path.suffix == ".pkl":
        from stable_baselines3.common.vec_env import VecNormalize

        try:
            with open(path, "rb") as fh:
                vec_normalize = pickle.load(fh)  # noqa: S301 - the user's own file, as VecNormalize.load does
        except Exception as exc:  # noqa: BLE001 - any unreadable pickle gets the same line
            raise UserError(f"{path}: cannot be read as a VecNormalize pickle ({type(exc).__name__}: {exc})") from None
        if not isinstance(vec_normalize, VecNormalize):
            raise UserError(f"{path}: holds a {type(vec_normalize).__name__}, expected an SB3 VecNormalize")
        vec_normalize.training = False
        return vec_normalize.normalize_obs
    stats = _read_json(path, f"observation statistics written by agents.train (format {STATS_FORMAT})")
    try:
        return ObservationNormalizer(stats, observation_space, source=str(path))
    except (KeyError, TypeError, ValueError) as exc:
        message = exc.args[0] if isinstance(exc, ValueError) and exc.args else f"missing or malformed entry {exc}"
        raise UserError(message if str(message).startswith(str(path)) else f"{path}: {message}") from None


def load_model(path: Path, device: str = "cpu"):
    """An SB3 ``PPO`` (``model.zip``, any SB3 save) or a policy network alone (``policy.zip``, as bundled)."""
    try:
        if path.name == "policy.zip":
            from stable_baselines3.common.policies import MultiInputActorCriticPolicy

            return MultiInputActorCriticPolicy.load(str(path), device=device)
        from stable_baselines3 import PPO

        return PPO.load(path, device=device)
    except Exception as exc:  # noqa: BLE001 - truncated zips, foreign pickles, torch errors: one line
        what = (
            "a policy network saved by agents.bundle" if path.name == "policy.zip" else "a stable-baselines3 PPO model"
        )
        raise UserError(f"{path}: cannot be read as {what} ({type(exc).__name__}: {exc})") from None


def load_trained_policy(
    spec: str, *, normalization: str | os.PathLike | None = None, no_normalization: bool = False, device: str = "cpu"
) -> TrainedPolicy:
    """A trained policy with the env it was trained on and its observation normalisation.

    ``normalization``: a statistics file to use instead of the one beside the model. Without one, a
    policy trained on normalised observations is refused (:class:`UserError`) unless
    ``no_normalization`` says to run it on raw observations.
    """
    model_path = resolve_policy_path(spec)
    directory = model_path.parent
    policy_dir = model_path.name in ("model.zip", "policy.zip") and (
        (directory / "config.json").is_file() or (directory / "normalization.json").is_file()
    )
    train_config: TrainConfig | None = None
    trained_on: PolicyEnv | None = None
    if policy_dir:
        config_path, stats_path = directory / "config.json", directory / "normalization.json"
        if config_path.is_file():
            try:
                train_config = TrainConfig.load(config_path)
            except (ValueError, TypeError) as exc:
                raise UserError(str(exc) if str(config_path) in str(exc) else f"{config_path}: {exc}") from None
            trained_on = PolicyEnv.from_train_config(train_config, str(config_path))
        expected_stats = f"{stats_path}"
    else:
        stem = model_path.name[:-4]
        env_file = directory / (stem + POLICY_ENV_SUFFIX)
        if env_file.is_file():
            trained_on = PolicyEnv.load(env_file)
        stats_path = directory / (stem + VECNORMALIZE_SUFFIX)
        expected_stats = f"{stats_path} (VecNormalize.save)"
    if normalization is not None:
        stats_path = Path(normalization)
        if not stats_path.is_file():
            raise UserError(f"--normalization {normalization}: no such file")
    model = load_model(model_path, device)
    normalizer = None
    trained_raw = train_config is not None and not train_config.norm_obs
    if no_normalization or (trained_raw and not stats_path.is_file()):
        stats_path = None
    elif stats_path.is_file():
        normalizer = load_normalizer(stats_path, model.observation_space)
    else:
        raise UserError(
            f"policy {spec}: no observation statistics at {expected_stats}. It was trained on normalised "
            "observations and would act on raw ones as if they meant something else; pass "
            "--normalization FILE, or --no-normalization if it was trained on raw observations"
        )
    return TrainedPolicy(
        model,
        normalizer,
        policy_name(spec, model_path),
        trained_on=trained_on,
        model_path=model_path,
        normalization_path=stats_path,
        train_config=train_config,
    )


def load_policy(
    spec: str, *, normalization: str | os.PathLike | None = None, no_normalization: bool = False, device: str = "cpu"
) -> Policy:
    """``human``, ``constant-speed``, ``stopped``, or a trained policy (:func:`load_trained_policy`)."""
    if spec == "human":
        return HumanPolicy()
    if spec == "constant-speed":
        return ConstantSpeedPolicy()
    if spec == "stopped":
        return StoppedPolicy()
    return load_trained_policy(spec, normalization=normalization, no_normalization=no_normalization, device=device)
