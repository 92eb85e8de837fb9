"""Run one SharedSpace-v0 scenario and write a video (MP4 or GIF) and a PNG of one frame.

    SHAREDSPACE_DATA=/dir/with/hbs.csv SDL_VIDEODRIVER=offscreen \
        python examples/run_scenario.py --scenario 260 --policy human --out results/env/scenario_260.mp4

Policies: ``human`` replays the recorded car (paper rules), ``goal`` is a simple hand-written
goal-seeking driver that slows down near pedestrians (not a trained agent), ``random`` samples actions.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def goal_seeking(obs: dict) -> np.ndarray:
    """Steer towards the goal; target 3 m/s, 1 m/s when a pedestrian is within 4 m ahead."""
    speed, _, _, gx, gy, _, _ = obs["ego"]
    steer = float(np.clip(np.arctan2(gy, gx) / (np.pi / 4), -1, 1))
    peds = obs["pedestrians"][obs["pedestrians_mask"] > 0]
    close_ahead = ((peds[:, 0] > 0) & (np.hypot(peds[:, 0], peds[:, 1]) < 4.0)).any() if len(peds) else False
    target = 1.0 if close_ahead else 3.0
    return np.array([np.clip((target - speed) / 3.0, -1, 1), steer], dtype=np.float32)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--scenario", type=int, default=260, help="scenario id (HBS: 0-310 minus exclusions; test = 248-310)"
    )
    parser.add_argument("--policy", choices=("human", "goal", "random"), default="human")
    parser.add_argument(
        "--forecaster",
        default=None,
        help="none | constant_velocity | ground_truth | pcg | pcg_cached (default: the env's, pcg)",
    )
    parser.add_argument("--out", default="results/env/scenario.mp4", help="video path (.mp4 or .gif)")
    parser.add_argument("--frame", default=None, help="also save the frame at --frame-step as this PNG")
    parser.add_argument("--frame-step", type=int, default=10)
    parser.add_argument("--width", type=int, default=800)
    parser.add_argument("--height", type=int, default=600)
    args = parser.parse_args(argv)

    import gymnasium as gym
    import imageio.v2 as imageio
    import torch

    import sharedspace_env  # noqa: F401
    from sharedspace_env.env import HUMAN_REPLAY_CONFIG
    from sharedspace_env.rendering import FrameRecorder

    torch.set_num_threads(1)
    config = {"screen_width": args.width, "screen_height": args.height}
    if args.policy == "human":
        config = {**config, **HUMAN_REPLAY_CONFIG}
        config.pop("forecaster")  # the human replay needs none, but the video shows them
    if args.forecaster is not None:
        config["forecaster"] = args.forecaster
    env = gym.make("SharedSpace-v0", config=config, render_mode="rgb_array")
    recorder = FrameRecorder(env)
    obs, info = env.reset(seed=0, options={"scenario_id": args.scenario})
    recorder.capture()
    rng = np.random.default_rng(0)
    total, step, done = 0.0, 0, False
    while not done:
        if args.policy == "goal":
            action = goal_seeking(obs)
        elif args.policy == "random":
            action = rng.uniform(-1, 1, 2).astype(np.float32)
        else:
            action = np.zeros(2, dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        recorder.capture()
        total += reward
        step += 1
        done = terminated or truncated
        if args.frame and step == args.frame_step:
            Path(args.frame).parent.mkdir(parents=True, exist_ok=True)
            imageio.imwrite(args.frame, recorder.frames[-1])
    outcome = [k for k in ("is_success", "collision", "vehicle_collision", "out_of_bounds", "timeout") if info[k]]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    recorder.save(args.out, fps=10)
    print(
        f"scenario {info['scenario_id']} (car {info['agent_id']}, split {info['split']}), policy {args.policy}: "
        f"{step} steps, outcome {outcome}, return {total:.2f}, {len(recorder.frames)} frames -> {args.out}"
    )
    if args.frame:
        print(f"frame at step {min(step, args.frame_step)} -> {args.frame}")
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
