"""Validation-split summary of every training run: compare recipes without looking at the test split.

Reads ``<runs>/<name>_s<seed>/selection.json`` (the validation history ``agents.train`` writes), or the
committed records ``<records>/<name>_s<seed>.json`` (:mod:`agents.analysis.training_record`), or both (a run
directory wins over its record), and groups runs by ``<name>`` (recipe prefix + training forecaster).
Per group, over seeds:

- the selected checkpoint's validation rates (upward-biased: it is the maximum of the history);
- the mean over each run's last ``--last`` evaluations (a recipe-level estimate with no selection).

    python -m agents.analysis.validation_summary                      # all runs under runs/
    python -m agents.analysis.validation_summary --out results/agents/validation_summary.md
    python -m agents.analysis.validation_summary --records results/agents/training \
        --out results/agents/validation_records.md
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from agents.errors import ArgumentParser, UserError, command

RUN_NAME = re.compile(r"^(?P<group>.+)_s(?P<seed>\d+)$")


def _selection(path: Path, pick) -> dict:
    """The validation history in ``path``: ``pick(json)`` takes it out of the file's JSON."""
    try:
        selection = pick(json.loads(path.read_text()))
        _ = selection["history"], selection["best"]["num_timesteps"]
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise UserError(f"{path}: not a validation history written by agents.train ({error})") from None
    return selection


def load_histories(runs: Path | None = None, records: Path | None = None) -> dict[str, dict[int, dict]]:
    """``{group: {seed: selection.json contents}}`` for every run directory under ``runs`` and every
    record under ``records`` with a validation history; a run directory replaces its record."""
    found: dict[str, dict] = {}
    if records is not None:
        for path in sorted(records.glob("*_s*.json")):
            found[path.stem] = _selection(path, lambda record: record["selection"])
    if runs is not None:
        for path in sorted(runs.glob("*/selection.json")):
            found[path.parent.name] = _selection(path, lambda selection: selection)
    groups: dict[str, dict[int, dict]] = defaultdict(dict)
    for name, selection in sorted(found.items()):
        match = RUN_NAME.match(name)
        if match is not None and selection["history"]:
            groups[match["group"]][int(match["seed"])] = selection
    return dict(groups)


def _mean(entries: list[dict], key: str) -> float:
    return float(np.mean([e[key] for e in entries]))


def summary_rows(groups: dict[str, dict[int, dict]], last: int) -> list[str]:
    """Markdown rows, one per group: seeds, selected step(s), selected and last-``last`` rates."""
    rows = []
    for group, seeds in sorted(groups.items()):
        seeds = dict(sorted(seeds.items()))
        best = [s["best"] for s in seeds.values()]
        tails = [s["history"][-last:] for s in seeds.values()]
        tail = [_mean(t, "success_rate") for t in tails]
        selected_at = ", ".join(str(b["num_timesteps"] // 1000) + "k" for b in best)
        rows.append(
            f"| {group} | {len(seeds)} ({', '.join(map(str, seeds))}) | {selected_at} "
            f"| {_mean(best, 'success_rate'):.3f} | {_mean(best, 'collision_rate'):.3f} "
            f"| {_mean(best, 'timeout_rate'):.3f} "
            f"| {np.mean(tail):.3f} ± {np.std(tail):.3f} "
            f"| {np.mean([_mean(t, 'collision_rate') for t in tails]):.3f} "
            f"| {np.mean([_mean(t, 'timeout_rate') for t in tails]):.3f} "
            f"| {min(len(s['history']) for s in seeds.values())} |"
        )
    return rows


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m agents.analysis.validation_summary",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--runs", default=None, type=Path, help="directory of training runs (default: runs, unless --records is given)"
    )
    parser.add_argument(
        "--records",
        default=None,
        type=Path,
        help="directory of committed training records (agents.analysis.training_record)",
    )
    parser.add_argument("--last", default=5, type=int, help="evaluations at the end of each run to average")
    parser.add_argument("--out", default=None, help="also write the table to this markdown file")
    args = parser.parse_args(argv)
    if args.last < 1:
        parser.error("--last must be >= 1")
    if args.runs is None and args.records is None:
        args.runs = Path("runs")
    groups = load_histories(args.runs, args.records)
    where = " and ".join(
        f"{kind} {path}"
        for kind, path in (("the run directories in", args.runs), ("the training records in", args.records))
        if path is not None
    )
    if not groups:
        raise UserError(
            f"{where}: no run directory <name>_s<seed> with a selection.json and no training record <name>_s<seed>.json"
        )
    episodes = sorted({h["episodes"] for g in groups.values() for s in g.values() for h in s["history"]})
    lines = [
        f"Validation split only ({'/'.join(map(str, episodes))} episodes per evaluation), from {where}. Selected = the "
        "checkpoint agents.train kept (max validation success; biased upwards), mean over seeds. "
        f"Last {args.last} = mean over each run's last {args.last} evaluations, then mean ± std over seeds "
        "(no selection).",
        "",
        f"| run group | seeds (ids) | selected at | selected success | selected collision | selected timeout "
        f"| last {args.last} success | last {args.last} collision | last {args.last} timeout | evaluations |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *summary_rows(groups, args.last),
    ]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
