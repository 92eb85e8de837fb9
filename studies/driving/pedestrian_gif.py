"""The README's picture of the pedestrian models: one HBS test scenario driven twice, side by side,
among replayed pedestrians (left) and among pedestrians of another model (right).

    python -m studies.driving.pedestrian_gif                                  # docs/img/pedestrians.gif
    python -m studies.driving.pedestrian_gif --policy ppo_paper_cv --scenario 271 --model yield --out x.gif

The default driver is the stopped car (``--policy stopped``, the paper's rules), which the replayed
pedestrians walk through; overlaps are drawn and counted as intrusions here (``pedestrian_overlap``
``"intrusion"``) so that both episodes run to their end, and no forecasts are drawn.
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.errors import command

DEFAULT_SCENARIO = 303
DEFAULT_OUT = "docs/img/pedestrians.gif"


def episode_frames(policy_name: str, scenario: int, model: str, size: tuple[int, int], seconds: float,
                   zoom: float = 4.0):
    """Frames (every simulation tick) of ``policy_name`` on test ``scenario`` among ``model`` pedestrians."""
    from agents.evaluate import evaluation_setup, load_policy, make_setup_env, run_episode
    from agents.video import annotate, check_frames
    from sharedspace_env.rendering import FrameRecorder

    policy = load_policy(policy_name)
    config = {"pedestrians": model, "pedestrian_overlap": "intrusion", "forecaster": "none", "screen_width": size[0],
              "screen_height": size[1], "render_legend": False, "render_sensor_range": False, "render_zoom": zoom}
    setup = evaluation_setup(policy, "test", env_config=config)
    env = make_setup_env(setup, render=True)
    recorder = FrameRecorder(env)
    episode = run_episode(env, policy, scenario, frames=recorder.frames)
    env.close()
    frames = recorder.frames[: int(seconds * 10) + 1]
    check_frames(frames)
    dev = episode.record
    label = f"{model}: max deviation {dev.max_deviation:.1f} m" if model != "replay" else "replay (the recording)"
    return [annotate(f, label) for f in frames]


@command
def main(argv=None) -> str:
    import os

    from agents.errors import ArgumentParser
    from agents.video import write_video

    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    p = ArgumentParser(prog="python -m studies.driving.pedestrian_gif", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="stopped", help="the driver (default stopped: stands at its start)")
    p.add_argument("--scenario", type=int, default=DEFAULT_SCENARIO,
                   help=f"HBS test scenario (default {DEFAULT_SCENARIO})")
    p.add_argument("--model", default="social_force", help="the right-hand pedestrian model (default social_force)")
    p.add_argument("--seconds", type=float, default=12.0, help="length of the video (default 12 s)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (10 = real time)")
    p.add_argument("--zoom", type=float, default=4.0, help="render_zoom: how much closer than the whole plaza")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"GIF path (default {DEFAULT_OUT})")
    args = p.parse_args(argv)
    size = (400, 300)
    left = episode_frames(args.policy, args.scenario, "replay", size, args.seconds, args.zoom)
    right = episode_frames(args.policy, args.scenario, args.model, size, args.seconds, args.zoom)
    n = max(len(left), len(right))
    pad = lambda frames: frames + [frames[-1]] * (n - len(frames))  # noqa: E731 - the shorter one holds its end
    gap = np.full((size[1], 4, 3), 255, np.uint8)
    frames = [np.concatenate([a, gap, b], axis=1) for a, b in zip(pad(left), pad(right), strict=True)]
    written = write_video(frames, args.out, fps=args.fps)
    print(f"{args.out}: {written} frames, scenario {args.scenario}, {args.policy}: replay | {args.model}")
    return args.out


if __name__ == "__main__":
    main()
