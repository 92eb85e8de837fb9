"""The generated tables of the README and the driving report, and where each comes from.

    python -m studies.driving.tables README.md docs/driving_study.md docs/predictor_study.md # after the table scripts

Every table in those documents whose header row starts like a key of :data:`SOURCES` is replaced by
the source's table (:func:`agents.analysis.tables.splice`); a test checks that the committed documents
equal their spliced selves, so a table edited by hand, or results regenerated without this command, fail.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.analysis.tables import Source, splice_files
from agents.errors import ArgumentParser, command

ROOT = Path(__file__).resolve().parents[2]


def recipe_table_lines() -> list[str]:
    """The recipe table generated from the shipped recipe files (``agents/recipes/``)."""
    from agents.recipes import recipe_table

    return recipe_table().splitlines()


#: header-row start -> the generated file (relative to the project root) or function its table comes from
SOURCES: dict[str, Source] = {
    "| policy | seeds | episodes / seed |": "results/agents/driving_tables_test.md",
    "| policy | episodes | success | collision | timeout | collisions while reversing":
        "results/agents/driving_tables_test_offsets.md",
    "| run group | seeds | selected at |": "results/agents/validation_summary.md",
    "| run group | seeds (ids) | selected at |": "results/agents/validation_records.md",
    "| run group | seeds | validation last 5 success |": "results/agents/val_test_agreement.md",
    "| agreement of the rankings |": "results/agents/val_test_agreement.md",
    "| scenario | start frame |": "results/agents/failed_scenarios_test.md",
    "| group (runs) | episodes per run |": "results/agents/recipe_differences_test_offsets.md",
    "| policy | success | collision | timeout | nav time s |": "results/agents/readme_tables_test.md",
    "| headline recipe, trained and tested with |": "results/agents/readme_tables_test.md",
    "| driver (58 HBS test scenarios) |": "results/agents/readme_tables_test.md",
    "| larger protocol (174 episodes per seed, pooled) |": "results/agents/readme_tables_test.md",
    "| run | env steps | wall time h |": "results/agents/longer_training.md",
    "| rank | setting | change |": "results/agents/ppo_sweep_validation.md",
    "| recipe | what it is | differs from |": recipe_table_lines,
    "| driver, HBS test (58 episodes) | replay |": "results/agents/pedestrians/pedestrian_tables_test.md",
    "| driver, HBS test from start offsets 5, 10, 15 (174 episodes) | replay |":
        "results/agents/pedestrians/pedestrian_tables_test_offsets.md",
    "| policy | pedestrians | episodes |": "results/agents/pedestrians/pedestrian_tables_test.md",
    "| policy, start offsets 5, 10, 15 | pedestrians | episodes |":
        "results/agents/pedestrians/pedestrian_tables_test_offsets.md",
    "| trained among \\ tested among, HBS test (58 episodes per seed) |":
        "results/agents/pedestrians/pedestrian_tables_test.md",
    "| trained among \\ tested among, start offsets 5, 10, 15 (174 episodes per seed) |":
        "results/agents/pedestrians/pedestrian_tables_test_offsets.md",
    "| trained among \\ tested among, HBS test (58 episodes per seed), tested with pcg_cached |":
        "results/agents/pedestrians/pedestrian_tables_test.md",
    "| trained among \\ tested among, start offsets 5, 10, 15 (174 episodes per seed), tested with pcg_cached |":
        "results/agents/pedestrians/pedestrian_tables_test_offsets.md",
    "| `headline` recipe, 10 M steps, HBS test (58 episodes per seed) |":
        "results/agents/pedestrians/pedestrian_tables_test.md",
    "| `headline` recipe, 10 M steps, start offsets 5, 10, 15 (174 episodes per seed) |":
        "results/agents/pedestrians/pedestrian_tables_test_offsets.md",
    "| model, HBS test (ADE / FDE m) |": "results/predictor/readme_tables.md",
    "| model, HBS test (deterministic ADE m) |": "results/predictor/readme_tables.md",
    "| model, deterministic ADE / FDE m |": "results/predictor/readme_tables.md",
    "| protocol, HBS test (ADE / FDE m) |": "results/predictor/readme_tables.md",
}


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m studies.driving.tables",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("documents", nargs="+", type=Path, help="markdown files to update in place")
    parser.add_argument("--root", type=Path, default=ROOT, help="project root (default: this checkout's)")
    args = parser.parse_args(argv)
    for path, n in splice_files(args.documents, args.root, SOURCES).items():
        print(f"{path}: {n} table(s) replaced")


if __name__ == "__main__":
    main()
