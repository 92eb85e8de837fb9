"""Why a trained policy's test episodes time out or leave the plaza: its closest approach to the goal.

Reruns every timeout / out-of-bounds episode of a result CSV (paper protocol, start frame 5) with the
policy and prints the smallest distance to the goal centre at a decision step, when it happened and
the speed then. Passing 2-4 m from the goal at full speed is a near miss: the goal radius is 2 m.

    python -m studies.driving.goal_misses runs/ppo2rs_pcg_cached_s2 \\
        results/agents/ppo2rs_pcg_cached_s2_eval-pcg_test.csv \\
        --forecaster pcg
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.errors import ArgumentParser, command


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m studies.driving.goal_misses",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("run", help="a training run directory (agents.train --run-dir)")
    parser.add_argument("results_csv", help="the per-episode CSV agents.evaluate wrote for that run")
    parser.add_argument(
        "--forecaster",
        default=None,
        help="the test forecaster (default: the one the run is tested with, pcg for a run trained with pcg_cached)",
    )
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from agents.analysis.episodes import read_outcomes
    from agents.evaluate import evaluation_setup, load_policy, make_setup_env, run_episode

    failed = [
        sid
        for (sid, offset), outcome in read_outcomes(args.results_csv).items()
        if outcome in ("timeout", "out_of_bounds") and not offset
    ]
    policy = load_policy(args.run)
    env = make_setup_env(evaluation_setup(policy, "test", forecaster=args.forecaster))
    print("scenario | outcome | closest to goal m | at step | speed m/s | steps")
    for sid in failed:
        distance, speed = [], []

        def record(env, info, distance=distance, speed=speed):  # after every step: metres to the goal centre, m/s
            distance.append(info["distance_to_goal"])
            speed.append(info["speed"])

        episode = run_episode(env, policy, sid, on_step=record)
        k = int(np.argmin(distance))
        print(f"{sid} | {episode.outcome} | {distance[k]:.2f} | {k + 1} | {speed[k]:.2f} | {len(distance)}")


if __name__ == "__main__":
    main()
