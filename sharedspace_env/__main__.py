"""Command line: ``python -m sharedspace_env human`` prints the human-driver table; ``scenarios`` lists splits;
``config-reference`` writes the generated tables of ``docs/environment.md``."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _write_json_atomic(path: Path, payload: dict) -> None:
    from predictor.data.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")


def _protocol_argument(parser) -> None:
    parser.add_argument("--protocol", default=None, help="scenario protocol: hbs | all | scene (default: hbs for HBS, "
                        "scene for data split by scene such as DUT, all for another recording)")


def _default_protocol(dataset) -> str:
    if dataset.split_mode == "scene":
        return "scene"
    return "hbs" if dataset.name == "hbs" else "all"


def main(argv: list[str] | None = None) -> int:
    import argparse

    from predictor.data import add_data_arguments

    parser = argparse.ArgumentParser(prog="python -m sharedspace_env", description="SharedSpace-v0 utilities.")
    sub = parser.add_subparsers(dest="command", required=True)
    h = sub.add_parser("human", help="replay the recorded cars of a split and print the benchmark table")
    add_data_arguments(h)
    h.add_argument("--split", default=None, help="train | validation | test | all (default: test when the protocol "
                   "has one, else all)")
    _protocol_argument(h)
    h.add_argument("--json", default=None, help="also write the table as JSON to this path (atomic)")
    h.add_argument("--no-progress", action="store_true", help="no progress bar")
    s = sub.add_parser("scenarios", help="list the scenario ids of each split, and the scenarios left out and why")
    add_data_arguments(s)
    _protocol_argument(s)
    s.add_argument("--rules", choices=("paper", "default"), default="paper",
                   help="ego outline of the degenerate-start check: paper = the 1 m circle of SharedSpacePaper-v0 and "
                   "the human replay (default), default = SharedSpace-v0's 4.5 x 1.8 m rectangle")
    c = sub.add_parser("config-reference", help="write the generated tables (config keys, observation layout) of "
                       "the environment reference")
    c.add_argument("--out", default=None, help="markdown file whose generated blocks are rewritten in place (atomic), "
                   "e.g. docs/environment.md; default: print the tables")
    c.add_argument("--check", action="store_true", help="with --out: change nothing, exit 1 if the file is out of date")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from predictor.data.errors import user_errors

    from .config import ConfigError

    with user_errors():
        try:
            return _run(args)
        except ConfigError as exc:
            raise SystemExit(f"error: {exc}") from None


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


def _data_flags(args) -> list[str]:
    flags = [f"--data {args.data}"]
    if args.scene:
        flags.append(f"--scene {args.scene}")
    if args.resample:
        flags.append(f"--resample {args.resample:g}")
    return flags


def _run(args) -> int:
    if args.command == "config-reference":
        return _config_reference(args)
    if args.command == "human":
        from predictor.data import dataset_from_args

        from .human import evaluate_human_driver
        from .metrics import format_table

        dataset = dataset_from_args(args)
        protocol = args.protocol or _default_protocol(dataset)
        split = args.split or ("all" if protocol == "all" else "test")
        summary, records = evaluate_human_driver(
            split, dataset=dataset, progress=not args.no_progress, extra_config={"scenario_protocol": protocol}
        )
        title = (
            f"Human driver (recorded cars replayed), {dataset.name}, protocol {protocol!r}, split {split!r}: ego a 1 m "
            "circle, pedestrians 0.3 m, other vehicles ignored, overlap = intrusion; mean ± population std"
        )
        print(format_table(summary, title))
        if args.json:
            command = " ".join(["python -m sharedspace_env human", *_data_flags(args), f"--split {split}"]
                               + ([f"--protocol {args.protocol}"] if args.protocol else []))
            payload = {
                "command": command,
                "dataset": dataset.name,
                "protocol": protocol,
                "split": split,
                "summary": summary,
                "scenarios": [r.scenario_id for r in records],
            }
            _write_json_atomic(Path(args.json), payload)
            print(f"wrote {args.json}")
        return 0
    if args.command == "scenarios":
        from predictor.data import dataset_from_args

        from .config import apply_config
        from .env import PAPER_CONFIG, SharedSpaceEnv, build_scenarios

        dataset = dataset_from_args(args)
        protocol = args.protocol or _default_protocol(dataset)
        # the paper's outline is the human replay's too (HUMAN_REPLAY_CONFIG)
        rules = PAPER_CONFIG if args.rules == "paper" else {}
        config = apply_config(SharedSpaceEnv.default_config(),
                              {**rules, "dataset": dataset, "scenario_protocol": protocol})
        print(build_scenarios(config, dataset).summary())
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
