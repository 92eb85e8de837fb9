"""Command line: ``python -m sharedspace_env human`` prints the human-driver table; ``scenarios`` lists splits;
``config-reference`` writes the generated tables of ``docs/environment.md``."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _write_json_atomic(path: Path, payload: dict) -> None:
    from predictor.data.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")


def _recording(data: str | None):
    if data is None:
        return None
    p = Path(data)
    if p.is_dir() or p.name == "hbs.csv":
        from predictor.data import load_hbs

        return load_hbs(path=p)
    return str(p)


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m sharedspace_env", description="SharedSpace-v0 utilities.")
    sub = parser.add_subparsers(dest="command", required=True)
    h = sub.add_parser("human", help="replay the recorded cars of a split and print the benchmark table")
    h.add_argument("--split", default=None, help="train | validation | test | all (default: test for HBS, all otherwise)")
    h.add_argument("--protocol", default=None, help="scenario protocol: hbs | all (default: hbs for HBS, all for another CSV)")
    h.add_argument("--data", default=None, help="hbs.csv (or its directory) or a CSV in the data layer's schema; default: HBS via SHAREDSPACE_DATA / cache / download")
    h.add_argument("--json", default=None, help="also write the table as JSON to this path (atomic)")
    h.add_argument("--no-progress", action="store_true", help="no progress bar")
    s = sub.add_parser("scenarios", help="list the scenario ids of each split")
    s.add_argument("--data", default=None)
    c = sub.add_parser("config-reference", help="write the generated tables (config keys, observation layout) of "
                       "the environment reference")
    c.add_argument("--out", default=None, help="markdown file whose generated blocks are rewritten in place (atomic), "
                   "e.g. docs/environment.md; default: print the tables")
    c.add_argument("--check", action="store_true", help="with --out: change nothing, exit 1 if the file is out of date")
    args = parser.parse_args(argv)
    from predictor.data.errors import user_errors

    with user_errors():
        return _run(args)


def _config_reference(args) -> int:
    from .config import reference_blocks, regenerate

    if args.out is None:
        for name, body in reference_blocks().items():
            print(f"## {name}\n\n{body}")
        return 0
    path = Path(args.out)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SystemExit(f"error: {path}: cannot read it ({exc.strerror})") from None
    try:
        new = regenerate(text, str(path))
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    if args.check:
        if new != text:
            print(f"{path} is out of date: run python -m sharedspace_env config-reference --out {path}")
            return 1
        print(f"{path} is up to date")
        return 0
    if new != text:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(path, new)
    print(f"wrote {path}")
    return 0


def _run(args) -> int:
    if args.command == "config-reference":
        return _config_reference(args)
    if args.command == "human":
        from .human import evaluate_human_driver
        from .metrics import format_table

        recording = _recording(args.data)
        protocol = args.protocol or ("all" if isinstance(recording, str) else "hbs")
        args.split = args.split or ("test" if protocol == "hbs" else "all")
        summary, records = evaluate_human_driver(
            args.split, recording=recording, progress=not args.no_progress, extra_config={"scenario_protocol": protocol}
        )
        title = (
            f"Human driver (recorded cars replayed), split {args.split!r}: ego a 1 m circle, pedestrians 0.3 m, "
            "other vehicles ignored, overlap = intrusion; mean ± population std"
        )
        print(format_table(summary, title))
        if args.json:
            payload = {
                "command": "python -m sharedspace_env human --split " + args.split,
                "split": args.split,
                "summary": summary,
                "scenarios": [r.scenario_id for r in records],
            }
            _write_json_atomic(Path(args.json), payload)
            print(f"wrote {args.json}")
        return 0
    if args.command == "scenarios":
        from predictor.data import load_hbs

        from .scenarios import ScenarioSet

        rec = _recording(args.data)
        rec = load_hbs() if rec is None else rec
        if isinstance(rec, str):
            from predictor.data import load_csv

            rec = load_csv(rec)
        sset = ScenarioSet(rec, "hbs")
        for split in ("validation", "train", "test"):
            ids = sset.split_ids(split)
            print(f"{split}: {len(ids)} scenarios: {ids.tolist()}")
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
