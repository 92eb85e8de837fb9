"""The per-episode CSVs ``agents.evaluate`` writes (one per evaluated run), and groups of them.

A group is given on the command line as ``LABEL=GLOB`` (one CSV per run, e.g. one per training seed):
``"headline=results/agents/ppo2rs_pcg_cached_s*_eval-pcg_test.csv"``.
"""

from __future__ import annotations

import csv
import glob
from pathlib import Path

from agents.errors import UserError
from sharedspace_env.scenarios import HISTORY_FRAMES

#: the paper protocol's start frame (the ego takes over at the car's 6th recorded frame); its episodes
#: have an empty ``start_offset`` in the CSVs
PAPER_START_FRAME = HISTORY_FRAMES - 1
#: failure outcome -> its letter in the tables (c pedestrian collision, v vehicle collision, t timeout,
#: o out of bounds, x ended for no named reason: agents.evaluate's outcome "other")
OUTCOME_LETTERS = {"collision": "c", "vehicle_collision": "v", "timeout": "t", "out_of_bounds": "o", "other": "x"}
REQUIRED_COLUMNS = ("scenario_id", "start_offset", "outcome")


def read_outcomes(path: str) -> dict[tuple[int, str], str]:
    """``{(scenario id, start offset): outcome}`` of every episode of one result CSV (the offset is
    ``""`` for the paper's protocol); errors name the file and line."""
    try:
        handle = open(path, newline="")
    except OSError as exc:
        raise UserError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    with handle as f:
        reader = csv.DictReader(f)
        missing = [c for c in REQUIRED_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise UserError(f"{path}: not an agents.evaluate episode CSV (missing columns {missing})")
        outcomes = {}
        for line, row in enumerate(reader, start=2):
            try:
                key = (int(row["scenario_id"]), row["start_offset"] or "")
            except ValueError:
                raise UserError(f"{path}, line {line}: scenario_id {row['scenario_id']!r} is not an integer") from None
            if row["outcome"] != "success" and row["outcome"] not in OUTCOME_LETTERS:
                raise UserError(f"{path}, line {line}: unknown outcome {row['outcome']!r}; "
                                f"expected success or one of {sorted(OUTCOME_LETTERS)}")
            outcomes[key] = row["outcome"]
    return outcomes


def parse_groups(specs: list[str]) -> dict[str, list[str]]:
    """``["LABEL=GLOB", ...]`` -> ``{label: [matching paths, sorted]}``; errors name the bad spec."""
    groups: dict[str, list[str]] = {}
    for spec in specs:
        label, sep, pattern = spec.partition("=")
        if not sep or not label or not pattern:
            raise UserError(f"group {spec!r}: expected LABEL=GLOB")
        paths = sorted(glob.glob(pattern))
        if not paths:
            raise UserError(f"group {label!r}: no file matches {pattern!r}")
        groups[label] = paths
    return groups


def runs_sentence(groups: dict[str, list[str]]) -> str:
    """``"label: file, file; label: file"``: every input file of a table, by name."""
    return "; ".join(f"{label}: {', '.join(Path(p).name for p in paths)}" for label, paths in groups.items())


def print_and_write(text: str, out: str | Path | None) -> str:
    """Print ``text`` and, if ``out`` is given, write it there atomically; return it."""
    if out:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(Path(out), text)
    print(text, end="")
    return text
