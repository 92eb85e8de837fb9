"""Which scenarios trained policies fail, and how often, across seeds and recipes.

Reads the per-episode CSVs ``agents.evaluate`` writes and prints (or writes) one markdown row per
scenario (and start offset) that at least one run failed: per group of runs, how many of its runs
failed it and how (c = pedestrian collision, v = vehicle collision, t = timeout, o = out of bounds,
x = ended for no named reason: ``agents.evaluate``'s outcome ``other``).
A scenario failed by most runs of every recipe is a property of the scenario, not of a recipe.

    python -m agents.analysis.failed_scenarios \\
        "headline=results/agents/ppo2rs_pcg_cached_s*_eval-pcg_test.csv" \\
        "no reversing=results/agents/ppo2nr_pcg_cached_s*_eval-pcg_test.csv" \\
        --out results/agents/failed_scenarios_test.md
"""

from __future__ import annotations

import argparse
from collections import Counter

from agents.analysis.episodes import (
    OUTCOME_LETTERS,
    PAPER_START_FRAME,
    parse_groups,
    print_and_write,
    read_outcomes,
    runs_sentence,
)
from agents.errors import ArgumentParser, command


def read_failures(path: str) -> dict[tuple[int, str], str]:
    """``{(scenario id, start offset): outcome}`` of the failed episodes of one result CSV."""
    return {key: outcome for key, outcome in read_outcomes(path).items() if outcome != "success"}


def failure_table(groups: dict[str, list[str]]) -> str:
    """Markdown table over groups ``{label: [csv path, ...]}``, most-failed scenarios first."""
    counts: dict[str, dict[tuple[int, str], Counter]] = {}
    for label, paths in groups.items():
        counts[label] = {}
        for path in paths:
            for key, outcome in read_failures(path).items():
                counts[label].setdefault(key, Counter())[OUTCOME_LETTERS[outcome]] += 1
    totals = Counter()
    for per_key in counts.values():
        for key, c in per_key.items():
            totals[key] += sum(c.values())
    keys = sorted(totals, key=lambda k: (-totals[k], k))
    head = (
        "| scenario | start frame | "
        + " | ".join(f"{label} ({len(groups[label])} runs)" for label in groups)
        + " | runs failing |"
    )
    lines = [head, "|" + "---|" * (len(groups) + 3)]
    for key in keys:
        cells = []
        for label in groups:
            c = counts[label].get(key, Counter())
            n = sum(c.values())
            cells.append(f"{n} ({''.join(letter * c[letter] for letter in OUTCOME_LETTERS.values())})" if n else "0")
        lines.append(
            f"| {key[0]} | {key[1] or PAPER_START_FRAME} | "
            + " | ".join(cells)
            + f" | {totals[key]} of {sum(map(len, groups.values()))} |"
        )
    return "\n".join(lines) + "\n"


@command
def main(argv=None) -> str:
    parser = ArgumentParser(
        prog="python -m agents.analysis.failed_scenarios",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "groups",
        nargs="+",
        metavar="LABEL=GLOB",
        help="a label and a glob of episode CSVs (one per run), "
        "e.g. 'pcg=results/agents/ppo2rs_pcg_cached_s*_eval-pcg_test.csv'",
    )
    parser.add_argument("--out", default=None, help="markdown file to write (atomically)")
    args = parser.parse_args(argv)
    groups = parse_groups(args.groups)
    table = (
        "Failed episodes per scenario (c = pedestrian collision, v = vehicle collision, t = timeout, "
        f"o = out of bounds, x = other); start frame {PAPER_START_FRAME} is the paper's protocol. Runs: "
        + runs_sentence(groups)
        + ".\n\n"
        + failure_table(groups)
    )
    return print_and_write(table, args.out)


if __name__ == "__main__":
    main()
