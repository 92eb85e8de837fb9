"""PPO for many envs stepped together: stable-baselines3's PPO with one change to rollout collection.

SB3's rollout bootstraps every episode cut by the time limit with the value of its final observation
(``reward += gamma * V(final observation)``), one value-network call per ended episode. With 256
envs stepped together a few episodes time out at every step, and those single-observation calls
cost more than the batched policy call of all 256 envs. :class:`SharedSpacePPO` collects the same
rollout with the final observations of all timed-out episodes of a step valued in one call. Its
models save and load like SB3's ``PPO`` (``PPO.load`` reads them).
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.utils import obs_as_tensor


def timeout_indices(dones: np.ndarray, infos: list[dict]) -> list[int]:
    """The envs whose episode ended at this step by the time limit and carry their final observation."""
    return [int(i) for i in np.flatnonzero(dones)
            if infos[i].get("TimeLimit.truncated", False) and infos[i].get("terminal_observation") is not None]


def stack_observations(observations: list) -> dict[str, np.ndarray] | np.ndarray:
    """Single observations (dicts of arrays, or arrays) as one batch."""
    if isinstance(observations[0], dict):
        return {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    return np.stack(observations)


class SharedSpacePPO(PPO):
    """``stable_baselines3.PPO`` whose rollout values the final observations of timed-out episodes in
    one batched call per step (see the module docstring), and whose update may use more torch threads
    than the rest of the run (``update_threads``; the rollout stays on one); everything else is SB3's."""

    #: torch threads during :meth:`train` (the gradient epochs); the process's setting is restored after
    update_threads: int = 1

    def train(self) -> None:
        # Adam's multi-tensor implementation: on the CPU the same kernels per tensor (the same values),
        # with a third less Python overhead per step of the ~40 parameter tensors
        if isinstance(self.policy.optimizer, th.optim.Adam):
            for group in self.policy.optimizer.param_groups:
                if group.get("foreach") is None and not group.get("fused"):
                    group["foreach"] = True
        threads = th.get_num_threads()
        if self.update_threads != threads:
            th.set_num_threads(self.update_threads)
        try:
            super().train()
        finally:
            if th.get_num_threads() != threads:
                th.set_num_threads(threads)

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """Fill ``rollout_buffer`` with ``n_rollout_steps`` steps of every env (SB3's contract: the
        callback sees every step and may stop the rollout; returns False when it did)."""
        if self._last_obs is None:
            raise RuntimeError("collect_rollouts needs the envs reset first (PPO.learn does it)")
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        if self.use_sde:
            self.policy.reset_noise(env.num_envs)
        callback.on_rollout_start()
        box = isinstance(self.action_space, spaces.Box)
        for step in range(n_rollout_steps):
            if self.use_sde and self.sde_sample_freq > 0 and step % self.sde_sample_freq == 0:
                self.policy.reset_noise(env.num_envs)
            with th.inference_mode():  # no_grad's values, with less per-op bookkeeping (~10% off the forward)
                actions, values, log_probs = self.policy(obs_as_tensor(self._last_obs, self.device))
            actions = actions.cpu().numpy()
            env_actions = actions
            if box:  # a Gaussian policy's samples leave the action box: the env gets them clipped
                env_actions = (self.policy.unscale_action(actions) if self.policy.squash_output
                               else np.clip(actions, self.action_space.low, self.action_space.high))
            new_obs, rewards, dones, infos = env.step(env_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)
            cut = timeout_indices(dones, infos)
            if cut:  # a timed-out episode continues in expectation: bootstrap its last reward
                final = stack_observations([infos[i]["terminal_observation"] for i in cut])
                with th.inference_mode():
                    final_values = self.policy.predict_values(obs_as_tensor(final, self.device))
                rewards[cut] += self.gamma * final_values.cpu().numpy().reshape(-1)
            rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs)
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with th.inference_mode():
            last_values = self.policy.predict_values(obs_as_tensor(new_obs, self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=last_values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True
