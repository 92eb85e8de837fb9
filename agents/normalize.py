"""Observation and reward normalisation for the SharedSpace-v0 Dict observation.

SB3's ``VecNormalize`` keeps one mean/std per array element, so the statistics of pedestrian
row 40 would mostly be those of padding zeros, and it would also rescale the masks. This variant:

- normalises vector keys ("ego") per element, like ``VecNormalize``;
- normalises set keys ("pedestrians", "vehicles") per *feature*, pooled over the real rows only
  (rows whose mask is 1), and leaves padded rows exactly zero;
- never touches the mask keys;
- normalises rewards by the running std of the discounted return, as ``VecNormalize`` does.

Its statistics are saved as JSON (:meth:`MaskedVecNormalize.stats_dict`), small and safe to ship.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from agents.extractor import SET_KEYS

STATS_FORMAT = "sharedspace.MaskedVecNormalize/1"


def split_keys(observation_space: spaces.Dict) -> tuple[list[str], dict[str, str], list[str]]:
    """(vector keys, {set key: mask key}, mask keys) of a Dict observation space."""
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(f"MaskedVecNormalize needs a Dict observation space, got {observation_space}")
    sets = {k: m for k, m in SET_KEYS if k in observation_space.spaces}
    for key, mask_key in sets.items():
        if mask_key not in observation_space.spaces:
            raise ValueError(f"observation key {key!r} needs a mask key {mask_key!r}")
    masks = list(sets.values())
    vectors = [k for k in observation_space.spaces if k not in sets and k not in masks]
    return vectors, sets, masks


def normalize_observation(obs: dict[str, np.ndarray], obs_rms: dict[str, Any], set_keys: dict[str, str],
                          clip_obs: float, epsilon: float) -> dict[str, np.ndarray]:
    """Normalise the keys of ``obs`` that have statistics in ``obs_rms`` (objects with ``mean`` and
    ``var``); set rows use per-feature statistics and padded rows (mask 0) stay exactly zero; other
    keys (the masks) are copied unchanged. Works on one observation or a batch."""
    out = {k: np.array(v, copy=True) for k, v in obs.items() if k not in obs_rms}
    for key, rms in obs_rms.items():
        x = np.asarray(obs[key])
        if key in set_keys:  # the real rows only (most rows are padding): the same values, zeros elsewhere
            real = np.asarray(obs[set_keys[key]]) > 0.5
            z = np.zeros(x.shape, np.float32)
            rows = (x[real].astype(np.float64) - rms.mean) / np.sqrt(rms.var + epsilon)
            z[real] = np.clip(rows, -clip_obs, clip_obs)
            out[key] = z
        else:
            z = (x.astype(np.float64) - rms.mean) / np.sqrt(rms.var + epsilon)
            out[key] = np.clip(z, -clip_obs, clip_obs).astype(np.float32)
    return out


class ObservationNormalizer:
    """The frozen observation normalisation of a trained policy, from :meth:`MaskedVecNormalize.stats_dict`."""

    def __init__(self, stats: dict[str, Any], observation_space: spaces.Dict, source: str = "statistics"):
        if stats.get("format") != STATS_FORMAT:
            raise ValueError(f"{source}: not a MaskedVecNormalize statistics file (format={stats.get('format')!r})")
        _, self.set_keys, _ = split_keys(observation_space)
        self.norm_obs = bool(stats["norm_obs"])
        self.clip_obs = float(stats["clip_obs"])
        self.epsilon = float(stats["epsilon"])
        self.obs_rms = {}
        for key, r in stats["obs_rms"].items():
            rms = RunningMeanStd(shape=np.shape(r["mean"]))
            rms.mean, rms.var, rms.count = np.asarray(r["mean"]), np.asarray(r["var"]), float(r["count"])
            if key not in observation_space.spaces:
                raise ValueError(f"{source}: statistics for {key!r}, which the env's observation lacks")
            space_shape = observation_space[key].shape
            expected = space_shape[-1:] if key in self.set_keys else space_shape
            if rms.mean.shape != tuple(expected):
                raise ValueError(f"{source}: statistics for {key!r} of shape {rms.mean.shape} do not fit the env's "
                                 f"observation space {observation_space} (different forecast_covariance setting?)")
            self.obs_rms[key] = rms

    def __call__(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not self.norm_obs:
            return {k: np.array(v, copy=True) for k, v in obs.items()}
        return normalize_observation(obs, self.obs_rms, self.set_keys, self.clip_obs, self.epsilon)


class MaskedVecNormalize(VecNormalize):
    """``VecNormalize`` that pools set statistics over real rows and leaves masks alone.

    :param venv: the vectorised SharedSpace-v0 (Dict observations).
    :param training: update the statistics (set False for evaluation).
    """

    def __init__(
        self,
        venv: VecEnv,
        training: bool = True,
        norm_obs: bool = True,
        norm_reward: bool = True,
        clip_obs: float = 10.0,
        clip_reward: float = 10.0,
        gamma: float = 0.99,
        epsilon: float = 1e-8,
    ):
        # The parent builds reward statistics only; observation statistics are ours.
        super().__init__(venv, training=training, norm_obs=False, norm_reward=norm_reward, clip_obs=clip_obs,
                         clip_reward=clip_reward, gamma=gamma, epsilon=epsilon)
        self.norm_obs = norm_obs
        self.vector_keys, self.set_keys, self.mask_keys = split_keys(self.observation_space)
        self.norm_obs_keys = self.vector_keys + list(self.set_keys)
        obs_spaces = self.observation_space.spaces
        self.obs_rms = {k: RunningMeanStd(shape=obs_spaces[k].shape) for k in self.vector_keys}
        self.obs_rms.update({k: RunningMeanStd(shape=(obs_spaces[k].shape[-1],)) for k in self.set_keys})

    # statistics -----------------------------------------------------------------------------
    def update_obs_stats(self, obs: dict[str, np.ndarray]) -> None:
        """Update the statistics with a batch of observations (leading axis: envs)."""
        for key in self.vector_keys:
            self.obs_rms[key].update(np.asarray(obs[key], dtype=np.float64))
        for key, mask_key in self.set_keys.items():
            rows = np.asarray(obs[key])[np.asarray(obs[mask_key]) > 0.5]  # (n_real, F)
            if len(rows):
                self.obs_rms[key].update(rows.astype(np.float64))

    def normalize_obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Normalised copy of ``obs`` (does not update the statistics). Works batched or not."""
        if not self.norm_obs:
            return {k: np.array(v, copy=True) for k, v in obs.items()}
        return normalize_observation(obs, self.obs_rms, self.set_keys, self.clip_obs, self.epsilon)

    def unnormalize_obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {k: np.array(v, copy=True) for k, v in obs.items()}
        if not self.norm_obs:
            return out
        for key in self.norm_obs_keys:
            rms = self.obs_rms[key]
            x = np.asarray(obs[key]) * np.sqrt(rms.var + self.epsilon) + rms.mean
            if key in self.set_keys:
                x = x * (np.asarray(obs[self.set_keys[key]]) > 0.5)[..., None]
            out[key] = x.astype(np.float32)
        return out

    # VecEnv interface -------------------------------------------------------------------------
    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        self.old_obs = obs
        self.old_reward = rewards
        if self.training and self.norm_obs:
            self.update_obs_stats(obs)
        obs = self.normalize_obs(obs)
        if self.training:
            self._update_reward(rewards)
        rewards = self.normalize_reward(rewards)
        ended = [i for i in np.flatnonzero(dones) if "terminal_observation" in infos[i]]
        if ended:  # the final observations of the ended episodes, normalised as one batch
            final = {k: np.stack([infos[i]["terminal_observation"][k] for i in ended]) for k in obs}
            final = self.normalize_obs(final)
            for j, i in enumerate(ended):
                infos[i]["terminal_observation"] = {k: v[j] for k, v in final.items()}
        self.returns[dones] = 0
        return obs, rewards, dones, infos

    def reset(self) -> dict[str, np.ndarray]:
        obs = self.venv.reset()
        self.old_obs = obs
        self.returns = np.zeros(self.num_envs)
        if self.training and self.norm_obs:
            self.update_obs_stats(obs)
        return self.normalize_obs(obs)

    # JSON persistence -----------------------------------------------------------------------
    def stats_dict(self) -> dict[str, Any]:
        """All statistics and settings as plain JSON-able Python objects."""
        def rms(r: RunningMeanStd) -> dict[str, Any]:
            return {"mean": r.mean.tolist(), "var": r.var.tolist(), "count": float(r.count)}

        return {
            "format": STATS_FORMAT,
            "norm_obs": self.norm_obs, "norm_reward": self.norm_reward,
            "clip_obs": self.clip_obs, "clip_reward": self.clip_reward,
            "gamma": self.gamma, "epsilon": self.epsilon,
            "obs_rms": {k: rms(v) for k, v in self.obs_rms.items()},
            "ret_rms": rms(self.ret_rms),
        }

    def load_stats_dict(self, stats: dict[str, Any], source: str = "statistics") -> None:
        """Restore what :meth:`stats_dict` wrote; raises naming ``source`` on a shape mismatch."""
        if stats.get("format") != STATS_FORMAT:
            raise ValueError(f"{source}: not a MaskedVecNormalize statistics file (format={stats.get('format')!r})")
        if set(stats["obs_rms"]) != set(self.obs_rms):
            raise ValueError(
                f"{source}: statistics for keys {sorted(stats['obs_rms'])}, env has {sorted(self.obs_rms)}")
        for key, r in stats["obs_rms"].items():
            mean = np.asarray(r["mean"], dtype=np.float64)
            if mean.shape != self.obs_rms[key].mean.shape:
                raise ValueError(
                    f"{source}: {key!r} statistics have shape {mean.shape}, the env's observation needs "
                    f"{self.obs_rms[key].mean.shape} (different forecast_covariance setting?)"
                )
            self.obs_rms[key].mean = mean
            self.obs_rms[key].var = np.asarray(r["var"], dtype=np.float64)
            self.obs_rms[key].count = float(r["count"])
        self.ret_rms.mean = np.asarray(stats["ret_rms"]["mean"], dtype=np.float64)
        self.ret_rms.var = np.asarray(stats["ret_rms"]["var"], dtype=np.float64)
        self.ret_rms.count = float(stats["ret_rms"]["count"])
        for name in ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon"):
            setattr(self, name, stats[name])

    def stats_json(self) -> str:
        return json.dumps(self.stats_dict())
