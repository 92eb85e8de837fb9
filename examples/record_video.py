"""Record a video of SharedSpace-v0 with gymnasium's RecordVideo wrapper.

    SHAREDSPACE_DATA=/dir/with/hbs.csv SDL_VIDEODRIVER=offscreen python examples/record_video.py --out videos/

Needs the `video` extra (`pip install -e ".[video]"`: moviepy for RecordVideo). The env only renders
the intermediate frames (10 Hz kinematics between the 2 Hz decisions) while RecordVideo records
(``env.unwrapped.set_record_video_wrapper(env)``, as in highway-env).
"""

from __future__ import annotations

import argparse

import numpy as np


def goal_seeking(obs: dict) -> np.ndarray:
    """Steer at the goal at 3 m/s (bicycle ego: action[0] accelerates, action[1] steers)."""
    speed, _cos, _sin, goal_x, goal_y, _dist, _time_left = obs["ego"]
    steer = np.clip(np.arctan2(goal_y, goal_x) / (np.pi / 4), -1.0, 1.0)
    return np.array([np.clip((3.0 - speed) / 3.0, -1.0, 1.0), steer], dtype=np.float32)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="videos", help="folder for the MP4 files")
    parser.add_argument("--scenario", type=int, default=260, help="HBS scenario id")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--max-steps", type=int, default=None, help="cut episodes after this many steps")
    parser.add_argument("--forecaster", default="constant_velocity")
    args = parser.parse_args(argv)

    import gymnasium as gym
    from gymnasium.wrappers import RecordVideo

    import sharedspace_env  # noqa: F401

    env = gym.make("SharedSpace-v0", render_mode="rgb_array", config={"forecaster": args.forecaster, "split": "test"})
    if args.max_steps:
        env = gym.wrappers.TimeLimit(env, max_episode_steps=args.max_steps)
    env = RecordVideo(
        env, video_folder=args.out, name_prefix=f"sharedspace-{args.scenario}", episode_trigger=lambda _: True
    )
    # highway-env's convention: tell the env about the wrapper so that it also hands over the frames
    # between decisions (10 Hz instead of 2 Hz video); they are only rendered while recording
    env.unwrapped.set_record_video_wrapper(env)
    env.frames_per_sec = env.unwrapped.config["simulation_frequency"]  # real time
    for episode in range(args.episodes):
        obs, info = env.reset(seed=episode, options={"scenario_id": args.scenario})
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(goal_seeking(obs))
            done = terminated or truncated
        print(f"episode {episode}: {info['step']} steps, success={info['is_success']}, collision={info['collision']}")
    env.close()
    print("videos in", args.out)


if __name__ == "__main__":
    main()
