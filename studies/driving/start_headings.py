"""Scenarios whose start heading points away from where the recorded car then drove.

The ego takes over with the heading of the car's last 0.5 s displacement (the backward difference of
``Scenario.start_state``, the only past-only estimate the positions give). For a car standing still
that displacement is centimetres of jitter or creep and its direction can be anything. This lists
every scenario whose start heading differs by more than ``--max-angle`` degrees from the direction
of the car's first ``--min-motion`` metres of later motion (the recorded future, used here only to
audit the start state, never by the env or a policy).

    python -m studies.driving.start_headings                 # HBS, all splits (SHAREDSPACE_DATA or the data layer)
    python -m studies.driving.start_headings --recording my_recording.csv
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable

import numpy as np

from agents.errors import command


def heading_mismatches(scenarios: Iterable, dt: float, min_motion: float = 1.0, max_angle: float = 90.0) -> list[dict]:
    """Scenarios whose start heading is more than ``max_angle`` degrees off their later motion.

    Args:
        scenarios: ``sharedspace_env.scenarios.Scenario`` objects (``track`` (L, 2) metres).
        dt: s between track frames.
        min_motion: m, how far from the start position the later motion must reach to count.
        max_angle: degrees.
    Returns:
        one dict per mismatch: scenario id, split, start speed m/s, start heading and motion
        direction (degrees), their difference, and the goal's distance (m) and bearing from the
        start heading (degrees, positive = left); scenarios that never move ``min_motion`` are skipped.
    """
    from sharedspace_env.scenarios import HISTORY_FRAMES

    found = []
    for sc in scenarios:
        position, heading, speed = sc.start_state(dt)  # at track index HISTORY_FRAMES - 1
        later = sc.track[HISTORY_FRAMES:] - position  # (L', 2)
        far = np.flatnonzero(np.hypot(later[:, 0], later[:, 1]) >= min_motion)
        if far.size == 0:
            continue
        motion = float(np.arctan2(later[far[0], 1], later[far[0], 0]))
        diff = float(np.degrees(abs((heading - motion + np.pi) % (2 * np.pi) - np.pi)))
        if diff > max_angle:
            to_goal = sc.goal - position
            bearing = (np.arctan2(to_goal[1], to_goal[0]) - heading + np.pi) % (2 * np.pi) - np.pi
            found.append({"scenario_id": int(sc.scenario_id), "split": sc.split, "start_speed": speed,
                          "start_heading_deg": float(np.degrees(heading)), "motion_deg": float(np.degrees(motion)),
                          "difference_deg": diff, "goal_distance": float(np.hypot(to_goal[0], to_goal[1])),
                          "goal_bearing_deg": float(np.degrees(bearing))})
    return found


@command
def main(argv=None) -> list[dict]:
    from agents.errors import ArgumentParser

    parser = ArgumentParser(prog="python -m studies.driving.start_headings", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recording", default=None, help="a recording CSV (default: HBS via the data layer)")
    parser.add_argument(
        "--min-motion", type=float, default=1.0, help="metres of later motion that define its direction (default 1)"
    )
    parser.add_argument("--max-angle", type=float, default=90.0, help="degrees of disagreement to report (default 90)")
    args = parser.parse_args(argv)
    from sharedspace_env.env import resolve_recording
    from sharedspace_env.scenarios import ScenarioSet

    recording = resolve_recording(args.recording)
    scenarios = ScenarioSet(recording, "hbs" if args.recording is None else "all")
    found = heading_mismatches(
        (scenarios[int(i)] for i in scenarios.ids), recording.dt, args.min_motion, args.max_angle
    )
    print(
        f"{len(found)} of {len(scenarios)} scenarios start more than {args.max_angle:g} deg off the direction of "
        f"their car's first {args.min_motion:g} m of later motion"
    )
    print(
        "| scenario | split | start speed m/s | start heading deg | later motion deg | difference deg "
        "| goal distance m | goal bearing deg |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for f in found:
        print(
            f"| {f['scenario_id']} | {f['split']} | {f['start_speed']:.2f} | {f['start_heading_deg']:.0f} "
            f"| {f['motion_deg']:.0f} | {f['difference_deg']:.0f} | {f['goal_distance']:.1f} "
            f"| {f['goal_bearing_deg']:.0f} |"
        )
    return found


if __name__ == "__main__":
    main()
