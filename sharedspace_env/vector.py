"""Vector envs on the batched core (:mod:`sharedspace_env.core`): N episodes of ``SharedSpace-v0`` in
one process, stepped together, with the single env's observations, rewards and infos.

- :class:`SharedSpaceVectorEnv`: a Gymnasium ``VectorEnv``::

      envs = gymnasium.make_vec("SharedSpace-v0", num_envs=64, vectorization_mode="vector_entry_point",
                                config={**PAPER_CONFIG, "forecaster": "pcg_cached"})

  (or the id ``"sharedspace_env:SharedSpace-v0"`` without importing the package first). Autoreset
  mode: ``NEXT_STEP`` by default, Gymnasium's own (an env whose episode ended is reset by the next
  ``step``, which ignores its action and returns its reset observation with reward 0); pass
  ``autoreset_mode=AutoresetMode.SAME_STEP`` for the final observation and info in
  ``info["final_obs"]`` / ``info["final_info"]``. ``metadata["autoreset_mode"]`` states the mode.
  ``reset(seed=s)`` seeds env ``i`` with ``s + i`` (a list gives one seed per env); ``options``
  ``{"scenario_id": ..., "start_frame": ...}`` take one value for all envs or a sequence of one per
  env (None entries draw), and ``{"reset_mask": bool array}`` resets only some envs. Infos are
  Gymnasium's vector infos: a dict of arrays (one entry per env) with ``"_key"`` masks, the
  ``"rewards"`` terms nested the same way.
- :class:`SharedSpaceVecEnv`: a stable-baselines3 ``VecEnv`` with SB3's semantics (an env whose
  episode ends is reset in the same step; ``infos[i]["terminal_observation"]`` and
  ``infos[i]["TimeLimit.truncated"]``), so ``PPO("MultiInputPolicy", SharedSpaceVecEnv(config, 64))``
  works, also under ``agents.normalize.MaskedVecNormalize`` and SB3's ``VecMonitor``.

Rendering is not available on the batched core; use the single env for videos.
"""

from __future__ import annotations

import difflib
from typing import Any, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .core import CoreSpec, SharedSpaceCore, StepBatch, info_dicts

RESET_OPTIONS = ("scenario_id", "start_frame", "reset_mask")
_CORE_MODE = {AutoresetMode.NEXT_STEP: "next_step", AutoresetMode.SAME_STEP: "same_step",
              AutoresetMode.DISABLED: "disabled"}


def _per_env(name: str, value, n: int) -> list:
    """A reset option as one value per env: a scalar (or None) for all, or a sequence of ``n``."""
    if value is None or isinstance(value, (int, np.integer)):
        return [None if value is None else int(value)] * n
    try:
        values = list(value)
    except TypeError:
        raise ValueError(f"reset option {name!r} must be an int, None or a sequence of {n} of them, "
                         f"got {value!r}") from None
    if len(values) != n:
        raise ValueError(f"reset option {name!r} has {len(values)} entries for {n} envs")
    return [None if v is None else v for v in values]


def _parse_seeds(seed, n: int) -> list:
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"reset(seed=...) as a list needs one seed per env ({n}), got {len(seeds)}")
    return seeds


def _batch_obs(n: int, parts: list[tuple[np.ndarray, Any]], space_keys) -> Any:
    """One batch of observations from ``(envs, obs)`` parts (each obs with leading axis len(envs))."""
    first = parts[0][1]
    if space_keys is None:
        out = np.empty((n,) + first.shape[1:], first.dtype)
        for envs, obs in parts:
            out[envs] = obs
        return out
    out = {k: np.empty((n,) + first[k].shape[1:], first[k].dtype) for k in space_keys}
    for envs, obs in parts:
        for k in space_keys:
            out[k][envs] = obs[k]
    return out


#: info keys the single env has only at an episode's end (object arrays of dicts, None elsewhere)
PER_EPISODE_INFO = ("forecast_scores",)


def _add_vector_info(out: dict, n: int, envs: np.ndarray, info: dict) -> dict:
    """Gymnasium's vector info layout (as ``VectorEnv._add_info``): each key an array over envs with a
    ``"_key"`` bool mask, nested dicts the same way; ``info`` holds arrays over ``envs``."""
    for key, value in info.items():
        if key in PER_EPISODE_INFO:
            # a dict in the envs whose episode ended only (None elsewhere): as Gymnasium adds each env's
            for e, v in zip(np.asarray(envs).tolist(), value, strict=True):
                if v is not None:
                    out = _add_env_info(out, n, e, {key: v})
            continue
        if isinstance(value, dict):
            array = _add_vector_info(out.get(key, {}), n, envs, value)
        else:
            value = np.asarray(value)
            array = out.get(key)
            if array is None:
                if value.dtype == object:
                    array = np.full(n, None, object)
                else:
                    array = np.zeros((n,) + value.shape[1:], value.dtype)
            array[envs] = value
        mask = out.get(f"_{key}")
        if mask is None:
            mask = np.zeros(n, np.bool_)
        mask[envs] = True
        out[key], out[f"_{key}"] = array, mask
    return out


def _add_env_info(out: dict, n: int, env: int, info: dict) -> dict:
    """One env's ``info`` dict into the vector infos ``out``, exactly as ``VectorEnv._add_info`` does."""
    for key, value in info.items():
        if isinstance(value, dict):
            array = _add_env_info(out.get(key, {}), n, env, value)
        else:
            if key in out:
                array = out[key]
            elif type(value) in (int, float, bool) or issubclass(type(value), np.number):
                array = np.zeros(n, dtype=type(value))
            elif isinstance(value, np.ndarray):
                array = np.zeros((n, *value.shape), dtype=value.dtype)
            else:
                array = np.full(n, None, dtype=object)
            array[env] = value
        mask = out.get(f"_{key}", np.zeros(n, dtype=np.bool_))
        mask[env] = True
        out[key], out[f"_{key}"] = array, mask
    return out


class SharedSpaceVectorEnv(VectorEnv):
    """``num_envs`` episodes of ``SharedSpace-v0`` on the batched core, as a Gymnasium ``VectorEnv``.

    :param num_envs: N.
    :param config: the single env's config dict (flat or nested schema).
    :param autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default), ``SAME_STEP`` or ``DISABLED``.
    :param forecast_cache_dir: where the ``pcg_cached`` forecast table is cached (default: the user
        cache directory; False: memory only).
    :param forecast_diagnostics: False: no in-loop forecast diagnostics, so no ``forecast_scores`` or
        ``collision_forecast`` in the infos (see :class:`~sharedspace_env.core.SharedSpaceCore`); default True.
    """

    #: the single env whose defaults and rules the episodes follow
    ENV_ID = "SharedSpace-v0"

    def __init__(self, num_envs: int = 1, config: dict | None = None, *,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, render_mode: str | None = None,
                 forecast_cache_dir=None, progress: bool = False, forecast_diagnostics: bool = True, **kwargs) -> None:
        if kwargs:
            valid = ["num_envs", "config", "autoreset_mode", "forecast_cache_dir", "progress", "forecast_diagnostics"]
            name = sorted(kwargs)[0]
            close = difflib.get_close_matches(name, valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TypeError(f"SharedSpaceVectorEnv got an unexpected argument {name!r}{hint}; valid: {valid}")
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: the batched vector env does not render; use the single env "
                             "(gymnasium.make('SharedSpace-v0', render_mode=...)) for frames and videos")
        mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        spec = CoreSpec.from_env_config(config, env=self.ENV_ID)
        self.core = SharedSpaceCore(spec, num_envs, forecast_cache_dir=forecast_cache_dir, progress=progress,
                                    forecast_diagnostics=forecast_diagnostics)
        self.num_envs = self.core.num_envs
        self.autoreset_mode = mode
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        self.single_observation_space = spec.observation_space
        self.single_action_space = spec.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._keys = None if spec.flatten else list(self.single_observation_space.spaces)
        self._obs = None

    @property
    def config(self) -> dict:
        """The single env's resolved config."""
        return self.core.spec.config

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            close = difflib.get_close_matches(unknown[0], RESET_OPTIONS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            extra = "; the config is fixed when the vector env is made" if unknown[0] == "config" else ""
            raise KeyError(f"unknown reset option {unknown[0]!r}{hint}{extra}; valid: {list(RESET_OPTIONS)}")
        seeds = _parse_seeds(seed, n)
        ids = _per_env("scenario_id", options.get("scenario_id"), n)
        starts = _per_env("start_frame", options.get("start_frame"), n)
        mask = options.get("reset_mask")
        if mask is None:
            envs = np.arange(n)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with at least one "
                                 "True value")
            envs = np.nonzero(mask)[0]
        pick = lambda values: [values[int(e)] for e in envs]  # noqa: E731
        out = self.core.reset(envs, seeds=pick(seeds), scenario_ids=pick(ids), start_frames=pick(starts))
        parts = [(envs, out.obs)]
        if mask is not None and self._obs is not None:
            others = np.nonzero(~mask)[0]
            parts.insert(0, (others, self._take(self._obs, others)))
        elif mask is not None:
            raise RuntimeError("reset with a reset_mask needs a full reset() first")
        self._obs = _batch_obs(n, parts, self._keys)
        info = _add_vector_info({}, n, envs, out.info)
        return self._copy(self._obs), info

    def step(self, actions):
        n = self.num_envs
        res: StepBatch = self.core.step(actions, autoreset=_CORE_MODE[self.autoreset_mode])
        stepped, reset = res.stepped, res.reset
        rewards = np.zeros(n)
        terminated = np.zeros(n, np.bool_)
        truncated = np.zeros(n, np.bool_)
        rewards[stepped], terminated[stepped], truncated[stepped] = res.reward, res.terminated, res.truncated
        info: dict = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP and reset is not None:
            done = reset.envs
            keep = ~np.isin(stepped, done)
            final = np.full(n, None, object)
            pos = np.searchsorted(stepped, done)
            for e, j in zip(done, pos, strict=True):  # the few envs whose episode ended: their final observation
                final[e] = self._take(res.obs, j)
            info["final_obs"], info["_final_obs"] = final, np.isin(np.arange(n), done)
            info["final_info"] = _add_vector_info({}, n, done, _take_info(res.info, pos))
            info["_final_info"] = info["_final_obs"].copy()
            info = _add_vector_info(info, n, stepped[keep], _take_info(res.info, np.nonzero(keep)[0]))
            info = _add_vector_info(info, n, done, reset.info)
            parts = [(stepped[keep], self._take(res.obs, np.nonzero(keep)[0])), (done, reset.obs)]
        else:
            info = _add_vector_info(info, n, stepped, res.info)
            parts = [(stepped, res.obs)]
            if reset is not None:  # next-step autoreset: these envs were reset instead of stepped
                info = _add_vector_info(info, n, reset.envs, reset.info)
                parts.append((reset.envs, reset.obs))
        if len(parts) == 1 and len(parts[0][0]) == n:
            self._obs = parts[0][1]
        else:
            self._obs = _batch_obs(n, [p for p in parts if len(p[0])], self._keys)
        return self._copy(self._obs), rewards, terminated, truncated, info

    def _take(self, obs, idx):
        if self._keys is None:
            return obs[idx]
        return {k: obs[k][idx] for k in self._keys}

    def _copy(self, obs):
        return obs.copy() if self._keys is None else {k: v.copy() for k, v in obs.items()}

    def render(self):
        return None

    def close_extras(self, **kwargs) -> None:
        self._obs = None


class SharedSpacePaperVectorEnv(SharedSpaceVectorEnv):
    """``num_envs`` episodes of ``SharedSpacePaper-v0`` (the published benchmark's rules as defaults)."""

    ENV_ID = "SharedSpacePaper-v0"


def _take_info(info: dict, idx) -> dict:
    return {k: (_take_info(v, idx) if isinstance(v, dict) else v[idx]) for k, v in info.items()}


# ---------------------------------------------------------------------------------------------
# stable-baselines3
# ---------------------------------------------------------------------------------------------
def _sb3_vec_env_base():
    from stable_baselines3.common.vec_env import VecEnv

    return VecEnv


try:  # SB3 is a dependency of the agents, not of the env: the adapter exists when it is installed
    _VecEnv = _sb3_vec_env_base()
except ImportError:  # pragma: no cover
    _VecEnv = object


class SharedSpaceVecEnv(_VecEnv):
    """``n_envs`` episodes of ``SharedSpace-v0`` on the batched core, as a stable-baselines3 ``VecEnv``.

    :param config: the single env's config dict (flat or nested schema).
    :param n_envs: number of envs.
    :param seed: env ``i`` is seeded with ``seed + i`` at the first ``reset()`` (SB3's ``seed()``).
    :param forecast_cache_dir: see :class:`SharedSpaceVectorEnv`.
    :param env: the single env whose defaults the config updates: ``"SharedSpace-v0"`` (default) or
        ``"SharedSpacePaper-v0"``.
    :param step_infos: True (default): every env's info dict at every step. False: only the envs whose
        episode ended at the step get theirs (complete, as with True); the others get an empty dict.
        SB3's PPO, ``VecMonitor`` and ``VecNormalize`` read the ended envs' infos only, and building
        128 dicts of ~30 entries costs about as much per step as a tenth of the batched core.
    :param forecast_diagnostics: False: no in-loop forecast diagnostics, so no ``forecast_scores`` or
        ``collision_forecast`` in the infos (training reads neither); default True.

    ``step_wait()`` returns ``(obs dict of (n_envs, ...) float32, rewards (n_envs,) float32, dones
    (n_envs,) bool, infos list of n_envs dicts)``; an env whose episode ends is reset at once, its
    last observation in ``infos[i]["terminal_observation"]`` and its reset info in
    ``reset_infos[i]``; ``infos[i]["TimeLimit.truncated"]`` is True for a timeout.
    """

    def __init__(self, config: dict | None = None, n_envs: int = 1, seed: int | None = None, *, forecast_cache_dir=None,
                 progress: bool = False, env: str = "SharedSpace-v0", step_infos: bool = True,
                 forecast_diagnostics: bool = True) -> None:
        if _VecEnv is object:  # pragma: no cover
            raise ImportError("SharedSpaceVecEnv needs stable-baselines3 (pip install stable-baselines3)")
        self.core = SharedSpaceCore(CoreSpec.from_env_config(config, env=env), n_envs,
                                    forecast_cache_dir=forecast_cache_dir, progress=progress,
                                    forecast_diagnostics=forecast_diagnostics)
        spec = self.core.spec
        self.render_mode = None
        super().__init__(self.core.num_envs, spec.observation_space, spec.action_space)
        self._keys = None if spec.flatten else list(spec.observation_space.spaces)
        self._actions = None
        self.step_infos = bool(step_infos)
        if seed is not None:
            self.seed(seed)

    @property
    def config(self) -> dict:
        return self.core.spec.config

    def reset(self):
        n = self.num_envs
        ids, starts = [], []
        for i, opts in enumerate(self._options):
            unknown = sorted(set(opts or {}) - {"scenario_id", "start_frame"})
            if unknown:
                raise KeyError(f"env {i}: unknown reset option {unknown[0]!r}; valid: ['scenario_id', 'start_frame']")
            ids.append((opts or {}).get("scenario_id"))
            starts.append((opts or {}).get("start_frame"))
        out = self.core.reset(None, seeds=list(self._seeds), scenario_ids=ids, start_frames=starts)
        self.reset_infos = info_dicts(out.info, n)
        self._reset_seeds()
        self._reset_options()
        return out.obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        n = self.num_envs
        res = self.core.step(self._actions, autoreset="same_step")
        dones = res.terminated | res.truncated
        timeout = (res.truncated & ~res.terminated).tolist()
        if self.step_infos:
            infos = info_dicts(res.info, n)
            for i in range(n):
                infos[i]["TimeLimit.truncated"] = timeout[i]
        else:  # the ended envs' infos only (the same dicts), empty ones for the others
            infos = [{} for _ in range(n)]
            ended = np.flatnonzero(dones)
            for e, info in zip(ended.tolist(), info_dicts(_take_info(res.info, ended), len(ended)), strict=True):
                info["TimeLimit.truncated"] = timeout[e]
                infos[e] = info
        obs = res.obs
        if res.reset is not None:
            done = res.reset.envs
            reset_infos = info_dicts(res.reset.info, len(done))
            for j, e in enumerate(done):  # the envs whose episode ended
                if self._keys is None:
                    infos[e]["terminal_observation"] = obs[e].copy()
                else:
                    infos[e]["terminal_observation"] = {k: obs[k][e].copy() for k in self._keys}
                self.reset_infos[e] = reset_infos[j]
            if self._keys is None:
                obs[done] = res.reset.obs
            else:
                for k in self._keys:
                    obs[k][done] = res.reset.obs[k]
        return obs, res.reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """Attributes shared by all envs: ``render_mode``, ``config``, ``spec`` (the core's), or any
        attribute of the core's spec (``data_dt``, ``scenarios``, ...)."""
        if attr_name == "render_mode":
            value = None
        elif attr_name == "config":
            value = self.core.spec.config
        elif attr_name == "spec":
            value = self.core.spec
        elif hasattr(self.core.spec, attr_name):
            value = getattr(self.core.spec, attr_name)
        else:
            raise AttributeError(f"SharedSpaceVecEnv envs have no attribute {attr_name!r}")
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"SharedSpaceVecEnv: attribute {attr_name!r} cannot be set; "
                             "make a new env with another config")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"SharedSpaceVecEnv envs have no method {method_name!r} "
                             "(the envs are rows of one batched core)")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]
