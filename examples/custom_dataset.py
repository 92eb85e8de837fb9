"""Bring your own shared-space data: load a CSV in the sharedspace schema, get its prediction
windows and driving scenarios, and run the env on it.

    python examples/custom_dataset.py my_plaza.csv      # or without an argument: a synthetic plaza

Schema (header required, any column order): frame_id, agent_id, pos_x, pos_y (m), label
(ped / car / bike, or anything else with --label NAME=CLASS), timestamp (s, uniform grid);
optional vel_x, vel_y (m/s) and scene_id. See the README's "Your own data".
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("csv", nargs="?", help="your CSV (default: write and use a synthetic plaza)")
    parser.add_argument(
        "--label", action="append", default=[], metavar="NAME=CLASS", help="extra label, e.g. scooter=cyclist"
    )
    parser.add_argument("--steps", type=int, default=20, help="env steps to run")
    args = parser.parse_args(argv)

    import gymnasium as gym
    import numpy as np

    import sharedspace_env  # noqa: F401
    from predictor.data import build_windows, load_csv, split_windows
    from predictor.data.synthetic import random_plaza, write_csv

    path = args.csv
    if path is None:  # a stand-in for your file: a busy synthetic plaza with cars driving through
        path = str(Path(tempfile.mkdtemp()) / "plaza.csv")
        write_csv(random_plaza(num_frames=200, pedestrians=40, vehicles=4, seed=7), path)
    label_map = dict(item.split("=", 1) for item in args.label)

    # 1. the recording: errors name the file, line and column
    rec = load_csv(path, label_map=label_map)
    print(rec)

    # 2. prediction windows (6 + 6 frames) and the time-based split
    windows = build_windows(rec)
    splits = split_windows(windows, rec.num_frames)
    print(windows)
    print("split:", splits.describe())

    # 3. driving scenarios: one per recorded car, the ego replacing it
    env = gym.make(
        "SharedSpace-v0", config={"recording": rec, "scenario_protocol": "all", "forecaster": "constant_velocity"}
    )
    scenarios = env.unwrapped.scenarios
    print(f"{len(scenarios)} driving scenarios")
    obs, info = env.reset(seed=0)
    print("scenario", info["scenario_id"], "- visible pedestrians:", int(obs["pedestrians_mask"].sum()))
    for _ in range(args.steps):
        obs, reward, terminated, truncated, info = env.step(np.array([0.3, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    print(
        "after",
        info["step"],
        "steps:",
        {k: info[k] for k in ("is_success", "collision", "min_distance", "distance_travelled")},
    )
    env.close()


if __name__ == "__main__":
    main()
