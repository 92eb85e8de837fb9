"""Copy generated markdown tables into documents, so that a document never carries a number typed by hand.

A *source* maps the start of a table's header row to where that table comes from: a generated markdown
file (the first table in it with that header), or a function returning the table's lines. Every table
in a document whose header row starts like a source's is replaced by the source's table.

    python -m agents.analysis.tables README.md --source "| policy | seeds |=results/agents/driving_tables_test.md"

The driving study's sources are :data:`studies.driving.tables.SOURCES` (``python -m studies.driving.tables``).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path

from agents.errors import ArgumentParser, UserError, command

#: a table's origin: a markdown file (relative to the project root) or a function giving the table's lines
Source = str | Path | Callable[[], list[str]]


def table_end(lines: list[str], start: int) -> int:
    """The index after the table that starts at ``lines[start]``."""
    end = start
    while end < len(lines) and lines[end].startswith("|"):
        end += 1
    return end


def first_table(path: Path, header: str) -> list[str]:
    """The lines of the first table in ``path`` whose header row starts with ``header``; errors name the file."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise UserError(
            f"{path}: cannot be read ({exc.strerror or exc}); run the command that writes it first"
        ) from None
    for i, line in enumerate(lines):
        if line.startswith(header):
            return lines[i : table_end(lines, i)]
    raise UserError(f"{path}: no table whose header starts with {header!r}")


def source_table(source: Source, header: str, root: Path) -> list[str]:
    """The table ``source`` gives for ``header``."""
    if callable(source):
        lines = source()
        if not lines or not lines[0].startswith(header):
            raise UserError(f"{getattr(source, '__qualname__', source)}: its table does not start with {header!r}")
        return lines
    return first_table(root / source, header)


def splice(doc: list[str], root: Path, sources: Mapping[str, Source]) -> tuple[list[str], int]:
    """``doc`` with every table whose header starts like a key of ``sources`` replaced by that source's
    table; also the number of tables replaced."""
    out, i, replaced = [], 0, 0
    while i < len(doc):
        header = next((h for h in sources if doc[i].startswith(h)), None)
        if header is None:
            out.append(doc[i])
            i += 1
            continue
        out.extend(source_table(sources[header], header, root))
        i = table_end(doc, i)
        replaced += 1
    return out, replaced


def splice_files(documents: list[Path], root: Path, sources: Mapping[str, Source]) -> dict[Path, int]:
    """Rewrite each document in place (atomically) with its tables spliced; ``{document: tables replaced}``."""
    from predictor.data.atomic import atomic_write_text

    counts = {}
    for path in documents:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise UserError(f"{path}: cannot be read ({exc.strerror or exc})") from None
        lines, counts[path] = splice(text.splitlines(), root, sources)
        atomic_write_text(path, "\n".join(lines) + "\n")
    return counts


def _source_spec(text: str) -> tuple[str, str]:
    header, sep, path = text.rpartition("=")
    if not sep or not header.startswith("|") or not path:
        raise argparse.ArgumentTypeError(
            f"expected 'HEADER START=FILE', e.g. '| policy | seeds |=results/x.md', got {text!r}"
        )
    return header, path


@command
def main(argv=None) -> None:
    parser = ArgumentParser(
        prog="python -m agents.analysis.tables",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("documents", nargs="+", type=Path, help="markdown files to update in place")
    parser.add_argument(
        "--source",
        action="append",
        type=_source_spec,
        required=True,
        metavar="HEADER=FILE",
        help="a header-row start and the generated file its table comes from (repeatable)",
    )
    parser.add_argument("--root", type=Path, default=Path("."), help="what FILE paths are relative to (default: here)")
    args = parser.parse_args(argv)
    for path, n in splice_files(args.documents, args.root, dict(args.source)).items():
        print(f"{path}: {n} table(s) replaced")


if __name__ == "__main__":
    main()
