"""``sharedspace demo``: the whole system on one HBS test scenario.

Loads HBS (downloading it on first use; offline: ``SHAREDSPACE_DATA=/dir/with/hbs.csv``), drives a
test scenario with the bundled PPO policy fed by the bundled PCG forecasts, prints the episode's
metrics beside the recorded human driver's on the same scenario, and writes a GIF or MP4 showing
the pedestrians, their forecasts, the ego and the recorded human path (white), with a status line.

    sharedspace demo                                   # scenario 271, bundled policy, PCG forecasts
    sharedspace demo --scenario 260 --out demo.mp4     # MP4 needs the video extra
    sharedspace demo --policy human                    # the recorded driver
    sharedspace demo --policy runs/my_run --forecaster constant_velocity

A trained policy runs on the env it was trained on (``agents.evaluate`` explains how); headless
machines render with ``SDL_VIDEODRIVER=offscreen`` (the default here; ``dummy`` renders black frames,
which the demo refuses).
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any, Sequence

from agents.errors import command

DEFAULT_SCENARIO = 271
DEFAULT_POLICY = "ppo_paper_pcg"  # trained with PCG forecasts (agents/policies/ppo_paper_pcg/MODEL_CARD.md)
#: the forecaster drawn in the human driver's video (the replay itself needs none)
HUMAN_VIDEO_FORECASTER = "pcg"
HOLD_LAST_S = 1.5  # the outcome frame stays this long at the end of the video


def build_parser() -> argparse.ArgumentParser:
    from agents.datasets import add_data_arguments
    from agents.errors import ArgumentParser
    from agents.evaluate import add_policy_arguments

    p = ArgumentParser(
        prog="sharedspace demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--scenario",
        type=int,
        default=DEFAULT_SCENARIO,
        help=f"HBS test scenario id (248-310; default {DEFAULT_SCENARIO})",
    )
    p.add_argument(
        "--policy",
        default=DEFAULT_POLICY,
        help=f"a bundled policy name (default {DEFAULT_POLICY}), a trained "
        "policy directory, an SB3 model .zip, or 'human'",
    )
    p.add_argument(
        "--forecaster",
        default=None,
        help="pcg | pcg_cached | constant_velocity | ground_truth | none "
        "(default: the policy's, pcg for a policy trained with pcg_cached; pcg for human)",
    )
    p.add_argument(
        "--out", default="sharedspace_demo.gif", help="video path, .gif or .mp4 (default sharedspace_demo.gif)"
    )
    p.add_argument("--fps", type=int, default=10, help="video frames per second (10 = real time)")
    p.add_argument("--size", default="640x480", help="video size WIDTHxHEIGHT in pixels")
    add_data_arguments(p)
    add_policy_arguments(p)
    return p


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; anything else is a :class:`agents.errors.UserError`."""
    from agents.errors import UserError

    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match or min(int(match[1]), int(match[2])) < 16:
        raise UserError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, each at least 16, e.g. 640x480")
    return int(match[1]), int(match[2])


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
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def outcome_line(driver: str, episode) -> str:
    """The line drawn on the last frames: who drove and how the episode ended."""
    r = episode.record
    if r.success:
        return f"{driver}: success, {r.nav_time:.1f} s, {r.path_length:.1f} m"
    return f"{driver}: {episode.outcome.replace('_', ' ')} after {r.steps} steps"


@command
def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo; bad input raises :class:`agents.errors.UserError` (one line at the command line)."""
    args = build_parser().parse_args(argv)
    import os

    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # headless rendering; 'dummy' gives black frames
    import torch

    from agents.datasets import data_env_config
    from agents.evaluate import (
        HumanPolicy,
        TrainedPolicy,
        check_forecaster,
        check_scenarios,
        evaluation_header,
        evaluation_setup,
        load_policy,
        make_setup_env,
        run_episode,
        split_scenario_ids,
    )
    from agents.machine import resolve_device
    from agents.video import annotate, check_frames, require_writer, write_video
    from sharedspace_env.rendering import FrameRecorder

    torch.set_num_threads(1)
    # every check that needs no episode comes first: a mistake costs nothing
    width, height = parse_size(args.size)
    require_writer(args.out)
    device = resolve_device(args.device)
    forecaster = check_forecaster(args.forecaster) if args.forecaster is not None else None
    data = data_env_config(args)
    view: dict[str, Any] = {"screen_width": width, "screen_height": height, "render_reference_path": True}

    policy = load_policy(
        args.policy, normalization=args.normalization, no_normalization=args.no_normalization, device=device
    )
    if isinstance(policy, HumanPolicy) and forecaster is None:
        forecaster = HUMAN_VIDEO_FORECASTER
    setup = evaluation_setup(policy, "test", env_config=data, forecaster=forecaster)
    setup.env_config.update(view)

    # 1. the chosen driver, recorded
    env = make_setup_env(setup, render=True)
    if isinstance(policy, TrainedPolicy):
        policy.check_observation_space(env.observation_space)
    check_scenarios([args.scenario], split_scenario_ids(env, "test"), "test", option="--scenario")
    print(evaluation_header(policy, setup, env, 1, "test", device), flush=True)
    recorder = FrameRecorder(env)  # sub-step frames arrive through highway-env's video hook

    checked: list[bool] = []

    def refuse_blank_frames(_env, _info) -> None:  # after the first step, before the rest of the episode
        if not checked:
            check_frames(recorder.frames)
            checked.append(True)

    episode = run_episode(env, policy, args.scenario, frames=recorder.frames, on_step=refuse_blank_frames)
    check_frames(recorder.frames)
    car_id = env.unwrapped.scenario.agent_id
    env.close()
    name = "human (replay)" if isinstance(policy, HumanPolicy) else f"{policy.name} ({setup.forecaster} forecasts)"
    frames = [annotate(f, name) for f in recorder.frames[:-1]]
    frames.append(annotate(recorder.frames[-1], outcome_line(name, episode)))
    written = write_video(frames, args.out, fps=args.fps, hold_last=HOLD_LAST_S)

    # 2. the recorded human driver on the same scenario, under the published replay rules
    human_setup = evaluation_setup(HumanPolicy(), "test", env_config=data)
    human_env = make_setup_env(human_setup)
    human = run_episode(human_env, HumanPolicy(), args.scenario)
    human_env.close()

    print(f"HBS scenario {args.scenario}: the ego replaces recorded car {car_id}")
    print(format_comparison([_row(name, episode), _row("recorded human driver", human)]))
    print(f"video: {args.out} ({written} frames written, {args.fps} fps; white line = the recorded human path)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
