"""One configuration for a PPO run, saved beside the model as ``config.json``."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from predictor.data.atomic import atomic_write_bytes

DEFAULT_ENV_ID = "sharedspace_env:SharedSpace-v0"
#: the scenario splits of SharedSpace-v0
SPLITS = ("train", "validation", "test", "all")
#: "paper": unicycle ego, 1 m circle, other vehicles ignored (sharedspace_env.env.PAPER_CONFIG), for
#: comparison with Golchoubian et al. (IEEE T-IV 2024); "highway": the env's defaults (highway-env
#: kinematic bicycle, rectangle ego, other cars and cyclists collide).
RULES = ("paper", "highway")
#: how the training envs are run (agents.train.make_vec_env)
VEC_ENVS = ("batched", "dummy", "subproc")


def merge_env_config(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """``update`` on top of ``base``: option dicts (``"action"``, ``"observation"``, ``"reward"``, a
    ``{"type": ...}`` forecaster) merge as in ``SharedSpaceEnv.configure`` (``{"action": {"allow_reverse":
    false}}`` keeps the base's unicycle; another ``"type"`` replaces it), other entries are replaced."""
    if not any(isinstance(base.get(k), dict) and isinstance(v, dict) for k, v in update.items()):
        return {**base, **update}
    from sharedspace_env.env import merge_options

    merged = {
        key: merge_options(base[key], value) if isinstance(base.get(key), dict) and isinstance(value, dict) else value
        for key, value in update.items()
    }
    return {**base, **merged}


def resolve_env_config(rules: str, env_config: dict[str, Any], split: str) -> dict[str, Any]:
    """Env config for ``rules`` with ``env_config`` on top (option dicts merged) and ``split`` last."""
    if rules not in RULES:
        raise ValueError(f"unknown rules {rules!r}; expected one of {RULES}")
    if rules == "highway":  # the env's own defaults: nothing to merge onto
        return {**env_config, "split": split}
    from sharedspace_env.env import PAPER_CONFIG

    base = {k: (dict(v) if isinstance(v, dict) else v) for k, v in PAPER_CONFIG.items()}  # callers may mutate
    return {**merge_env_config(base, env_config), "split": split}


def forecaster_name(value: Any) -> str | None:
    """The forecaster's name in an env config's ``"forecaster"`` entry: a plain name, or the ``"type"`` of
    a ``{"type": name, ...options}`` dict; None when the entry is absent."""
    if isinstance(value, dict):
        return value.get("type")
    return value


def with_forecaster(env_config: dict[str, Any], name: str, keep_options: bool = False) -> dict[str, Any]:
    """``env_config`` with forecaster ``name``; ``keep_options`` keeps the options of a
    ``{"type": ..., options}`` entry (for a forecaster that stands in for the same model)."""
    current = env_config.get("forecaster")
    value: Any = {**current, "type": name} if keep_options and isinstance(current, dict) else name
    return {**env_config, "forecaster": value}


#: env options that only shape training episodes; evaluation switches them off
TRAINING_ONLY_ENV_OPTIONS = {"random_start_frames": 0, "goal_margin": 0.0}


def evaluation_env_config(env_config: dict[str, Any]) -> dict[str, Any]:
    """``env_config`` with the training-only augmentations off, so every evaluation episode starts at the
    published frame 5 or at the protocol's explicit start offset (validation, test, demo)."""
    return {**env_config, **{k: v for k, v in TRAINING_ONLY_ENV_OPTIONS.items() if k in env_config}}


#: the headline recipe's env config on top of the paper rules (agents/recipes/headline.json)
HEADLINE_ENV_CONFIG = {
    "forecaster": "pcg_cached",
    "observation": {"closest_approach": True},
    "reward": {"forecast_collision": 0.0},
    "random_start_frames": 15,
}


@dataclass
class TrainConfig:
    """Every setting of a training run. ``env_config`` is passed to ``gymnasium.make(config=...)``;
    the split of the training env is forced to ``train_split`` and that of model selection to
    ``val_split``, so no run can select on the test split.

    The defaults are the headline recipe's (``agents/recipes/headline.json``; a test keeps them equal):
    paper rules, closest-approach columns, no forecast-collision reward, random start frames, memoised
    PCG forecasts, and the driving study's PPO settings."""

    # environment
    env_id: str = DEFAULT_ENV_ID
    rules: str = "paper"  # "paper": the published benchmark's rules (PAPER_CONFIG); "highway": env defaults
    env_config: dict[str, Any] = field(default_factory=lambda: json.loads(json.dumps(HEADLINE_ENV_CONFIG)))
    train_split: str = "train"
    val_split: str = "validation"
    # one process stepping 8 envs with batched policy inference is about 2x the env steps per CPU
    # second of 2 SubprocVecEnv workers here (the policy forward, not the env, dominates a step)
    n_envs: int = 8
    # "batched" (the batched core: all envs in this process, stepped together; SharedSpace ids only),
    # "dummy" (single envs one after the other in this process) or "subproc" (one worker process per env)
    vec_env: str = "batched"
    # run
    total_timesteps: int = 1_500_000
    seed: int = 0
    run_dir: str = "runs/ppo"
    recipe: str | None = None  # the named recipe (agents/recipes/) the settings started from; flags may override
    # hardware: "cpu" (one torch thread, what the tests and CI assume), "cuda" / "cuda:N", or "auto"
    # (cuda when torch sees a GPU); not part of a recipe, so a resumed run may change it
    device: str = "cpu"
    # torch threads of the PPO update (the gradient epochs; the rollout stays on one thread). More than 1
    # helps only on cores no other job uses: with the other core busy, 2 threads made the update 4x slower
    # here. Not part of a recipe, so a resumed run may change it
    update_threads: int = 1
    checkpoint_freq: int = 100_000  # env steps between checkpoints
    eval_freq: int = 100_000  # env steps between validation evaluations (0: never)
    eval_max_scenarios: int = 0  # 0: every scenario of the validation split
    # start frames of each validation scenario (None: the scenario's own start); several offsets make
    # the selection less noisy than one episode per scenario (48 validation scenarios saturate early)
    eval_start_offsets: list = field(default_factory=lambda: [5, 10, 15])
    # PPO
    n_steps: int = 256  # per env (8 x 256 = 2,048 steps per update)
    batch_size: int = 256
    n_epochs: int = 5
    learning_rate: float = 2e-4
    lr_schedule: str = "linear"  # "constant" or "linear" (to 0 at total_timesteps)
    ent_coef: float = 0.001
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    target_kl: float | None = 0.02  # stop an update's epochs early when the approximate KL exceeds 1.5x this
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -0.5
    # network
    embed_dim: int = 64
    n_heads: int = 4
    features_dim: int = 128
    net_arch: list[int] = field(default_factory=lambda: [128, 128])
    # normalisation
    norm_obs: bool = True
    norm_reward: bool = True
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    def __post_init__(self) -> None:
        self._check_types()
        checks = [
            (self.vec_env in VEC_ENVS, f"vec_env must be one of {', '.join(VEC_ENVS)}", ["vec_env"]),
            (self.rules in RULES, f"rules must be one of {RULES}", ["rules"]),
            (self.lr_schedule in ("constant", "linear"), "lr_schedule must be 'constant' or 'linear'", ["lr_schedule"]),
            (self.n_envs >= 1, "n_envs must be >= 1", ["n_envs"]),
            (self.update_threads >= 1, "update_threads must be >= 1", ["update_threads"]),
            (self.total_timesteps > 0, "total_timesteps must be > 0", ["total_timesteps"]),
            (
                self.n_steps * self.n_envs >= self.batch_size >= 2,
                "batch_size must be in [2, n_steps * n_envs]",
                ["batch_size", "n_steps", "n_envs"],
            ),
            (self.embed_dim % self.n_heads == 0, "embed_dim must be divisible by n_heads", ["embed_dim", "n_heads"]),
            (self.checkpoint_freq > 0, "checkpoint_freq must be > 0", ["checkpoint_freq"]),
            (self.eval_freq >= 0, "eval_freq must be >= 0", ["eval_freq"]),
            (
                len(self.eval_start_offsets) > 0
                and all(
                    o is None or (isinstance(o, int) and not isinstance(o, bool) and o >= 0)
                    for o in self.eval_start_offsets
                ),
                "eval_start_offsets must be a non-empty list of null or non-negative integers",
                ["eval_start_offsets"],
            ),
            (
                "split" not in self.env_config,
                "set the split with train_split / val_split, not env_config['split']",
                ["env_config"],
            ),
            (
                self.train_split in SPLITS and self.val_split in SPLITS,
                f"train_split and val_split must be one of {SPLITS}",
                ["train_split", "val_split"],
            ),
            (
                re.fullmatch(r"cpu|auto|cuda(:\d+)?|mps", self.device) is not None,
                "device must be cpu, cuda, cuda:N or auto",
                ["device"],
            ),
        ]
        for ok, message, names in checks:
            if not ok:
                got = ", ".join(f"{n}={getattr(self, n)!r}" for n in names)
                raise ValueError(f"TrainConfig: {message} (got {got})")

    def _check_types(self) -> None:
        """Every field holds its annotated type (an int where a float is expected is fine; a bool is not a number)."""
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value, kind = getattr(self, f.name), hints[f.name]
            options = typing.get_args(kind) if typing.get_origin(kind) in (typing.Union, types.UnionType) else (kind,)
            ok = False
            for option in options:
                base = typing.get_origin(option) or option
                if option is type(None):
                    ok = ok or value is None
                elif base is float:
                    ok = ok or (isinstance(value, (int, float)) and not isinstance(value, bool))
                elif base is int:
                    ok = ok or (isinstance(value, int) and not isinstance(value, bool))
                else:
                    ok = ok or isinstance(value, base)
            if not ok:
                raise ValueError(f"TrainConfig: {f.name} must be {getattr(kind, '__name__', kind)}, got {value!r}")

    def _summary(self) -> str:
        return ", ".join(f"{k}={v!r}" for k, v in dataclasses.asdict(self).items())

    # ---------------------------------------------------------------------------------------
    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> "TrainConfig":
        unknown = sorted(set(data) - set(cls.field_names()))
        if unknown:
            from agents.errors import did_you_mean

            hints = "".join(did_you_mean(k, cls.field_names()) for k in unknown)
            raise ValueError(f"{source}: unknown keys {unknown}{hints}; valid keys: {cls.field_names()}")
        return cls(**data)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "TrainConfig":
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"config file {path} does not exist") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a JSON object of TrainConfig fields, got {type(data).__name__}")
        return cls.from_dict(data, source=str(path))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def save(self, path: str | os.PathLike) -> None:
        atomic_write_bytes(path, (json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n").encode())

    def env_kwargs_config(self, split: str) -> dict[str, Any]:
        """The ``config=`` for ``gymnasium.make``: the rules, then ``env_config``, then the split."""
        return resolve_env_config(self.rules, self.env_config, split)

    def replace(self, **changes: Any) -> "TrainConfig":
        return TrainConfig.from_dict({**self.to_dict(), **changes})
