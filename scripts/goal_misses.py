"""Why a trained policy's test episodes time out or leave the plaza: its closest approach to the goal.

Reruns every timeout / out-of-bounds episode of a result CSV (paper protocol, start frame 5) with the
policy and prints the smallest distance to the goal centre at a decision step, when it happened and
the speed then. Passing 2-4 m from the goal at full speed is a near miss: the goal radius is 2 m.

    python scripts/goal_misses.py runs/ppo2rs_pcg_cached_s2 results/agents/ppo2rs_pcg_cached_s2_eval-pcg_test.csv \\
        --forecaster pcg
"""

from __future__ import annotations

import argparse
import csv

import numpy as np


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a training run directory (agents.train --run-dir)")
    parser.add_argument("results_csv", help="the per-episode CSV agents.evaluate wrote for that run")
    parser.add_argument("--forecaster", default=None, help="the test forecaster (default: the run's)")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from agents.config import TrainConfig
    from agents.evaluate import load_policy, make_eval_env, run_episode

    with open(args.results_csv, newline="") as f:
        failed = [int(r["scenario_id"]) for r in csv.DictReader(f)
                  if r["outcome"] in ("timeout", "out_of_bounds") and not r["start_offset"]]
    config = TrainConfig.load(f"{args.run}/config.json")
    if args.forecaster:
        config = config.replace(env_config={**config.env_config, "forecaster": args.forecaster})
    env = make_eval_env(config.env_id, config.env_kwargs_config("test"))
    policy = load_policy(args.run)
    print("scenario | outcome | closest to goal m | at step | speed m/s | steps")
    for sid in failed:
        distance, speed = [], []

        def record(env, info):  # after every step: metres to the goal centre, m/s
            distance.append(info["distance_to_goal"])
            speed.append(info["speed"])

        episode = run_episode(env, policy, sid, on_step=record)
        k = int(np.argmin(distance))
        print(f"{sid} | {episode.outcome} | {distance[k]:.2f} | {k + 1} | {speed[k]:.2f} | {len(distance)}")


if __name__ == "__main__":
    main()
