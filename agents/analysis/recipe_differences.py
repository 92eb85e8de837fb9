"""Do two recipes' test results differ beyond seed and scenario noise? A paired, two-level bootstrap.

Reads the per-episode CSVs ``agents.evaluate`` writes (one per training run) for a reference group
and any number of other groups, and prints (or writes) one markdown row per group: its pooled
success, pedestrian-collision and timeout rates, and the difference from the reference with a 95 %
percentile interval. An interval that contains 0 means the split cannot tell the two apart.

    python -m agents.analysis.recipe_differences \\
        "headline=results/agents/ppo2rs_pcg_cached_s*_eval-pcg_test_offsets.csv" \\
        "goal 30=results/agents/ppo2g30_pcg_cached_s*_eval-pcg_test_offsets.csv" \\
        --out results/agents/recipe_differences_test_offsets.md

Bootstrap (each draw): the scenarios (cars) are resampled with replacement, the same draw for every
group (paired: the groups ran the same episodes), all start offsets of a drawn car together (they
share a car and a goal, so they are not independent); and each group's runs (training seeds) are
resampled with replacement, so that seed spread counts too. Every group must hold the same episodes.
On test results this is a reporting tool and must never choose a recipe; the split is read from the
result JSON ``agents.evaluate`` writes beside each CSV and named in the output.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agents.analysis.episodes import parse_groups, print_and_write, read_outcomes, runs_sentence
from agents.errors import ArgumentParser, UserError, command

#: rate name -> the outcomes it counts
RATES = {"success": ("success",), "collision": ("collision",), "timeout": ("timeout",)}


def outcome_indicators(paths: list[str], keys: list[tuple[int, str]] | None = None):
    """Episode keys (sorted) and ``{rate: (runs, episodes) bool}`` for one group of result CSVs.

    ``keys``: the episodes every file must hold (default: those of the first file)."""
    runs = [read_outcomes(p) for p in paths]
    if keys is None:
        keys = sorted(runs[0])
    for path, run in zip(paths, runs, strict=True):
        if sorted(run) != keys:
            missing, extra = sorted(set(keys) - set(run)), sorted(set(run) - set(keys))
            raise UserError(f"{path}: holds other episodes than the reference group's first file (missing "
                             f"{missing[:5]}, extra {extra[:5]}); compare results of the same protocol and split")
    flags = {name: np.array([[run[k] in outcomes for k in keys] for run in runs]) for name, outcomes in RATES.items()}
    return keys, flags


#: what each bootstrap draw resamples: scenarios and runs (the default), or one of them alone
RESAMPLE = ("both", "scenarios", "runs")


def bootstrap_rates(groups: list[dict[str, np.ndarray]], scenario_of: np.ndarray, draws: int = 10_000,
                    seed: int = 0, resample: str = "both") -> list[dict[str, np.ndarray]]:
    """Bootstrap replicates of every group's pooled rates: ``[{rate: (draws,)}, ...]``, one per group.

    groups: ``[{rate: (runs, episodes) bool}, ...]`` over the same episodes; scenario_of:
    ``(episodes,)`` int, the scenario of each episode (the unit of resampling). One scenario draw
    serves every group (paired); each group's runs are redrawn on their own. ``resample``
    "scenarios" or "runs" keeps the other level fixed, to show which one the width comes from."""
    if resample not in RESAMPLE:
        raise ValueError(f"resample {resample!r}: expected one of {RESAMPLE}")
    rng = np.random.default_rng(seed)
    _, cluster = np.unique(scenario_of, return_inverse=True)
    n_clusters = int(cluster.max()) + 1
    # (draws, scenarios) multiplicities -> (draws, episodes) weights, shared by all groups
    weights = rng.multinomial(n_clusters, np.full(n_clusters, 1.0 / n_clusters), size=draws)[:, cluster].astype(float)
    # each mode draws both levels and discards the one it keeps fixed, so that a level's draws are
    # the same in every mode (--resample scenarios uses exactly the scenario draws of "both")
    if resample == "runs":
        weights = np.ones_like(weights)
    total = weights.sum(axis=1)
    replicates = []
    for flags in groups:
        n_runs = len(flags["success"])
        picks = rng.integers(n_runs, size=(draws, n_runs))  # the same resampled runs for every rate
        if resample == "scenarios":
            picks = np.broadcast_to(np.arange(n_runs), (draws, n_runs))
        replicates.append({name: (weights * flags[name][picks].mean(axis=1)).sum(axis=1) / total for name in RATES})
    return replicates


#: what the output says of the split its episodes come from
SPLIT_SENTENCE = {"test": "The test split is read for reporting only; no recipe was chosen by it.",
                  "validation": "Episodes of the validation split.",
                  None: "The split is not recorded (no result JSON beside the CSVs)."}


def split_of(groups: dict[str, list[str]]) -> str | None:
    """The split of every CSV's episodes, from the result JSON beside it (``None`` if no JSON is there);
    CSVs of different splits are an error, since their episodes cannot be paired."""
    splits = {}
    for path in (p for paths in groups.values() for p in paths):
        beside = Path(path).with_suffix(".json")
        if beside.is_file():
            from agents.evaluate import load_result

            protocol = load_result(beside)["protocol"]
            if "split" not in protocol:
                raise UserError(f"{beside}: not a result file of agents.evaluate (its protocol names no split)")
            splits[path] = protocol["split"]
    found = sorted(set(splits.values()))
    if len(found) > 1:
        raise UserError("the CSVs hold episodes of different splits ("
                         + "; ".join(f"{Path(p).name}: {s}" for p, s in splits.items()) + ")")
    if found and len(splits) < sum(map(len, groups.values())):
        missing = [p for paths in groups.values() for p in paths if p not in splits]
        raise UserError(f"{missing[0]}: no result JSON beside it, while others have one (split {found[0]})")
    return found[0] if found else None


def _interval(values: np.ndarray, signed: bool = False) -> str:
    """The 95 % percentile interval of bootstrap replicates, as a table cell's ``[low, high]``."""
    low, high = np.percentile(values, [2.5, 97.5])
    return f"[{low:+.3f}, {high:+.3f}]" if signed else f"[{low:.3f}, {high:.3f}]"


def differences_table(groups: dict[str, list[str]], draws: int = 10_000, seed: int = 0, resample: str = "both") -> str:
    """Markdown table: the first group is the reference, every other group against it."""
    labels = list(groups)
    keys, first = outcome_indicators(groups[labels[0]])
    flags = [first] + [outcome_indicators(groups[label], keys)[1] for label in labels[1:]]
    replicates = bootstrap_rates(flags, np.array([k[0] for k in keys]), draws, seed, resample)
    head = ("| group (runs) | episodes per run | " + " | ".join(f"{name} [95 %]" for name in RATES) + " | "
            + " | ".join(f"{name} difference [95 %]" for name in RATES) + " |")
    lines = [head, "|" + "---|" * (2 + 2 * len(RATES))]
    for i, label in enumerate(labels):
        rates = [f"{flags[i][name].mean():.3f} {_interval(replicates[i][name])}" for name in RATES]
        if i == 0:
            diffs = ["reference"] * len(RATES)
        else:
            diffs = [
                f"{flags[i][name].mean() - first[name].mean():+.3f} "
                f"{_interval(replicates[i][name] - replicates[0][name], signed=True)}"
                for name in RATES
            ]
        lines.append(f"| {label} ({len(groups[label])}) | {len(keys)} | " + " | ".join(rates + diffs) + " |")
    return "\n".join(lines) + "\n"


@command
def main(argv=None) -> str:
    parser = ArgumentParser(
        prog="python -m agents.analysis.recipe_differences",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "groups",
        nargs="+",
        metavar="LABEL=GLOB",
        help="a label and a glob of episode CSVs (one per run); the first group is the reference",
    )
    parser.add_argument("--draws", type=int, default=10_000, help="bootstrap draws (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument(
        "--resample",
        choices=RESAMPLE,
        default="both",
        help="resample scenarios and runs (default), or only one of the two levels",
    )
    parser.add_argument("--out", default=None, help="markdown file to write (atomically)")
    args = parser.parse_args(argv)
    groups = parse_groups(args.groups)
    if len(groups) < 2:
        raise UserError("give a reference group and at least one group to compare with it")
    split = split_of(groups)
    how = {
        "both": "two levels: scenarios resampled with all their start offsets, the same draw for every group; runs "
        "resampled within each group",
        "scenarios": "scenarios resampled with all their start offsets, the same draw for every group; runs fixed",
        "runs": "runs resampled within each group; scenarios fixed",
    }[args.resample]
    text = (
        f"Pooled rates over each group's runs and the difference from the reference ({args.draws} draws of a "
        f"paired bootstrap, numpy seed {args.seed}: {how}; 95 % percentile intervals). "
        + SPLIT_SENTENCE.get(split, f"Episodes of the {split} split.")
        + " Runs: "
        + runs_sentence(groups)
        + ".\n\n"
        + differences_table(groups, args.draws, args.seed, args.resample)
    )
    return print_and_write(text, args.out)


if __name__ == "__main__":
    main()
