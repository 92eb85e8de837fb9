"""The README's and the driving report's tables against the published agents, built from generated files.

    python -m studies.driving.readme_tables          # -> results/agents/readme_tables_test.md

Writes four tables: the README's short driving table and larger-protocol table, and the full versions
in ``docs/driving_study.md`` (every recipe). Each row of ours is a row of ``driving_tables_test.md``
(mean ± std over seeds; the ``[min, max]`` is dropped), of the pooled table of
``driving_tables_test_offsets.md``, or a single result JSON of ``agents.evaluate`` (rate with its 95 %
interval), under its own label; the published rows come from :data:`agents.published.PUBLISHED`.
``python -m studies.driving.tables README.md docs/driving_study.md`` then copies them in, so neither
carries a number typed by hand. ``studies/driving/driving_tables.sh`` runs this at its end.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.analysis.tables import first_table
from agents.errors import ArgumentParser, UserError, command
from studies.driving.longer_training import PLANNED_SEEDS
from studies.driving.recipes import HEADLINE_LABEL

CURRENT = HEADLINE_LABEL  # the headline recipe's row label
PCG = "trained with pcg_cached, tested with pcg"
PATH = "off-path penalty (0.5 per m beyond 2 m of the recorded path) in training"
#: the forecasters other than PCG: (forecaster, headline label, larger-protocol label), for the off-path recipe's
#: runs and the 10 M-step ones
OTHER_FORECASTERS = (
    ("ground_truth", "ground-truth forecasts", "ground truth"),
    ("constant_velocity", "constant-velocity forecasts", "constant velocity"),
    ("none", "no forecasts", "none"),
)
COV = "forecast covariance in the observation"
ENT = "entropy coefficient 0.01 (the PPO sweep's setting)"
PATHSR = ("off-path penalty (0.5 per m beyond 2 m of the recorded path), reversing at most 5 km/h, 0.25 m goal margin "
          "in training")


def _path_key(fc: str, filtered: bool = False) -> str:
    """The ``driving_tables_test.md`` row label of the off-path recipe trained and tested with ``fc``."""
    return f"{CURRENT}, {PATH}: trained with {fc}, tested with {fc}" + (" behind the safety filter" if filtered else "")


#: README label -> (source, key). Sources: "published" (a name of agents.evaluate.PUBLISHED), "seeds" (a row label of
#: driving_tables_test.md; "{seeds}" in the README label is its seed count), "result" (a result JSON).
HEADLINE = [
    ("published: DRL + PCG forecasts (40 M steps)", "published", "DRL + PCG forecasts"),
    ("published: DRL + uncertainty-aware PCG", "published", "DRL + uncertainty-aware PCG"),
    ("published: DRL + ground-truth forecasts", "published", "DRL + ground-truth forecasts"),
    ("published: DRL, no forecasts", "published", "DRL, no forecasts"),
    ("published: human driver", "published", "Human driver (replay)"),
    (
        "**ours: PPO + PCG forecasts** (trained with `pcg_cached`, tested with online `pcg`; {seeds} seeds)",
        "seeds",
        f"{CURRENT}: {PCG}",
    ),
    (
        "ours: PPO + PCG forecasts, seeds 0, 1, 3, 4 only (those the filter ran behind)",
        "seeds",
        f"{CURRENT}: {PCG}, seeds 0, 1, 3, 4 (those of the safety filter)",
    ),
    (
        "ours: the same {seeds} policies behind the forecast safety filter (setting chosen on validation)",
        "seeds",
        f"{CURRENT}: {PCG} behind the safety filter",
    ),
    (
        "ours: PPO + PCG, headline recipe with entropy coefficient 0.01 (the PPO sweep's setting; {seeds} seeds)",
        "seeds",
        f"{CURRENT}, {ENT}: {PCG}",
    ),
    (
        "ours: the same {seeds} policies behind the forecast safety filter",
        "seeds",
        f"{CURRENT}, {ENT}: {PCG} behind the safety filter",
    ),
    (
        "ours: PPO + PCG, headline recipe with the forecasts' covariance in the observation ({seeds} seeds; the "
        "published "
        "uncertainty-aware agent's observation, not its reward)",
        "seeds",
        f"{CURRENT}, {COV}: {PCG}",
    ),
    (
        "ours: PPO + PCG, headline recipe with an off-path penalty in training ({seeds} seeds)",
        "seeds",
        f"{CURRENT}, {PATH}: {PCG}",
    ),
    (
        "ours: the same {seeds} policies behind the forecast safety filter",
        "seeds",
        f"{CURRENT}, {PATH}: {PCG} behind the safety filter",
    ),
    *[
        row
        for fc, label, _ in OTHER_FORECASTERS
        for row in (
            (f"ours: PPO + {label}, the off-path recipe ({{seeds}} seeds)", "seeds", _path_key(fc)),
            (
                "ours: the same {seeds} policies behind the forecast safety filter (checking their own forecasts)",
                "seeds",
                _path_key(fc, filtered=True),
            ),
        )
    ],
    (
        "ours: PPO + PCG, off-path penalty, reversing at most 5 km/h and a 0.25 m goal margin in training "
        "({seeds} seeds)",
        "seeds",
        f"{CURRENT}, {PATHSR}: {PCG}",
    ),
    (
        "ours: the same {seeds} policies behind the forecast safety filter",
        "seeds",
        f"{CURRENT}, {PATHSR}: {PCG} behind the safety filter",
    ),
    (
        "ours: PPO + PCG, headline recipe with plaza-position ego entries ({seeds} seeds)",
        "seeds",
        f"{CURRENT}, plaza-position ego entries: {PCG}",
    ),
    (
        "ours: the same {seeds} policies behind the forecast safety filter",
        "seeds",
        f"{CURRENT}, plaza-position ego entries: {PCG} behind the safety filter",
    ),
    ("ours: PPO + ground-truth forecasts", "seeds", f"{CURRENT}: trained with ground_truth, tested with ground_truth"),
    (
        "ours: PPO + constant-velocity forecasts",
        "seeds",
        f"{CURRENT}: trained with constant_velocity, tested with constant_velocity",
    ),
    ("ours: PPO, no forecasts", "seeds", f"{CURRENT}: trained with none, tested with none"),
    ("ours: PPO + PCG, headline recipe without reversing (ablation)", "seeds", f"{CURRENT}, no reversing: {PCG}"),
    (
        "ours: PPO + PCG, headline recipe with reversing at most 5 km/h and a 0.25 m goal margin in training "
        "(ablation)",
        "seeds",
        f"{CURRENT}, reversing at most 5 km/h, 0.25 m goal margin: {PCG}",
    ),
    (
        "ours: PPO + PCG, headline recipe with goal reward 30 in training (ablation)",
        "seeds",
        f"{CURRENT}, goal reward 30: {PCG}",
    ),
    (
        "ours: `ppo_paper_pcg` (bundled, the demo's: the headline recipe's retrained seed 2, its best-validation "
        "run), online PCG, as recorded with the previous environment and forecaster",
        "result",
        "ppo_paper_pcg_previous-env_test.json",
    ),
    (
        "ours: `ppo_paper_pcg`, re-evaluated: causal velocities, the noise-robust PCG forecaster",
        "result",
        "ppo_paper_pcg_test.json",
    ),
    (
        "ours: PPO with highway-env bicycle kinematics, other cars collide (headline recipe, 1 seed, PCG)",
        "result",
        "ppo2rs_highway_pcg_cached_s0_eval-pcg_test.json",
    ),
    ("ours: `stopped` (stands still from the first decision; never arrives)", "result", "stopped_test.json"),
    ("ours: constant speed toward the goal", "result", "constant-speed_test.json"),
    ("ours: human driver (replay)", "result", "human_test.json"),
]

#: the README's short table: the published agents, the headline recipe with each forecaster, behind the
#: safety filter, the off-path recipe behind it, the bundled policy and the baselines
README = [
    *HEADLINE[:5],
    (
        "ours: `headline-1.5m`, PCG forecasts (trained with `pcg_cached`, tested with online `pcg`; {seeds} seeds)",
        "seeds",
        f"{CURRENT}: {PCG}",
    ),
    (
        "ours: `headline-1.5m`, ground-truth forecasts ({seeds} seeds)",
        "seeds",
        f"{CURRENT}: trained with ground_truth, tested with ground_truth",
    ),
    (
        "ours: `headline-1.5m`, constant-velocity forecasts ({seeds} seeds)",
        "seeds",
        f"{CURRENT}: trained with constant_velocity, tested with constant_velocity",
    ),
    ("ours: `headline-1.5m`, no forecasts ({seeds} seeds)", "seeds", f"{CURRENT}: trained with none, tested with none"),
    (
        "ours: off-path recipe, PCG, behind the forecast safety filter ({seeds} seeds)",
        "seeds",
        f"{CURRENT}, {PATH}: {PCG} behind the safety filter",
    ),
    (
        "**ours: `headline` recipe, 10 M env steps on the batched env, PCG forecasts** ({seeds} seeds)",
        "seeds",
        f"{CURRENT}, 10 M steps on the batched env: {PCG}",
    ),
    (
        "ours: `headline-40m` recipe, 40 M env steps on the batched env, PCG forecasts "
        "({planned})",
        "seeds",
        f"{CURRENT}, 40 M steps on the batched env: {PCG}",
    ),
    *[
        (f"ours: `headline` recipe, 10 M env steps, {label} ({{planned}})", "seeds",
         f"{CURRENT}, 10 M steps on the batched env: trained with {fc}, tested with {fc}")
        for fc, label, _ in OTHER_FORECASTERS
    ],
    ("ours: `ppo_paper_pcg` (bundled, the demo's; causal velocities, noise-robust PCG forecaster)", "result",
     "ppo_paper_pcg_test.json"),
    ("ours: constant speed toward the goal", "result", "constant-speed_test.json"),
]

#: README label -> row label of the pooled table of driving_tables_test_offsets.md
LARGER = [
    ("PCG (tested with online `pcg`; {seeds} seeds)", f"{CURRENT}: {PCG}"),
    ("PCG, seeds 0, 1, 3, 4 only", f"{CURRENT}: {PCG}, seeds 0, 1, 3, 4 (those of the safety filter)"),
    ("PCG, the same 4 seeds behind the forecast safety filter", f"{CURRENT}: {PCG} behind the safety filter"),
    ("PCG, entropy coefficient 0.01 (the PPO sweep's setting; {seeds} seeds)", f"{CURRENT}, {ENT}: {PCG}"),
    ("PCG, entropy 0.01 behind the forecast safety filter", f"{CURRENT}, {ENT}: {PCG} behind the safety filter"),
    ("PCG, forecast covariance in the observation ({seeds} seeds)", f"{CURRENT}, {COV}: {PCG}"),
    ("PCG, off-path penalty in training ({seeds} seeds)", f"{CURRENT}, {PATH}: {PCG}"),
    ("PCG, off-path penalty behind the forecast safety filter", f"{CURRENT}, {PATH}: {PCG} behind the safety filter"),
    *[
        row
        for fc, _, label in OTHER_FORECASTERS
        for row in (
            (f"{label}, off-path penalty ({{seeds}} seeds)", _path_key(fc)),
            (f"{label}, off-path penalty behind the forecast safety filter", _path_key(fc, filtered=True)),
        )
    ],
    (
        "PCG, off-path penalty, reversing at most 5 km/h, 0.25 m goal margin ({seeds} seeds)",
        f"{CURRENT}, {PATHSR}: {PCG}",
    ),
    ("PCG, the same behind the forecast safety filter", f"{CURRENT}, {PATHSR}: {PCG} behind the safety filter"),
    ("PCG, plaza-position ego entries ({seeds} seeds)", f"{CURRENT}, plaza-position ego entries: {PCG}"),
    (
        "PCG, plaza-position ego entries behind the forecast safety filter",
        f"{CURRENT}, plaza-position ego entries: {PCG} behind the safety filter",
    ),
    ("ground truth", f"{CURRENT}: trained with ground_truth, tested with ground_truth"),
    ("constant velocity", f"{CURRENT}: trained with constant_velocity, tested with constant_velocity"),
    ("none", f"{CURRENT}: trained with none, tested with none"),
    ("PCG, without reversing (ablation)", f"{CURRENT}, no reversing: {PCG}"),
    (
        "PCG, reversing at most 5 km/h, 0.25 m goal margin (ablation)",
        f"{CURRENT}, reversing at most 5 km/h, 0.25 m goal margin: {PCG}",
    ),
    ("PCG, goal reward 30 (ablation)", f"{CURRENT}, goal reward 30: {PCG}"),
]

#: the README's short larger-protocol table
README_LARGER = [
    (
        "`headline`, 10 M steps, PCG (tested with online `pcg`; {seeds} seeds)",
        f"{CURRENT}, 10 M steps on the batched env: {PCG}",
    ),
    (
        "`headline-40m`, 40 M steps, PCG (tested with online `pcg`; {planned})",
        f"{CURRENT}, 40 M steps on the batched env: {PCG}",
    ),
    *[
        (f"`headline`, 10 M steps, {label} ({{planned}})",
         f"{CURRENT}, 10 M steps on the batched env: trained with {fc}, tested with {fc}")
        for fc, _, label in OTHER_FORECASTERS
    ],
    ("`headline-1.5m`, PCG (tested with online `pcg`; {seeds} seeds)", f"{CURRENT}: {PCG}"),
    (
        "`headline-1.5m`, PCG, behind the forecast safety filter ({seeds} seeds)",
        f"{CURRENT}: {PCG} behind the safety filter",
    ),
    (
        "`headline-1.5m`, ground truth ({seeds} seeds)",
        f"{CURRENT}: trained with ground_truth, tested with ground_truth",
    ),
    (
        "`headline-1.5m`, constant velocity ({seeds} seeds)",
        f"{CURRENT}: trained with constant_velocity, tested with constant_velocity",
    ),
    ("`headline-1.5m`, none ({seeds} seeds)", f"{CURRENT}: trained with none, tested with none"),
    (
        "off-path recipe, PCG, behind the forecast safety filter ({seeds} seeds)",
        f"{CURRENT}, {PATH}: {PCG} behind the safety filter",
    ),
]

HEADLINE_HEADER = "| policy | success | collision | timeout | nav time s | path m | intrusion % |"
LARGER_HEADER = "| headline recipe, trained and tested with | success | collision | timeout |"
README_HEADER = "| driver (58 HBS test scenarios) | success | collision | timeout | nav time s | path m | intrusion % |"
README_LARGER_HEADER = "| larger protocol (174 episodes per seed, pooled) | success | collision | timeout |"


def _labelled(label: str, seeds: str) -> str:
    """``label`` with ``{seeds}`` (the seed count) and ``{planned}`` ("3 seeds", or "1 of the 3 planned seeds"
    while a seed group of a study planned at 3 seeds is incomplete) filled in."""
    planned = f"{seeds} seeds" if seeds == str(PLANNED_SEEDS) else f"{seeds} of the {PLANNED_SEEDS} planned seeds"
    return label.format(seeds=seeds, planned=planned)


def read_rows(path: Path, header_start: str) -> dict[str, list[str]]:
    """Row label -> cells of the first table in ``path`` whose header starts with ``header_start``."""
    rows = {}
    for line in first_table(path, header_start)[2:]:  # after the header and its rule
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0]] = cells
    return rows


def _row(rows: dict[str, list[str]], key: str, path: Path) -> list[str]:
    if key not in rows:
        raise UserError(f"{path}: no row labelled {key!r}")
    return rows[key]


def _drop_range(cell: str) -> str:
    return cell.split(" [")[0]  # "0.94 ± 0.03 [0.90, 0.98]" -> "0.94 ± 0.03"


def headline_table(results: Path, spec=HEADLINE, header: str = HEADLINE_HEADER) -> list[str]:
    """The headline table's lines: one row per ``(label, source, key)`` of ``spec``."""
    from agents.evaluate import headline_cells, load_result
    from agents.published import published_cells

    seeds_path = results / "driving_tables_test.md"
    seeds = read_rows(seeds_path, "| policy | seeds |")
    lines = [header, "|---|---|---|---|---|---|---|"]
    for label, source, key in spec:
        if source == "published":
            cells = published_cells(key)
        elif source == "seeds":
            row = _row(seeds, key, seeds_path)  # policy, seeds, episodes / seed, success ... intrusion %
            label = _labelled(label, row[1])
            cells = [_drop_range(c) for c in row[3:9]]
        elif source == "result":
            cells = headline_cells(load_result(results / key)["table"])
        else:
            raise ValueError(f"row {label!r}: unknown source {source!r}; expected 'published', 'seeds' or 'result'")
        lines.append("| " + " | ".join([label, *cells]) + " |")
    return lines


def larger_table(results: Path, spec=LARGER, header: str = LARGER_HEADER) -> list[str]:
    """The larger protocol's table: pooled success, collision and timeout per ``(label, row label)``."""
    path = results / "driving_tables_test_offsets.md"
    pooled = read_rows(path, "| policy | episodes | success | collision | timeout |")
    per_seed = read_rows(path, "| policy | seeds |")
    lines = [header, "|---|---|---|---|"]
    for label, key in spec:
        row = _row(pooled, key, path)  # policy, episodes, "k (rate [lo, hi])" x 3, ...
        label = _labelled(label, _row(per_seed, key, path)[1])
        cells = [c.split("(", 1)[1].rstrip(")") for c in row[2:5]]
        lines.append("| " + " | ".join([label, *cells]) + " |")
    return lines


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m studies.driving.readme_tables",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--results", type=Path, default=Path("results/agents"), help="the generated tables and result JSONs"
    )
    parser.add_argument("--out", type=Path, default=None, help="default: RESULTS/readme_tables_test.md")
    args = parser.parse_args(argv)
    from predictor.data.atomic import atomic_write_text

    out = args.out or args.results / "readme_tables_test.md"
    tables = [
        headline_table(args.results, README, README_HEADER),
        larger_table(args.results, README_LARGER, README_LARGER_HEADER),
        headline_table(args.results),
        larger_table(args.results),
    ]
    text = "\n\n".join("\n".join(t) for t in tables) + "\n"
    atomic_write_text(out, text)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
