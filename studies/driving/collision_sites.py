"""Where trained policies hit pedestrians: the collision sites of their test episodes, on the plaza map.

Reruns every collision episode of the given ``agents.evaluate`` result JSONs (the policy and env
config they record, the safety filter too), in labelled groups of runs, and writes a markdown table of
the sites and a figure with one map per group:

- per collision: the ego's position, speed and step; whether the pedestrians hit were absent from the
  recording at that step's decision (``appeared``: they entered it within one step's reach); and how
  far the ego was from the recorded car's path (``off path``, metres to the nearest point of the
  polyline through the car's recorded positions);
- with ``--all-steps`` also the distribution of ``off path`` over every decision step of every
  paper-protocol episode, the yardstick for the collision rows;
- the figure: recorded car tracks (grey), where pedestrians first appear in the recording (green),
  and the collision sites (red cross: appeared, black circle: seen).

    python -m studies.driving.collision_sites \\
        "headline=results/agents/ppo2rs_pcg_cached_s[0134]_eval-pcg_test*.json" \\
        "plaza position=results/agents/ppo2pos_pcg_cached_s*_eval-pcg_test*.json" \\
        --out results/agents/collision_sites_test.md --figure docs/img/collision_sites.png --all-steps

Needs the training run directories the results name (``runs/...``) and the HBS data.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.analysis.episodes import parse_groups, runs_sentence
from agents.errors import ArgumentParser, UserError, command
from sharedspace_env.scenarios import distance_to_polyline


@dataclass
class Site:
    result: str
    scenario_id: int
    start_offset: int | None
    step: int
    speed: float
    appeared: bool
    position: np.ndarray  # (2,) m, recording frame
    off_path: float  # m


def _episode_rows(path: str) -> list[dict]:
    """The rows of the episode CSV beside result JSON ``path``; errors name the file."""
    csv_path = Path(path).with_name(Path(path).name[: -len(".json")] + ".csv")
    try:
        with open(csv_path, newline="") as f:
            return list(csv.DictReader(f))
    except OSError as exc:
        raise UserError(f"{csv_path}: the episode CSV of {path} cannot be read ({exc})") from None


def sites_of(path: str, all_steps: bool) -> tuple[list[Site], np.ndarray, object]:
    """The collision sites of one result file, the off-path metres of every decision step of its
    paper-protocol episodes (empty unless ``all_steps``) and the env (for the map)."""
    from agents.evaluate import load_policy, load_result, make_eval_env, run_episode

    protocol, rows = load_result(Path(path))["protocol"], _episode_rows(path)
    env = make_eval_env(protocol.get("env_id", "sharedspace_env:SharedSpace-v0"), protocol["env_config"],
                        safety_filter=protocol.get("safety_filter"))
    policy = load_policy(protocol["policy"])
    sites, steps = [], []
    for line, row in enumerate(rows, start=2):
        try:
            sid = int(row["scenario_id"])
            offset = int(row["start_offset"]) if row["start_offset"] else None
        except (KeyError, ValueError):
            raise UserError(
                f"{path} (CSV line {line}): expected integer scenario_id and start_offset columns"
            ) from None
        if row["outcome"] != "collision" and not (all_steps and offset is None):
            continue
        positions, last = [], {}

        def record(env, info, positions=positions, last=last):  # the ego's position (m) after each step, the last info
            positions.append(np.array(env.unwrapped.vehicle.position, dtype=float))
            last.update(info)

        episode = run_episode(env, policy, sid, offset, on_step=record)
        off_path = distance_to_polyline(np.array(positions), env.unwrapped.scenario.track)
        if offset is None and all_steps:
            steps.append(off_path)
        if episode.outcome != row["outcome"]:
            raise UserError(
                f"{path}: scenario {sid} (start {offset}) did not replay as recorded "
                f"({episode.outcome}, recorded {row['outcome']})"
            )
        if row["outcome"] == "collision":
            sites.append(
                Site(
                    Path(path).stem,
                    sid,
                    offset,
                    len(positions),
                    float(last["speed"]),
                    bool(last["collision_appeared"]),
                    positions[-1],
                    float(off_path[-1]),
                )
            )
    return sites, np.concatenate(steps) if steps else np.zeros(0), env


def group_markdown(label: str, sites: list[Site], steps: np.ndarray) -> list[str]:
    """The summary bullets and the site table of one group of runs."""
    lines = [f"## {label}", ""]
    for kind, group in (("appeared", [s for s in sites if s.appeared]), ("seen", [s for s in sites if not s.appeared])):
        if group:
            off = np.array([s.off_path for s in group])
            lines.append(
                f"- {kind}: {len(group)} collisions, off path median {np.median(off):.2f} m "
                f"(min {off.min():.2f}, max {off.max():.2f}), "
                f"speed median {np.median([s.speed for s in group]):.2f} m/s"
            )
    if not sites:
        lines.append("- no collisions")
    if steps.size:
        lines.append(
            f"- every decision step of the paper-protocol episodes ({steps.size} steps): off path median "
            f"{np.median(steps):.2f} m, 90th percentile {np.quantile(steps, 0.9):.2f} m, "
            f"{(steps > 3.0).mean():.1%} of steps more than 3 m off"
        )
    lines += [
        "",
        "| result | scenario | start frame | step | speed m/s | appeared | x m | y m | off path m |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in sites:
        start = "" if s.start_offset is None else s.start_offset
        lines.append(
            f"| {s.result} | {s.scenario_id} | {start} | {s.step} | {s.speed:.2f} | {'yes' if s.appeared else 'no'} "
            f"| {s.position[0]:.1f} | {s.position[1]:.1f} | {s.off_path:.2f} |"
        )
    return lines + [""]


def markdown(results: dict[str, tuple[list[Site], np.ndarray]], groups: dict[str, list[str]]) -> str:
    """The whole page: ``results`` maps a group label to its (sites, off-path metres of every step)."""
    lines = [
        "# Collision sites of the test episodes",
        "",
        f"Written by `python -m studies.driving.collision_sites` from the result files {runs_sentence(groups)}.",
        "",
        "`appeared`: every pedestrian hit was absent from the recording at the step's decision. "
        "`off path`: metres from the ego to the recorded car's path. An empty start frame is the paper's protocol.",
        "",
    ]
    for label, (sites, steps) in results.items():
        lines += group_markdown(label, sites, steps)
    return "\n".join(lines)


def plot(results: dict[str, tuple[list[Site], np.ndarray]], env, path: str) -> None:
    """One map per group: recorded car tracks, pedestrians' entry points and the collision sites."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from predictor.data.atomic import atomic_path
    from predictor.data.recording import is_vehicle

    rec = env.unwrapped.recording
    vehicle = is_vehicle(rec.agent_class)
    first = rec.present.argmax(axis=0)  # (N,) first frame of each agent
    entry = rec.positions[first, np.arange(rec.num_agents)][~vehicle]
    fig, axes = plt.subplots(1, len(results), figsize=(8 * len(results), 6), squeeze=False)
    for ax, (label, (sites, _)) in zip(axes[0], results.items(), strict=False):
        for col in np.flatnonzero(vehicle):
            track = rec.positions[rec.present[:, col], col]
            ax.plot(track[:, 0], track[:, 1], color="0.75", lw=0.4, zorder=1)
        ax.plot(
            entry[:, 0],
            entry[:, 1],
            ".",
            color="tab:green",
            ms=3,
            alpha=0.6,
            label="pedestrians' first recorded position",
            zorder=2,
        )
        for appeared, style in (
            (False, dict(marker="o", mfc="none", color="black", label="collision, pedestrian seen")),
            (True, dict(marker="x", color="tab:red", label="collision, pedestrian appeared within one step")),
        ):
            xy = np.array([s.position for s in sites if s.appeared == appeared]).reshape(-1, 2)
            if len(xy):
                ax.plot(xy[:, 0], xy[:, 1], ls="none", ms=8, mew=2, zorder=3, **style)
        ax.set_aspect("equal")
        ax.set_xlabel("x m")
        ax.set_ylabel("y m")
        ax.set_title(f"{label}: {len(sites)} test collisions (grey: recorded car tracks)", fontsize=10)
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=80)
    plt.close(fig)


@command
def main(argv: list[str] | None = None) -> None:
    parser = ArgumentParser(
        prog="python -m studies.driving.collision_sites",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "groups",
        nargs="+",
        metavar="LABEL=GLOB",
        help="a label and a glob of agents.evaluate result JSONs (the CSV beside each is read)",
    )
    parser.add_argument("--out", help="write the markdown page here (default: print it)")
    parser.add_argument("--figure", help="write the maps of collision sites here (PNG)")
    parser.add_argument(
        "--all-steps",
        action="store_true",
        help="also rerun every paper-protocol episode for the off-path distribution of all steps",
    )
    args = parser.parse_args(argv)
    groups = parse_groups(args.groups)

    import torch

    torch.set_num_threads(1)
    from tqdm import tqdm

    from predictor.data.atomic import atomic_write_text

    results, env = {}, None
    for label, paths in groups.items():
        sites, steps = [], []
        for path in tqdm(paths, desc=label):
            s, st, env = sites_of(path, args.all_steps)
            sites += s
            steps.append(st)
        results[label] = (sites, np.concatenate(steps))
    text = markdown(results, groups)
    if args.out:
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}")
    else:
        print(text, end="")
    if args.figure:
        plot(results, env, args.figure)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
