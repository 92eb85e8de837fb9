"""The longer-training runs in one table, and the driving study's budget rule applied to them.

    python -m studies.driving.longer_training --out results/agents/longer_training.md

One row per finished run of the ``headline`` recipe at 10 M and 40 M env steps (the training records
``results/agents/training/ppo10m_*_s<seed>.json`` and ``ppo40m_*``; a run still training has no record
and is not listed): env steps, wall time over all its sessions, env steps per wall-second, the
checkpoint it kept (best validation success), the mean validation success of its last 10 evaluations,
and its test outcomes on both protocols (counts of success / collision / timeout, from the result files
its job wrote: ``<run>_eval-<forecaster>_test.json`` and ``..._test_offsets.json``; PCG runs are tested
with the online ``pcg``). One row per group follows its seeds: the pooled counts. A record
``<run>_rerun.json`` is the same job run again (another machine, a timing check): it is listed after
its group, neither pooled nor counted by the rule.

**The budget rule** (``docs/driving_study.md``, fixed before any 40 M-step result was read): the
statistic is a run's mean validation success over its last 10 evaluations, averaged over the group's
seeds; 40 M steps win only if theirs is at least ``MARGIN`` above the 10 M-step runs', else the cheaper
10 M steps are the budget. With seeds still missing, the statistic is bounded by giving them success 0
and 1; the verdict is final when both bounds give the same one. The test split plays no part.
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.errors import ArgumentParser, UserError, command

RUN = re.compile(r"^(?P<group>ppo(?P<budget>\d+)m_(?P<forecaster>.+))_s(?P<seed>\d+)(?P<rerun>_rerun)?$")
LAST = 10  #: evaluations at the end of a run that the rule averages
MARGIN = 0.010  #: how much higher the 40 M-step statistic must be (one to two of 144 validation episodes)
PLANNED_SEEDS = 3
FORECASTER_ORDER = ("pcg_cached", "ground_truth", "constant_velocity", "none")
HEADER = ("| run | env steps | wall time h | env steps / s | kept checkpoint at | validation success, last 10 "
          "evaluations | test, paper protocol: success / collision / timeout | test, larger protocol: success / "
          "collision / timeout |")


@dataclass
class Run:
    """One finished training run: its record's numbers and its two test results (counts, or None if missing)."""

    name: str
    group: str
    forecaster: str  # the training forecaster
    budget_m: int
    seed: int
    steps: int
    wall_time_s: float
    kept_at: int
    last_success: float
    paper: tuple[int, int, int, int] | None  # success, collision, timeout, episodes
    larger: tuple[int, int, int, int] | None
    rerun: bool = False  # the same job run again (``<run>_rerun``): listed, neither pooled nor in the rule

    @property
    def forecaster_order(self) -> int:
        """PCG first, then the study's other forecasters in the paper's order."""
        return FORECASTER_ORDER.index(self.forecaster) if self.forecaster in FORECASTER_ORDER else len(FORECASTER_ORDER)


def last_success(history: list[dict], last: int = LAST) -> float:
    """Mean validation success rate of the last ``last`` evaluations of a validation history."""
    if not history:
        raise UserError("an empty validation history has no last evaluations")
    return float(np.mean([h["success_rate"] for h in history[-last:]]))


def _counts(path: Path) -> tuple[int, int, int, int] | None:
    if not path.is_file():
        return None
    from agents.evaluate import load_result

    table = load_result(path)["table"]
    try:
        return (table["success"]["count"], table["collision"]["count"], table["timeout"]["count"],
                table["episodes"])
    except (KeyError, TypeError) as error:
        raise UserError(f"{path}: its table lacks success / collision / timeout counts ({error})") from None


def load_runs(records: Path, results: Path) -> list[Run]:
    """Every ``ppo<N>m_<forecaster>_s<seed>.json`` record under ``records``, with its test results."""
    from sharedspace_env.forecasters import evaluation_forecaster

    runs = []
    for path in sorted(records.glob("ppo*m_*_s*.json")):
        match = RUN.match(path.stem)
        if match is None:
            continue
        try:
            record = json.loads(path.read_text())
            history = record["selection"]["history"]
            kept_at = record["selection"]["best"]["num_timesteps"]
            time = record["training_time"]
            steps, wall = int(time["num_timesteps"]), float(time["total_wall_time_s"])
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
            raise UserError(f"{path}: not a training record of agents.analysis.training_record ({error})") from None
        tested = evaluation_forecaster(match["forecaster"])
        stem = results / f"{path.stem}_eval-{tested}_test"
        runs.append(Run(path.stem, match["group"], match["forecaster"], int(match["budget"]), int(match["seed"]),
                        steps, wall, kept_at, last_success(history),
                        _counts(Path(f"{stem}.json")), _counts(Path(f"{stem}_offsets.json")),
                        rerun=bool(match["rerun"])))
    return runs


def _cell(counts: list[tuple[int, int, int, int] | None]) -> str:
    if any(c is None for c in counts):
        return "not evaluated"
    s, c, t, n = (sum(x[i] for x in counts) for i in range(4))
    return f"{s} / {c} / {t} of {n}"


def table_lines(runs: list[Run]) -> list[str]:
    """The markdown table: each group's runs by seed, the group's pooled row, then its reruns (not pooled)."""
    lines = [HEADER, "|---|---|---|---|---|---|---|---|"]
    groups: dict[str, list[Run]] = {}
    for run in sorted(runs, key=lambda r: (r.forecaster_order, r.budget_m, r.seed)):
        groups.setdefault(run.group, []).append(run)

    def row(r: Run, label: str) -> str:
        return (f"| {label} | {r.steps:,} | {r.wall_time_s / 3600:.2f} | {r.steps / r.wall_time_s:,.0f} "
                f"| {r.kept_at / 1e6:.1f} M | {r.last_success:.3f} | {_cell([r.paper])} | {_cell([r.larger])} |")

    for group, everyone in groups.items():
        members = [r for r in everyone if not r.rerun]
        lines.extend(row(r, r.name) for r in members)
        if members:
            stats = [r.last_success for r in members]
            steps, wall = sum(r.steps for r in members), sum(r.wall_time_s for r in members)
            lines.append(f"| **{group}** ({len(members)} of {PLANNED_SEEDS} planned seeds) | | {wall / 3600:.2f} "
                         f"| {steps / wall:,.0f} | | {np.mean(stats):.3f} ± {np.std(stats):.3f} "
                         f"| {_cell([r.paper for r in members])} | {_cell([r.larger for r in members])} |")
        lines.extend(row(r, f"{r.name} (seed {r.seed} run again, not pooled)") for r in everyone if r.rerun)
    return lines


def _bounds(stats: list[float], planned: int = PLANNED_SEEDS) -> tuple[float, float]:
    """(lowest, highest) group statistic: the missing seeds at success 0 and at 1."""
    missing = max(planned - len(stats), 0)
    return sum(stats) / (len(stats) + missing), (sum(stats) + missing) / (len(stats) + missing)


def budget_verdict(runs: list[Run], forecaster: str = "pcg_cached", margin: float = MARGIN) -> str:
    """The rule's statistic for 10 M and 40 M steps with ``forecaster`` and which budget it picks."""
    stats = {budget: [r.last_success for r in runs
                      if r.budget_m == budget and r.forecaster == forecaster and not r.rerun]
             for budget in (10, 40)}
    if not stats[10]:
        return "The budget rule needs at least one finished 10 M-step run."
    (lo10, hi10), (lo40, hi40) = _bounds(stats[10]), _bounds(stats[40])

    def described(budget: int, lo: float, hi: float) -> str:
        n = len(stats[budget])
        seen = f"{np.mean(stats[budget]):.3f} over {n} of {PLANNED_SEEDS} seeds" if n else f"no seed of {PLANNED_SEEDS}"
        return seen + ("" if lo == hi else f" (between {lo:.3f} and {hi:.3f} whatever the missing seeds score)")

    if lo40 >= hi10 + margin:
        verdict, final = "40 M steps", True
    elif hi40 < lo10 + margin:
        verdict, final = "10 M steps", True
    else:
        verdict, final = ("40 M steps" if lo40 >= lo10 + margin else "10 M steps"), False
    return (f"Budget rule: mean validation success of each run's last {LAST} evaluations, averaged over seeds. "
            f"10 M steps: {described(10, lo10, hi10)}. 40 M steps: {described(40, lo40, hi40)}. 40 M steps win "
            f"only at {margin:.3f} or more above 10 M steps. The budget is **{verdict}**"
            + (": no result of the missing seeds can change it." if final else
               ", so far: the missing seeds can still change it."))


@command
def main(argv=None) -> None:
    parser = ArgumentParser(prog="python -m studies.driving.longer_training", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--records", type=Path, default=Path("results/agents/training"), help="training records")
    parser.add_argument("--results", type=Path, default=Path("results/agents"), help="the runs' test result files")
    parser.add_argument("--out", type=Path, default=None, help="also write the table and the verdict here")
    args = parser.parse_args(argv)
    runs = load_runs(args.records, args.results)
    if not runs:
        raise UserError(f"{args.records}: no training record ppo<N>m_<forecaster>_s<seed>.json")
    text = "\n".join([
        "Finished runs of the `headline` recipe at 10 M and 40 M env steps (training records and their test results; "
        "tested with the online `pcg` when trained with `pcg_cached`). Wall time over all of a run's sessions; "
        "paper protocol = the 58 test scenarios, larger = from start frames 5, 10 and 15 (174).",
        "",
        *table_lines(runs),
        "",
        budget_verdict(runs),
    ]) + "\n"
    print(text, end="")
    if args.out:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
