"""The human-driver reference: replay each recorded car and score it with the benchmark's metrics.

Published rules: the ego is a 1 m circle, pedestrians 0.3 m circles, other vehicles are ignored,
and for the human replay an overlap with a pedestrian counts as an intrusion, not a collision
(:data:`sharedspace_env.env.HUMAN_REPLAY_CONFIG`). On the 58 HBS test scenarios this gives the
published table exactly (success 1.00, nav time 16.10 ± 5.57 s, path length 45.83 ± 6.59 m,
intrusion ratio 2.54 ± 3.93 %, min distance in intrusions 0.62 ± 0.29 m, speed there
2.07 ± 1.66 m/s); ``python -m sharedspace_env human`` prints it.
"""

from __future__ import annotations

import numpy as np

from .metrics import EpisodeRecord, summarize


class HumanDriver:
    """A policy with SB3's ``predict`` signature for an env in ``Replay`` action mode (actions are ignored)."""

    def __init__(self, env) -> None:
        base = env.unwrapped
        if base.config["action"]["type"] != "Replay":
            raise ValueError(
                "HumanDriver needs the env configured with action type 'Replay' "
                "(use config=sharedspace_env.env.HUMAN_REPLAY_CONFIG)"
            )
        self.action = np.zeros(base.action_space.shape, dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        return self.action.copy(), state


def run_episode(env, policy, scenario_id: int, seed: int = 0) -> EpisodeRecord:
    """Run one scenario to its end with ``policy.predict`` and return its record."""
    from .episodes import run_episode as run

    infos, _ = run(env, lambda obs: policy.predict(obs, deterministic=True)[0], scenario_id, seed=seed)
    return EpisodeRecord.from_infos(infos, env.unwrapped.data_dt)


def evaluate_human_driver(split: str = "test", recording=None, progress: bool = False, extra_config: dict | None = None,
                          *, dataset=None):
    """Replay every scenario of ``split``; returns ``(summary dict, list of EpisodeRecord)``.

    ``dataset`` (or its alias ``recording``): any ``config["dataset"]`` value (default HBS)."""
    import gymnasium as gym

    from . import register
    from .env import HUMAN_REPLAY_CONFIG

    if dataset is not None and recording is not None:
        raise ValueError("give dataset or its alias recording, not both")
    register()
    data = dataset if dataset is not None else recording
    config = {**HUMAN_REPLAY_CONFIG, "dataset": "hbs" if data is None else data, "split": split, **(extra_config or {})}
    env = gym.make("SharedSpace-v0", config=config)
    try:
        ids = env.unwrapped.scenarios.split_ids(split)
        policy = HumanDriver(env)
        iterator = ids
        if progress:
            from tqdm import tqdm

            iterator = tqdm(ids, desc=f"human driver ({split})", unit="scenario")
        records = [run_episode(env, policy, sid) for sid in iterator]
    finally:
        env.close()
    return summarize(records), records
