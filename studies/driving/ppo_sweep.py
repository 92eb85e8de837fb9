"""Validation-only PPO sweep: one PPO setting changed at a time on the headline recipe, ranked on validation.

    python -m studies.driving.ppo_sweep run                                   # every setting, seed 0
    python -m studies.driving.ppo_sweep run --settings base,ent01 --seeds 0   # a subset (two instances use both cores)
    python -m studies.driving.ppo_sweep run --settings ent01 --seeds 0,1,2 --full   # stage 2: to total_timesteps
    python -m studies.driving.ppo_sweep table --seeds 0 --out results/agents/ppo_sweep_validation.md  # stage 1's rank

The settings and the rule are in ``studies/driving/ppo_sweep.json``, fixed before the runs. ``run`` trains
``runs/sweep_<setting>_s<seed>`` with the headline recipe of the study (``agents/recipes/headline-1.5m.json``) plus the
setting's change, for the sweep's first ``stop_at`` env steps of a ``total_timesteps`` run (``agents.train
--stop-at``: the learning-rate schedule is the whole run's, and ``python -m agents.train --resume`` finishes
it later). It resumes a run that was killed, and refuses a run directory whose config is not the sweep's.
Each run's config, validation history and training time go to ``results/agents/sweep/<run>.json``
(:mod:`agents.analysis.training_record`; runs/ is not committed). Nothing here runs the test split.

``table`` ranks the settings by the mean validation success over each run's evaluations from
``metric_from`` to ``stop_at`` steps (then fewer collisions), the rule fixed in the sweep file before its runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.errors import ArgumentParser, UserError, command

SWEEP = Path(__file__).resolve().parent / "ppo_sweep.json"
#: the recipe the sweep changes one setting of (the headline recipe when the sweep was fixed)
BASE_RECIPE = "headline-1.5m"
KEYS = ("rule", "env_config", "total_timesteps", "stop_at", "metric_from", "settings", "descriptions")


def load_sweep(path: Path = SWEEP) -> dict[str, Any]:
    """The sweep file, checked: every key present, stop_at inside the run, each setting described."""
    try:
        sweep = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise UserError(f"{path}: cannot be read as a sweep file ({error})") from None
    missing = [k for k in KEYS if k not in sweep]
    if missing:
        raise UserError(f"{path}: missing keys {missing}; a sweep file has {list(KEYS)}")
    if not 0 < sweep["metric_from"] <= sweep["stop_at"] < sweep["total_timesteps"]:
        raise UserError(
            f"{path}: expected 0 < metric_from <= stop_at < total_timesteps, got "
            f"{sweep['metric_from']}, {sweep['stop_at']}, {sweep['total_timesteps']}"
        )
    if "base" not in sweep["settings"] or sweep["settings"]["base"]:
        raise UserError(f'{path}: settings must hold "base": {{}} (the study\'s settings, the comparator)')
    undescribed = sorted(set(sweep["settings"]) - set(sweep["descriptions"]))
    if undescribed:
        raise UserError(f"{path}: settings without a description: {undescribed}")
    return sweep


def run_name(setting: str, seed: int) -> str:
    return f"sweep_{setting}_s{seed}"


def train_config(sweep: dict[str, Any], setting: str, seed: int, runs: Path):
    """The TrainConfig of one sweep run: the headline recipe, the setting's change, the sweep's env."""
    from agents.recipes import load_recipe

    if setting not in sweep["settings"]:
        raise UserError(f"unknown setting {setting!r}; the sweep has {sorted(sweep['settings'])}")
    changes = {
        **sweep["settings"][setting],
        "env_config": sweep["env_config"],
        "rules": "paper",
        "seed": seed,
        "total_timesteps": sweep["total_timesteps"],
        "run_dir": str(runs / run_name(setting, seed)),
    }
    try:
        return load_recipe(BASE_RECIPE).train_config(**changes)
    except (TypeError, ValueError) as error:
        raise UserError(f"{SWEEP.name}: setting {setting!r}: {error}") from None


def run(
    sweep: dict[str, Any], settings: list[str], seeds: list[int], runs: Path, records: Path, full: bool = False
) -> None:
    """Train (or resume) each run to the sweep's stop (``full``: to ``total_timesteps``), then write its
    training record."""
    from agents.analysis.training_record import training_record
    from agents.config import TrainConfig
    from agents.recipes import BOOKKEEPING
    from agents.train import train
    from predictor.data.atomic import atomic_write_text

    for setting in settings:
        for seed in seeds:
            cfg = train_config(sweep, setting, seed, runs)
            run_dir = Path(cfg.run_dir)
            resume = (run_dir / "checkpoints" / "latest.json").exists()
            on_disk = TrainConfig.load(run_dir / "config.json").to_dict() if resume else None
            if on_disk is not None and {k: v for k, v in on_disk.items() if k not in BOOKKEEPING} != {
                k: v for k, v in cfg.to_dict().items() if k not in BOOKKEEPING
            }:
                raise UserError(
                    f"{run_dir}: its config.json is not the sweep's {setting!r} seed {seed}; "
                    "move the run away or restore studies/driving/ppo_sweep.json"
                )
            print(f"== {run_dir.name}: {sweep['descriptions'][setting]}", flush=True)
            train(cfg, resume=resume, stop_at=None if full else sweep["stop_at"])
            records.mkdir(parents=True, exist_ok=True)
            atomic_write_text(records / f"{run_dir.name}.json", json.dumps(training_record(run_dir), indent=1) + "\n")


def run_metric(history: list[dict], lo: int, hi: int) -> dict[str, Any]:
    """Mean validation rates over the evaluations at ``lo..hi`` env steps of one run's history."""
    used = [h for h in history if lo <= h["num_timesteps"] <= hi]
    if not used:
        return {}
    return {
        "success": float(np.mean([h["success_rate"] for h in used])),
        "collision": float(np.mean([h["collision_rate"] for h in used])),
        "timeout": float(np.mean([h["timeout_rate"] for h in used])),
        "evaluations": len(used),
        "episodes": int(sum(h["episodes"] for h in used)),
    }


def sweep_records(records: Path, setting: str) -> dict[int, dict[str, Any]]:
    """Seed -> training record of ``setting``'s runs in ``records``; a file that is not such a record is a named
    error."""
    runs = {}
    for path in sorted(records.glob(f"sweep_{setting}_s*.json")):
        try:
            record = json.loads(path.read_text())
            record["selection"]["history"], record["training_time"]["num_timesteps"]  # the keys the tables read
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
            raise UserError(f"{path}: not a training record of the sweep ({error})") from None
        runs[int(path.stem.rsplit("_s", 1)[1])] = record
    return runs


def table(sweep: dict[str, Any], records: Path, seeds: list[int] | None = None) -> str:
    """The sweep's markdown table: one row per setting with records, ranked by the sweep's rule; ``seeds``:
    rank only these seeds' runs (``[0]``: stage 1's ranking, without the stage-2 seeds), default all."""
    lo, hi = sweep["metric_from"], sweep["stop_at"]
    rows, histories = [], {}
    runs = {setting: sweep_records(records, setting) for setting in sweep["settings"]}
    for setting in sweep["settings"]:
        per_seed = {}
        for seed, record in runs[setting].items():
            if seeds is not None and seed not in seeds:
                continue
            history, reached = record["selection"]["history"], record["training_time"]["num_timesteps"]
            if reached < hi:
                continue  # not yet at the sweep's stop
            metric = run_metric(history, lo, hi)
            per_seed[seed], histories[(setting, seed)] = metric, history
        if per_seed:
            success = [m["success"] for m in per_seed.values()]
            rows.append(
                {
                    "setting": setting,
                    "seeds": sorted(per_seed),
                    "success": float(np.mean(success)),
                    "spread": float(np.std(success)),
                    "collision": float(np.mean([m["collision"] for m in per_seed.values()])),
                    "timeout": float(np.mean([m["timeout"] for m in per_seed.values()])),
                    "episodes": sum(m["episodes"] for m in per_seed.values()),
                }
            )
    if not rows:
        raise UserError(f"{records}: no sweep run has reached {hi} steps (python -m studies.driving.ppo_sweep run)")
    rows.sort(key=lambda r: (-round(r["success"], 9), round(r["collision"], 9)))  # ties: float means of equal rates
    base = next((r for r in rows if r["setting"] == "base"), None)
    steps = sorted({h["num_timesteps"] for hs in histories.values() for h in hs if h["num_timesteps"] <= hi})
    lines = [
        f"Validation split only (the test split is not run). Each setting changes one PPO setting of the "
        f"headline recipe (agents/recipes/headline.json) with pcg_cached forecasts; runs stop at {hi:,} of "
        f"{sweep['total_timesteps']:,} env steps (the lr schedule is the whole run's). Ranked by the mean validation "
        f"success over each run's evaluations at {lo // 1000}k-{hi // 1000}k steps (then fewer collisions), "
        f"mean over seeds; the rule and the settings were fixed in studies/driving/ppo_sweep.json before the runs.",
        "",
        f"What follows from it (fixed with it): {sweep['rule']}",
        "",
        "| rank | setting | change | seeds | episodes | success | collision | timeout | vs base | success at "
        + ", ".join(f"{s // 1000}k" for s in steps)
        + " (seed mean) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rank, r in enumerate(rows, 1):
        curve = []
        for s in steps:
            at = [
                h["success_rate"]
                for seed in r["seeds"]
                for h in histories[(r["setting"], seed)]
                if h["num_timesteps"] == s
            ]
            curve.append(f"{np.mean(at):.3f}" if at else "-")
        diff = "-" if base is None or r is base else f"{r['success'] - base['success']:+.3f}"
        spread = f" ± {r['spread']:.3f}" if len(r["seeds"]) > 1 else ""
        lines.append(
            f"| {rank} | {r['setting']} | {sweep['descriptions'][r['setting']]} | {', '.join(map(str, r['seeds']))} "
            f"| {r['episodes']} | {r['success']:.3f}{spread} | {r['collision']:.3f} | {r['timeout']:.3f} | {diff} "
            f"| {', '.join(curve)} |"
        )
    missing = [s for s in sweep["settings"] if s not in {r["setting"] for r in rows}]
    if missing:
        lines += ["", f"Not yet at {hi:,} steps: {', '.join(missing)}."]
    return "\n".join(lines + finished_rows(sweep, runs)) + "\n"


def finished_rows(sweep: dict[str, Any], runs: dict[str, dict[int, dict[str, Any]]], last: int = 5) -> list[str]:
    """Stage 2: per setting, the runs trained to ``total_timesteps`` (``runs``: setting -> seed -> record, as
    ``sweep_records`` reads them), by their last ``last`` validation evaluations."""
    lines = []
    for setting in sweep["settings"]:
        tails = {
            seed: record["selection"]["history"][-last:]
            for seed, record in runs[setting].items()
            if record.get("finished")
        }
        if not tails:
            continue
        success = [np.mean([h["success_rate"] for h in t]) for t in tails.values()]
        rate = {
            k: np.mean([np.mean([h[f"{k}_rate"] for h in t]) for t in tails.values()]) for k in ("collision", "timeout")
        }
        lines.append(
            f"| {setting} | {', '.join(map(str, sorted(tails)))} | {np.mean(success):.3f} ± {np.std(success):.3f} "
            f"| {rate['collision']:.3f} | {rate['timeout']:.3f} |"
        )
    if not lines:
        return []
    return [
        "",
        f"Stage 2, runs trained to {sweep['total_timesteps']:,} steps (validation, mean over each run's last {last} "
        "evaluations, then mean ± std over seeds):",
        "",
        f"| setting | seeds | last {last} success | last {last} collision | last {last} timeout |",
        "|---|---|---|---|---|",
        *lines,
    ]


def _csv(text: str, kind):
    return [kind(x) for x in text.split(",") if x]


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m studies.driving.ppo_sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("command", choices=("run", "table"))
    parser.add_argument(
        "--sweep", type=Path, default=SWEEP, help="the sweep file (default studies/driving/ppo_sweep.json)"
    )
    parser.add_argument("--settings", type=lambda s: _csv(s, str), default=None, help="comma-separated (default: all)")
    parser.add_argument(
        "--seeds",
        type=lambda s: _csv(s, int),
        default=None,
        help="comma-separated; run: the seeds to train (default 0); table: the seeds ranked (default all)",
    )
    parser.add_argument("--full", action="store_true", help="run: train to total_timesteps (stage 2), not to stop_at")
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="where run directories go")
    parser.add_argument("--records", type=Path, default=Path("results/agents/sweep"), help="training records")
    parser.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    args = parser.parse_args(argv)
    sweep = load_sweep(args.sweep)
    if args.command == "run":
        import torch

        torch.set_num_threads(1)
        run(sweep, args.settings or list(sweep["settings"]), args.seeds or [0], args.runs, args.records, full=args.full)
        return
    text = table(sweep, args.records, args.seeds)
    print(text, end="")
    if args.out:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
