"""Copy generated tables into markdown documents: ``python scripts/splice_tables.py README.md docs/driving_study.md``.

Every table in the document whose header row starts like one of ``SOURCES`` is replaced by the first
table with that header in the source file (written by ``scripts/driving_tables.sh``,
``scripts/validation_summary.py``, ``scripts/val_test_agreement.py``, ``scripts/ppo_sweep.py``, ``scripts/failed_scenarios.py``, ``scripts/recipe_differences.py`` or
``scripts/readme_tables.py``), so a document never carries numbers typed by hand.
"""

from __future__ import annotations

import argparse
from pathlib import Path

#: header-row prefix -> the generated file its table comes from
SOURCES = {
    "| policy | seeds | episodes / seed |": "results/agents/driving_tables_test.md",
    "| policy | episodes | success | collision | timeout | collisions while reversing": "results/agents/driving_tables_test_offsets.md",
    "| run group | seeds | selected at |": "results/agents/validation_summary.md",
    "| run group | seeds (ids) | selected at |": "results/agents/validation_records.md",
    "| run group | seeds | validation last 5 success |": "results/agents/val_test_agreement.md",
    "| agreement of the rankings |": "results/agents/val_test_agreement.md",
    "| scenario | start frame |": "results/agents/failed_scenarios_test.md",
    "| group (runs) | episodes per run |": "results/agents/recipe_differences_test_offsets.md",
    "| policy | success | collision | timeout | nav time s |": "results/agents/readme_tables_test.md",
    "| current recipe, trained and tested with |": "results/agents/readme_tables_test.md",
    "| rank | setting | change |": "results/agents/ppo_sweep_validation.md",
}


def _table_end(lines: list[str], start: int) -> int:
    end = start
    while end < len(lines) and lines[end].startswith("|"):
        end += 1
    return end


def first_table(path: Path, header: str) -> list[str]:
    """The lines of the first table in ``path`` whose header row starts with ``header``; errors name the file."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise SystemExit(f"{path}: cannot be read ({exc}); run the script that writes it first") from None
    for i, line in enumerate(lines):
        if line.startswith(header):
            return lines[i:_table_end(lines, i)]
    raise SystemExit(f"{path}: no table whose header starts with {header!r}")


def splice(doc: list[str], root: Path) -> tuple[list[str], int]:
    """``doc`` with every matching table replaced; also the number of tables replaced."""
    out, i, replaced = [], 0, 0
    while i < len(doc):
        header = next((h for h in SOURCES if doc[i].startswith(h)), None)
        if header is None:
            out.append(doc[i])
            i += 1
            continue
        out.extend(first_table(root / SOURCES[header], header))
        i = _table_end(doc, i)
        replaced += 1
    return out, replaced


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("documents", nargs="+", type=Path, help="markdown files to update in place")
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1], help="project root")
    args = parser.parse_args(argv)
    from predictor.data.atomic import atomic_write_text

    for path in args.documents:
        lines, replaced = splice(path.read_text().splitlines(), args.root)
        atomic_write_text(path, "\n".join(lines) + "\n")
        print(f"{path}: {replaced} table(s) replaced")


if __name__ == "__main__":
    main()
