"""``sharedspace demo``: the whole system on one HBS test scenario.

Loads HBS (downloading it on first use; offline: ``SHAREDSPACE_DATA=/dir/with/hbs.csv``), drives a
test scenario with the bundled PPO policy fed by the bundled PCG forecasts, prints the episode's
metrics beside the recorded human driver's on the same scenario, and writes a GIF or MP4 showing
the pedestrians, their forecasts, the ego and the recorded human path (white).

    sharedspace demo                                   # scenario 271, bundled policy, PCG forecasts
    sharedspace demo --scenario 260 --out demo.mp4
    sharedspace demo --policy human                    # the recorded driver
    sharedspace demo --policy runs/my_run --forecaster constant_velocity
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Sequence

DEFAULT_SCENARIO = 271
DEFAULT_POLICY = "ppo_paper_pcg"  # trained with PCG forecasts (agents/policies/ppo_paper_pcg/MODEL_CARD.md)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sharedspace demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", type=int, default=DEFAULT_SCENARIO, help=f"HBS scenario id (test split: 248-310; default {DEFAULT_SCENARIO})")
    p.add_argument("--policy", default=DEFAULT_POLICY, help=f"a bundled policy name (default {DEFAULT_POLICY}), a trained policy directory, or 'human'")
    p.add_argument("--forecaster", default="pcg", help="pcg (bundled PV-CollisionGrid, default) | pcg_cached | constant_velocity | ground_truth | none")
    p.add_argument("--out", default="sharedspace_demo.gif", help="video path, .gif or .mp4 (default sharedspace_demo.gif)")
    p.add_argument("--fps", type=int, default=10, help="video frames per second (10 = real time)")
    p.add_argument("--data", help="HBS file or directory holding hbs.csv (else SHAREDSPACE_DATA, the cache, or a download)")
    p.add_argument("--size", default="640x480", help="video size WIDTHxHEIGHT in pixels")
    return p


def _row(name: str, ep) -> list[str]:
    r = ep.record
    return [
        name,
        ep.outcome,
        f"{r.steps}",
        f"{r.nav_time:.1f}" if r.success else "-",
        f"{r.path_length:.1f}" if r.success else "-",
        f"{r.intrusion_ratio:.1f}",
        f"{float(r.intrusion_distances.min()):.2f}" if len(r.intrusion_distances) else "-",
    ]


def format_comparison(rows: Sequence[Sequence[str]]) -> str:
    header = ["driver", "outcome", "steps", "nav time s", "path m", "intrusion %", "min dist in intrusion m"]
    table = [header, *rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # headless rendering; 'dummy' gives black frames
    import gymnasium as gym
    import torch

    import sharedspace_env
    from agents.config import TrainConfig, evaluation_env_config, resolve_env_config
    from agents.evaluate import HumanPolicy, human_env_config, load_policy, run_episode
    from predictor.data import DatasetNotFound, load_hbs
    from sharedspace_env.rendering import FrameRecorder

    torch.set_num_threads(1)
    sharedspace_env.register()
    try:
        recording = load_hbs(args.data)
    except DatasetNotFound as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    width, height = (int(v) for v in args.size.lower().split("x"))
    view: dict[str, Any] = {"screen_width": width, "screen_height": height, "render_reference_path": True}

    try:
        policy = load_policy(args.policy)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if isinstance(policy, HumanPolicy):
        config = {**human_env_config(), "forecaster": args.forecaster}
    else:
        train_cfg = getattr(policy, "config", None) or TrainConfig()
        config = resolve_env_config(train_cfg.rules, {**train_cfg.env_config, "forecaster": args.forecaster}, "test")
    config = evaluation_env_config({**config, **view, "recording": recording, "split": "test"})

    # 1. the chosen driver, recorded
    env = gym.make("sharedspace_env:SharedSpace-v0", config=config, render_mode="rgb_array")
    if args.scenario not in env.unwrapped.scenarios.split_ids("test"):
        print(f"note: scenario {args.scenario} is not in the test split", file=sys.stderr)
    recorder = FrameRecorder(env)  # sub-step frames arrive through highway-env's video hook
    episode = run_episode(env, policy, args.scenario, frames=recorder.frames)  # + the decision frames
    car_id = env.unwrapped.scenario.agent_id
    path = recorder.save(args.out, fps=args.fps)
    env.close()

    # 2. the recorded human driver on the same scenario, under the published replay rules
    human_env = gym.make("sharedspace_env:SharedSpace-v0", config={**human_env_config(), "recording": recording, "split": "test"})
    human = run_episode(human_env, HumanPolicy(), args.scenario)
    human_env.close()

    name = f"{policy.name} ({args.forecaster} forecasts)" if not isinstance(policy, HumanPolicy) else "human (replay)"
    print(f"HBS scenario {args.scenario}: the ego replaces recorded car {car_id}")
    print(format_comparison([_row(name, episode), _row("recorded human driver", human)]))
    print(f"video: {path} ({len(recorder.frames)} frames at {args.fps} fps; white line = the recorded human path)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
