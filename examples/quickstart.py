"""Quickstart: make SharedSpace-v0, drive one scenario with a random and a scripted policy, read `info`.

    SHAREDSPACE_DATA=/dir/with/hbs.csv python examples/quickstart.py [--scenario 260] [--forecaster constant_velocity]

The env replays real HBS pedestrians; the ego replaces a recorded car and must reach where that car
left the plaza. Observations are a Dict (see ``sharedspace_env.observation``); every step's `info`
says how the episode is going.
"""

from __future__ import annotations

import argparse

import numpy as np


def scripted_policy(obs: dict) -> np.ndarray:
    """Steer at the goal at 3 m/s; stop for a pedestrian within 5 m or a vehicle within 8 m ahead."""
    speed, _cos, _sin, goal_x, goal_y, _dist, _time_left = obs["ego"]
    steer = np.clip(np.arctan2(goal_y, goal_x) / (np.pi / 4), -1.0, 1.0)

    def blocked(kind: str, distance: float) -> bool:
        rows = obs[kind][obs[kind + "_mask"] > 0]  # rows: rel x, rel y (ego frame), rel vx, rel vy, forecasts...
        ahead = (rows[:, 0] > 0) & (np.abs(rows[:, 1]) < 2.5) & (np.hypot(rows[:, 0], rows[:, 1]) < distance)
        return bool(ahead.any())

    target = 0.0 if blocked("pedestrians", 5.0) or blocked("vehicles", 8.0) else 3.0
    return np.array([np.clip((target - speed) / 3.0, -1.0, 1.0), steer], dtype=np.float32)


def run(env, policy, scenario_id: int, seed: int) -> dict:
    obs, info = env.reset(seed=seed, options={"scenario_id": scenario_id})
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        done = terminated or truncated
    return {
        "return": round(total, 2),
        **{k: info[k] for k in ("scenario_id", "step", "is_success", "collision", "timeout", "distance_travelled")},
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", type=int, default=260, help="HBS scenario id (test split: 248-310)")
    parser.add_argument(
        "--forecaster", default="constant_velocity", help="none | constant_velocity | ground_truth | pcg"
    )
    args = parser.parse_args(argv)

    import gymnasium as gym
    import torch

    import sharedspace_env  # noqa: F401  (registers SharedSpace-v0)

    torch.set_num_threads(1)
    env = gym.make("SharedSpace-v0", config={"forecaster": args.forecaster, "split": "test"})
    print("observation space:", {k: v.shape for k, v in env.observation_space.spaces.items()})
    print("action space:", env.action_space, "(acceleration, steering), both in [-1, 1]")

    obs, info = env.reset(seed=0, options={"scenario_id": args.scenario})
    print("info after reset:", {k: v for k, v in info.items() if k != "rewards"})

    env.action_space.seed(0)
    print("random policy:  ", run(env, lambda obs: env.action_space.sample(), args.scenario, seed=0))
    print("scripted policy:", run(env, scripted_policy, args.scenario, seed=0))
    env.close()


if __name__ == "__main__":
    main()
