"""PPO settings for large batches, chosen on the validation split by a rule fixed before the runs.

    python -m studies.driving.large_batch run                                  # every candidate, seed 0
    python -m studies.driving.large_batch run --candidates e2-b4096-lr5e-4     # some (two instances: both cores)
    python -m studies.driving.large_batch table --out results/agents/large_batch_validation.md

The candidates, the step budget and the rule are in ``studies/driving/large_batch.json``, committed before
any run. ``run`` trains ``runs/large_batch_<candidate>_s<seed>`` (the base recipe, the common settings and
the candidate's PPO settings), resumes a run that was stopped, refuses a run directory whose config is not
the candidate's, and writes each finished run's training record to ``results/agents/large_batch/``
(:mod:`agents.analysis.training_record`). ``table`` ranks the candidates with records by the rule and names
the adopted one. Nothing here runs the test split.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.errors import ArgumentParser, UserError, command, did_you_mean

STUDY = Path(__file__).resolve().parent / "large_batch.json"
KEYS = ("base_recipe", "common", "seed", "last_evaluations", "tie_margin", "rule", "candidates", "descriptions")
#: the TrainConfig fields a candidate may set
PPO_FIELDS = ("n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate")


def load_study(path: Path = STUDY) -> dict[str, Any]:
    """The study file, checked: every key, each candidate described and setting only PPO fields."""
    try:
        study = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise UserError(f"{path}: cannot be read as the large-batch study file ({error})") from None
    missing = [k for k in KEYS if k not in study]
    if missing:
        raise UserError(f"{path}: missing keys {missing}; the study file has {list(KEYS)}")
    for name, settings in study["candidates"].items():
        bad = sorted(set(settings) - set(PPO_FIELDS))
        if bad:
            raise UserError(f"{path}: candidate {name!r} sets {bad}; a candidate sets only {list(PPO_FIELDS)}")
        if name not in study["descriptions"]:
            raise UserError(f"{path}: candidate {name!r} has no description")
    return study


def run_name(candidate: str, seed: int) -> str:
    return f"large_batch_{candidate}_s{seed}"


def train_config(study: dict[str, Any], candidate: str, runs: Path, seed: int | None = None):
    """The TrainConfig of one candidate's run: the base recipe, the common settings, the candidate's."""
    from agents.recipes import load_recipe

    if candidate not in study["candidates"]:
        names = list(study["candidates"])
        raise UserError(f"unknown candidate {candidate!r}{did_you_mean(candidate, names)}; the study has "
                        f"{', '.join(names)}")
    seed = study["seed"] if seed is None else seed
    changes = {**study["common"], **study["candidates"][candidate], "seed": seed,
               "run_dir": str(runs / run_name(candidate, seed))}
    try:
        return load_recipe(study["base_recipe"]).train_config(**changes)
    except (TypeError, ValueError) as error:
        raise UserError(f"{STUDY.name}: candidate {candidate!r}: {error}") from None


def cost_key(settings: dict[str, Any]) -> tuple:
    """The rule's cost order: fewer epochs, then larger minibatches, then fewer envs (smaller is cheaper)."""
    return (settings["n_epochs"], -settings["batch_size"], settings["n_envs"])


def run(study: dict[str, Any], candidates: list[str], runs: Path, records: Path) -> None:
    """Train (or resume) each candidate's run to the budget, then write its training record."""
    from agents.analysis.training_record import training_record
    from agents.config import TrainConfig
    from agents.recipes import BOOKKEEPING
    from agents.train import train
    from predictor.data.atomic import atomic_write_text

    for candidate in candidates:
        cfg = train_config(study, candidate, runs)
        run_dir = Path(cfg.run_dir)
        resume = (run_dir / "checkpoints" / "latest.json").exists()
        if resume:
            on_disk = TrainConfig.load(run_dir / "config.json").to_dict()
            drop = lambda d: {k: v for k, v in d.items() if k not in BOOKKEEPING}  # noqa: E731
            if drop(on_disk) != drop(cfg.to_dict()):
                raise UserError(f"{run_dir}: its config.json is not candidate {candidate!r}'s; move the run away or "
                                f"restore {STUDY.name}")
        print(f"== {run_dir.name}: {study['descriptions'][candidate]}", flush=True)
        if not (run_dir / "final").is_dir():
            train(cfg, resume=resume)
        records.mkdir(parents=True, exist_ok=True)
        atomic_write_text(records / f"{run_dir.name}.json", json.dumps(training_record(run_dir), indent=1) + "\n")


def read_records(study: dict[str, Any], records: Path) -> dict[str, dict[str, Any]]:
    """Candidate -> its finished run's training record (candidates without one are left out)."""
    out = {}
    for candidate in study["candidates"]:
        path = records / f"{run_name(candidate, study['seed'])}.json"
        if not path.is_file():
            continue
        try:
            record = json.loads(path.read_text())
            record["selection"]["history"], record["config"]["n_epochs"]  # the keys the table reads
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
            raise UserError(f"{path}: not a training record of the study ({error})") from None
        if record.get("finished"):
            out[candidate] = record
    return out


def rank(study: dict[str, Any], records: dict[str, dict[str, Any]]) -> tuple[list[dict[str, Any]], str | None]:
    """(rows ranked by the rule's metric, the adopted candidate or None without records)."""
    k = study["last_evaluations"]
    rows = []
    for candidate, record in records.items():
        tail = record["selection"]["history"][-k:]
        config = record["config"]
        time = record["training_time"]
        rows.append({
            "candidate": candidate,
            "success": float(np.mean([h["success_rate"] for h in tail])),
            "collision": float(np.mean([h["collision_rate"] for h in tail])),
            "timeout": float(np.mean([h["timeout_rate"] for h in tail])),
            "evaluations": [int(h["num_timesteps"]) for h in tail],
            "settings": {f: config[f] for f in PPO_FIELDS},
            "wall_time_s": time.get("total_wall_time_s"),
            "steps_per_s": time.get("env_steps_per_s"),
            "curve": [(int(h["num_timesteps"]), float(h["success_rate"])) for h in record["selection"]["history"]],
        })
    if not rows:
        return [], None
    rows.sort(key=lambda r: (-r["success"], r["collision"]))
    best = rows[0]["success"]
    tied = [r for r in rows if r["success"] >= best - study["tie_margin"] - 1e-12]
    return rows, min(tied, key=lambda r: cost_key(r["settings"]))["candidate"]


def table(study: dict[str, Any], records: Path) -> str:
    """The study's markdown report: the rule, the ranked candidates, the adopted one."""
    rows, adopted = rank(study, read_records(study, records))
    if not rows:
        raise UserError(f"{records}: no finished run of the study (python -m studies.driving.large_batch run)")
    k, budget = study["last_evaluations"], study["common"]["total_timesteps"]
    lines = [f"Validation split only (the test split is not run). Seed {study['seed']}, {budget:,} env steps per "
             f"candidate, validation every {study['common']['eval_freq']:,} steps (48 scenarios x start frames 5, "
             "10, 15); the candidates and the rule were fixed in studies/driving/large_batch.json before the runs.",
             "", f"Rule: {study['rule']}", "",
             f"| rank | candidate | settings | last {k} success | last {k} collision | last {k} timeout | "
             "env steps / s | adopted |", "|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(rows, 1):
        rate = f"{r['steps_per_s']:,.0f}" if r["steps_per_s"] else "-"
        lines.append(f"| {i} | `{r['candidate']}` | {study['descriptions'][r['candidate']]} | {r['success']:.3f} | "
                     f"{r['collision']:.3f} | {r['timeout']:.3f} | {rate} | "
                     f"{'yes' if r['candidate'] == adopted else ''} |")
    missing = [c for c in study["candidates"] if c not in {r["candidate"] for r in rows}]
    if missing:
        lines += ["", f"Not finished (not ranked): {', '.join(missing)}."]
    lines += ["", f"Adopted: `{adopted}` ({study['descriptions'][adopted]}). Env steps per second: the run's own "
              "training time on the shared 2-core machine (validation included), not a benchmark."]
    return "\n".join(lines) + "\n"


@command
def main(argv=None) -> None:
    parser = ArgumentParser(prog="python -m studies.driving.large_batch", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="train the candidates' runs (resumable) and write their records")
    p_run.add_argument("--candidates", default=None, help="comma-separated (default: all, in the file's order)")
    p_table = sub.add_parser("table", help="rank the finished candidates by the rule")
    p_table.add_argument("--out", type=Path, default=None, help="also write the table here")
    for p in (p_run, p_table):
        p.add_argument("--study", type=Path, default=STUDY, help="the study file (default: the committed one)")
        p.add_argument("--records", type=Path, default=Path("results/agents/large_batch"),
                       help="directory of the training records")
    p_run.add_argument("--runs", type=Path, default=Path("runs"), help="where the run directories go")
    args = parser.parse_args(argv)
    study = load_study(args.study)
    if args.command == "run":
        import torch

        torch.set_num_threads(1)
        names = [c.strip() for c in args.candidates.split(",")] if args.candidates else list(study["candidates"])
        for name in names:
            train_config(study, name, args.runs)  # every name checked before the first run
        run(study, names, args.runs, args.records)
        return
    text = table(study, args.records)
    print(text, end="")
    if args.out:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
