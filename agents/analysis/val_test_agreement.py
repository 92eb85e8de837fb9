"""Does the validation split rank the driving recipes the way the test split does?

Every recipe of the driving study was judged on validation (48 cars x start frames 5, 10, 15 =
144 episodes, the training forecaster); the test split was only read afterwards. This script puts
each run group's validation estimate beside its test success on the same seeds and measures the
agreement of the two rankings (Spearman's rho, with a permutation p-value):

- validation: the mean over each run's last 5 validation evaluations, mean over seeds (the
  "last 5 success" column of :mod:`agents.analysis.validation_summary`; no checkpoint selection in it);
- test: the larger protocol (58 test cars x start frames 5, 10, 15 = 174 episodes per seed) of the
  *selected* policy, with the training forecaster (as on validation) and, for PCG groups, with the
  online PCG of the headline; mean over the same seeds.

A validation table without seed ids (the older ``validation_summary.md``) lists seeds 0..n-1, the
order the driving study trains them in; the output says which seeds it used.

    python -m agents.analysis.val_test_agreement --validation results/agents/validation_summary.md \
        results/agents/validation_records.md --out results/agents/val_test_agreement.md
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from agents.analysis.tables import first_table
from agents.errors import ArgumentParser, UserError, command

HEADER = "| run group | seeds"
#: how a group name ends -> the forecaster its runs were trained (and validated) with
FORECASTERS = ("pcg_cached", "constant_velocity", "ground_truth", "none")
SEEDS_CELL = re.compile(r"^(?P<n>\d+)(?: \((?P<ids>[\d, ]+)\))?$")
VALUE_CELL = re.compile(r"^(?P<mean>\d+\.\d+)(?: ± \d+\.\d+)?$")


def read_validation(path: Path) -> dict[str, tuple[list[int], float]]:
    """``{group: (seed ids, last-5 validation success)}`` from a ``validation_summary.py`` table."""
    lines = first_table(path, HEADER)
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    try:
        column = next(i for i, c in enumerate(header) if c.startswith("last ") and c.endswith(" success"))
    except StopIteration:
        raise UserError(f"{path}: the table has no 'last N success' column (columns: {header})") from None
    out = {}
    for row_number, line in enumerate(lines[2:], start=3):
        cells = [c.strip() for c in line.strip("|").split("|")]
        seeds = SEEDS_CELL.match(cells[1]) if len(cells) > column else None
        value = VALUE_CELL.match(cells[column]) if len(cells) > column else None
        if seeds is None or value is None:
            raise UserError(f"{path}: table row {row_number} ({cells[0]!r}): expected a seeds cell like '3' or "
                             f"'2 (3, 4)' and a '{header[column]}' cell like '0.959 ± 0.006'")
        ids = [int(s) for s in seeds["ids"].split(",")] if seeds["ids"] else list(range(int(seeds["n"])))
        out[cells[0]] = (ids, float(value["mean"]))
    return out


def forecaster_of(group: str) -> str | None:
    return next((fc for fc in FORECASTERS if group.endswith("_" + fc)), None)


def mean_test_success(results: Path, group: str, seeds: list[int], eval_forecaster: str) -> float | None:
    """Mean over ``seeds`` of the larger-protocol test success rate, or None if a seed has no result."""
    rates = []
    for seed in seeds:
        path = results / f"{group}_s{seed}_eval-{eval_forecaster}_test_offsets.json"
        if not path.is_file():
            return None
        try:
            from agents.evaluate import load_result

            rates.append(float(load_result(path)["table"]["success"]["rate"]))
        except (KeyError, TypeError, ValueError) as error:
            raise UserError(f"{path}: not a result file of agents.evaluate (no success rate: {error})") from None
    return float(np.mean(rates))


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties given their mean rank."""
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    for value in np.unique(x):
        tied = x == value
        r[tied] = r[tied].mean()
    return r


def spearman(x: np.ndarray, y: np.ndarray, permutations: int = 10000, seed: int = 0) -> tuple[float, float]:
    """Spearman's rho of ``x`` and ``y`` (n,) and its two-sided permutation p-value."""
    rx, ry = ranks(np.asarray(x, float)), ranks(np.asarray(y, float))
    if np.ptp(rx) == 0 or np.ptp(ry) == 0:  # a constant ranking has no correlation
        return float("nan"), 1.0
    rx, ry = (rx - rx.mean()) / np.linalg.norm(rx - rx.mean()), (ry - ry.mean()) / np.linalg.norm(ry - ry.mean())
    rho = float(rx @ ry)
    shuffled = np.random.default_rng(seed).permuted(np.tile(ry, (permutations, 1)), axis=1) @ rx  # (permutations,)
    return rho, float((1 + np.sum(np.abs(shuffled) >= abs(rho) - 1e-12)) / (permutations + 1))


def agreement_markdown(validation: dict[str, tuple[list[int], float]], results: Path, sources: list[Path]) -> str:
    """The markdown report: one row per group with test results for all its seeds, then the rank agreements.

    ``validation``: ``{group: (seed ids, last-5 validation success)}``; ``sources``: where it was read (named in
    the text). Groups without a test result for every seed with their training forecaster are listed apart."""
    rows, skipped = [], []
    for group, (seeds, val) in sorted(validation.items(), key=lambda item: -item[1][1]):
        fc = forecaster_of(group)
        same = mean_test_success(results, group, seeds, fc) if fc else None
        if same is None:
            skipped.append(group)
            continue
        from sharedspace_env.forecasters import evaluation_forecaster

        evaluated_with = evaluation_forecaster(fc)
        online = mean_test_success(results, group, seeds, evaluated_with) if evaluated_with != fc else None
        rows.append((group, seeds, val, same, online))
    if len(rows) < 3:
        raise UserError(f"{results}: test results for only {len(rows)} of the validation groups; need at least 3")
    val = np.array([r[2] for r in rows])
    lines = [
        "Validation (last 5 evaluations, 144 episodes each, training forecaster) against test (larger protocol, "
        "174 episodes per seed, the selected policy) for the same seeds, from "
        + ", ".join(map(str, sources))
        + f" and the result files in {results}. Sorted by validation.",
        "",
        "| run group | seeds | validation last 5 success | test success, training forecaster "
        "| test success, online PCG |",
        "|---|---|---|---|---|",
    ]
    for group, seeds, v, test, online in rows:
        lines.append(
            f"| {group} | {', '.join(map(str, seeds))} | {v:.3f} | {test:.3f} | "
            f"{'-' if online is None else f'{online:.3f}'} |"
        )
    same = np.array([r[3] for r in rows])
    agreement = [("validation vs test, training forecaster", val, same)]
    top = len(rows) // 2  # the contenders: does validation still order the better half?
    if top >= 3:
        agreement.append(("the same, top half by validation", val[:top], same[:top]))
    pcg = [r for r in rows if r[4] is not None]
    if len(pcg) >= 3:
        agreement.append(
            (
                "validation vs test with online PCG, PCG groups",
                np.array([r[2] for r in pcg]),
                np.array([r[4] for r in pcg]),
            )
        )
    lines += [
        "",
        "| agreement of the rankings | groups | Spearman rho | permutation p (10,000, two-sided) |",
        "|---|---|---|---|",
    ]
    for label, x, y in agreement:
        rho, p = spearman(x, y)
        lines.append(f"| {label} | {len(x)} | {rho:+.2f} | {p:.4f} |")
    lines.append("")
    best = rows[0]
    test_rank = int(np.sum(same > best[3]) + 1)  # 1 + groups with a strictly higher test success
    lines.append(
        f"- Validation's first, {best[0]} ({best[2]:.3f}), is test rank {test_rank} of {len(rows)} "
        f"({best[3]:.3f}); the gap validation - test, mean over groups: {np.mean(val - same):+.3f} "
        f"(test below validation in {int(np.sum(same < val))} of {len(rows)})."
    )
    if skipped:
        lines.append(
            f"- Not compared (no test result for every seed with the training forecaster): {', '.join(skipped)}."
        )
    return "\n".join(lines) + "\n"


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m agents.analysis.val_test_agreement",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--validation",
        nargs="+",
        type=Path,
        required=True,
        help="validation tables of agents.analysis.validation_summary; a later one wins for a group in two",
    )
    parser.add_argument(
        "--results", default=Path("results/agents"), type=Path, help="directory of agents.evaluate results"
    )
    parser.add_argument("--out", default=None, help="also write the table to this markdown file")
    args = parser.parse_args(argv)
    validation: dict[str, tuple[list[int], float]] = {}
    for path in args.validation:
        validation.update(read_validation(path))
    text = agreement_markdown(validation, args.results, args.validation)
    print(text, end="")
    if args.out:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
