"""The driving study's recipe list: which named recipe each group of runs was trained with.

A run is named ``<prefix><training forecaster>_s<seed>`` (``runs/`` and ``results/agents/``); the
prefix says which recipe (``agents/recipes/<recipe>.json``) it was trained with, and ``label`` is the
recipe's row label in the generated driving tables. ``summary`` is the stem of the across-seed summary
``driving_study.sh`` writes for it.

    python -m studies.driving.recipes prefix off-path          # -> ppo2path_
    python -m studies.driving.recipes labels                   # prefix|label lines, for driving_tables.sh
    python -m studies.driving.recipes tested-forecaster runs/ppo2path_none_s0    # -> none
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

from agents.errors import ArgumentParser, UserError, command, did_you_mean

#: the headline recipe's parts, as the table labels spell them
HEADLINE_LABEL = "closest-approach columns, no forecast-collision reward, random start frames"
OFF_PATH = "off-path penalty (0.5 per m beyond 2 m of the recorded path)"


@dataclass(frozen=True)
class StudyRecipe:
    prefix: str
    recipe: str
    label: str
    summary: str


def _entry(prefix: str, recipe: str, label: str, summary: str | None = None) -> StudyRecipe:
    return StudyRecipe(prefix, recipe, label, summary or f"driving_study_{prefix[:-1]}")


#: in the order of the generated tables' rows
STUDY_RECIPES: tuple[StudyRecipe, ...] = (
    _entry(
        "ppo2pathsrgm25_",
        "off-path-reverse-limit-goal-margin",
        f"{HEADLINE_LABEL}, {OFF_PATH}, reversing at most 5 km/h, 0.25 m goal margin in training",
    ),
    _entry("ppo2path_", "off-path", f"{HEADLINE_LABEL}, {OFF_PATH} in training"),
    _entry("ppo2cov_", "forecast-covariance", f"{HEADLINE_LABEL}, forecast covariance in the observation"),
    _entry("ppo2ent_", "entropy-0.01", f"{HEADLINE_LABEL}, entropy coefficient 0.01 (the PPO sweep's setting)"),
    _entry("ppo2pos_", "plaza-position", f"{HEADLINE_LABEL}, plaza-position ego entries"),
    _entry("ppo2g30ga_", "goal-arc-goal-30", f"{HEADLINE_LABEL}, goal-arc ego entries, goal reward 30"),
    _entry("ppo2ga_", "goal-arc", f"{HEADLINE_LABEL}, goal-arc ego entries"),
    _entry("ppo2g30_", "goal-30", f"{HEADLINE_LABEL}, goal reward 30"),
    _entry("ppo2t3_", "terminal-x3", f"{HEADLINE_LABEL}, terminal rewards x3 (goal 30, collisions and leaving -60)"),
    _entry("ppo2nrgm25_", "no-reverse-goal-margin", f"{HEADLINE_LABEL}, no reversing, 0.25 m goal margin"),
    _entry("ppo2nr_", "no-reverse", f"{HEADLINE_LABEL}, no reversing"),
    _entry("ppo2sr_", "reverse-limit", f"{HEADLINE_LABEL}, reversing at most 5 km/h"),
    _entry(
        "ppo2srgm25_", "reverse-limit-goal-margin", f"{HEADLINE_LABEL}, reversing at most 5 km/h, 0.25 m goal margin"
    ),
    _entry("ppo2gm_", "goal-margin-0.5", f"{HEADLINE_LABEL}, 0.5 m goal margin"),
    _entry("ppo2gm25_", "goal-margin-0.25", f"{HEADLINE_LABEL}, 0.25 m goal margin"),
    _entry("ppo2rs_", "headline-1.5m", HEADLINE_LABEL),
    _entry(
        "ppo2rs_retrained_",
        "headline-1.5m",
        f"{HEADLINE_LABEL}, seed 2 retrained on another machine (not one of the 5 seeds)",
    ),
    _entry("ppo2cpa_", "paper-reward", "closest-approach columns"),
    _entry("ppo2cpa_nofcpen_", "fixed-start", "closest-approach columns, no forecast-collision reward"),
    _entry("ppo2_", "plain", "no closest-approach columns", summary="driving_study"),
    _entry("ppo3m_", "plain-3m", "no closest-approach columns, 3 M steps"),
    _entry("ppo2rs_highway_", "headline-bicycle", f"highway-env bicycle ego (highway rules), {HEADLINE_LABEL}"),
    _entry(
        "ppo2_highway_",
        "plain-bicycle",
        "highway-env bicycle ego (highway rules), no closest-approach columns",
        summary="driving_study_highway",
    ),
    _entry("ppo10m_", "headline", f"{HEADLINE_LABEL}, 10 M steps on the batched env"),
    _entry("ppo40m_", "headline-40m", f"{HEADLINE_LABEL}, 40 M steps on the batched env"),
    _entry("ppo1500k_rp_", "reactive-replay",
           f"{HEADLINE_LABEL}, 1.5 M steps on the batched env, replayed pedestrians"),
    _entry("ppo1500k_yl_", "reactive-yield", f"{HEADLINE_LABEL}, 1.5 M steps on the batched env, yielding pedestrians"),
    _entry("ppo1500k_sf_", "reactive-social-force",
           f"{HEADLINE_LABEL}, 1.5 M steps on the batched env, social-force pedestrians"),
)


def by_prefix(prefix: str) -> StudyRecipe:
    for entry in STUDY_RECIPES:
        if entry.prefix == prefix:
            return entry
    prefixes = [e.prefix for e in STUDY_RECIPES]
    raise UserError(
        f"prefix {prefix!r}: not in the study's recipe list; expected one of {', '.join(prefixes)}"
        + did_you_mean(prefix, prefixes)
    )


def by_recipe(recipe: str) -> StudyRecipe:
    """The study's (first) entry for ``recipe``."""
    for entry in STUDY_RECIPES:
        if entry.recipe == recipe:
            return entry
    recipes = sorted({e.recipe for e in STUDY_RECIPES})
    raise UserError(
        f"recipe {recipe!r}: the driving study has no runs of it; expected one of {', '.join(recipes)}"
        + did_you_mean(recipe, recipes)
    )


def tested_forecaster(run_dir: str | Path) -> str:
    """The forecaster a run is tested with: its training forecaster's evaluation forecaster
    (``sharedspace_env.forecasters.evaluation_forecaster``: ``pcg`` for ``pcg_cached``)."""
    from agents.config import TrainConfig, forecaster_name
    from sharedspace_env.forecasters import DEFAULT_FORECASTER, evaluation_forecaster

    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise UserError(f"{run_dir}: no config.json (not a run directory of agents.train)")
    name = forecaster_name(TrainConfig.load(path).env_config.get("forecaster")) or DEFAULT_FORECASTER
    return evaluation_forecaster(name)


def job_file(recipe: str, jobs: str, prefix: str | None = None, steps: int | None = None, env_extra: str = "",
             train_flags: str = "", evaluate: bool = True) -> dict:
    """The job file (:mod:`agents.jobs`) of a study group: ``jobs`` as ``"forecaster:seed ..."`` pairs, each
    run ``runs/<prefix><forecaster>_s<seed>`` of ``recipe`` trained with that forecaster (plus the
    ``env_extra`` entries, a JSON object's inside such as ``'"goal_margin": 0.5'``, and the ``train_flags``),
    its record in ``results/agents/training`` and, with ``evaluate``, its test results in ``results/agents``
    (both protocols, tested with the forecaster its training one stands for and with the training one)."""
    import shlex

    prefix = prefix or by_recipe(recipe).prefix
    try:
        extra = json.loads("{" + env_extra + "}")
    except json.JSONDecodeError as error:
        raise UserError(f"ENV_EXTRA {env_extra!r}: not the inside of a JSON object ({error})") from None
    out = []
    for pair in jobs.split():
        forecaster, _, seed = pair.partition(":")
        if not forecaster or not seed.isdigit():
            raise UserError(f"JOBS entry {pair!r}: expected forecaster:seed, e.g. pcg_cached:0")
        args = shlex.split(train_flags) + (["--total-timesteps", str(steps)] if steps else [])
        job = {"name": f"{prefix}{forecaster}_s{seed}", "recipe": recipe, "seed": int(seed),
               "run_dir": f"runs/{prefix}{forecaster}_s{seed}", "env_config": {"forecaster": forecaster, **extra},
               "args": args}
        if evaluate:
            job["evaluate"] = {"forecasters": "auto", "split": "test", "start_offsets": [5, 10, 15],
                               "out_dir": "results/agents"}
        out.append(job)
    return {"records": "results/agents/training", "jobs": out}


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m studies.driving.recipes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("prefix", help="the run-name prefix of a recipe").add_argument("recipe")
    sub.add_parser("summary", help="the across-seed summary's file stem of a prefix").add_argument("prefix")
    sub.add_parser("labels", help="prefix|label lines, in table order")
    sub.add_parser("tested-forecaster", help="the forecaster a run directory is tested with").add_argument("run")
    sub.add_parser("json", help="the whole list as JSON")
    p_jobs = sub.add_parser("jobs", help="the job file (agents.jobs) of a group of runs, to standard output")
    p_jobs.add_argument("--recipe", required=True)
    p_jobs.add_argument("--jobs", required=True, help='forecaster:seed pairs, e.g. "pcg_cached:0 none:1"')
    p_jobs.add_argument("--prefix", default=None, help="run-name prefix (default: the recipe's in the study list)")
    p_jobs.add_argument("--steps", type=int, default=None, help="total env steps (default: the recipe's)")
    p_jobs.add_argument("--env-extra", default="", help='more env-config entries, e.g. \'"goal_margin": 0.5\'')
    p_jobs.add_argument("--train-flags", default="", help='more agents.train flags, e.g. "--ent-coef 0.01"')
    p_jobs.add_argument("--no-evaluate", action="store_true", help="train and record only")
    args = parser.parse_args(argv)
    if args.command == "jobs":
        spec = job_file(args.recipe, args.jobs, args.prefix, args.steps, args.env_extra, args.train_flags,
                        evaluate=not args.no_evaluate)
        print(json.dumps(spec, indent=1))
        return
    if args.command == "prefix":
        print(by_recipe(args.recipe).prefix)
    elif args.command == "summary":
        print(by_prefix(args.prefix).summary)
    elif args.command == "labels":
        for entry in STUDY_RECIPES:
            print(f"{entry.prefix}|{entry.label}")
    elif args.command == "tested-forecaster":
        print(tested_forecaster(args.run))
    else:
        print(json.dumps([entry.__dict__ for entry in STUDY_RECIPES], indent=1))


if __name__ == "__main__":
    main()
