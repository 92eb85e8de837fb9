"""Copy finished training runs' config, validation history and training time into committed records.

    python -m agents.analysis.training_record runs/<name> [runs/<name> ...]    # -> results/agents/training/<name>.json

A run directory (``runs/``, not committed) holds the policy, checkpoints and TensorBoard logs, and is lost
with the checkout. Its small text files are what the study's validation tables and training times are
computed from, so each is copied into one committed JSON file, ``results/agents/training/<name>.json``:

    {"run": "<name>", "config": config.json, "selection": selection.json, "training_time": training_time.json}

``python -m agents.analysis.validation_summary --records results/agents/training`` reads these instead of run
directories. ``studies/driving/driving_study.sh`` writes the record after each training run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agents.errors import ArgumentParser, UserError, command

#: record key -> the run directory's file it copies
FILES = {"config": "config.json", "selection": "selection.json", "training_time": "training_time.json"}


def _stopped(run_dir: Path) -> bool:
    """Whether the last session in ``run_dir`` ended at ``agents.train --stop-at`` (False if unreadable)."""
    try:
        return bool(json.loads((run_dir / "training_time.json").read_text())["sessions"][-1].get("stopped"))
    except (OSError, json.JSONDecodeError, KeyError, IndexError, TypeError, AttributeError):
        return False


def training_record(run_dir: Path) -> dict:
    """The record of the finished run in ``run_dir``, or of one stopped on purpose (``agents.train
    --stop-at``; then ``"finished": false``); a missing or unreadable file is a named error."""
    finished = (run_dir / "final").is_dir()
    if not finished and not _stopped(run_dir):
        raise UserError(f"{run_dir}: no final/ policy and not stopped with --stop-at; the run has not finished "
                         f"(resume it with `python -m agents.train --resume {run_dir}`)")
    record = {"run": run_dir.name}
    for key, name in FILES.items():
        path = run_dir / name
        try:
            record[key] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise UserError(f"{path}: cannot be read as the JSON agents.train writes ({error})") from None
    record["finished"] = finished
    return record


@command
def main(argv=None) -> None:
    parser = ArgumentParser(prog="python -m agents.analysis.training_record", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "run_dirs", nargs="+", type=Path, help="finished (or --stop-at stopped) run directories (runs/<name>)"
    )
    parser.add_argument("--out", type=Path, default=Path("results/agents/training"), help="directory of the records")
    args = parser.parse_args(argv)
    from predictor.data.atomic import atomic_write_text

    records = [training_record(run_dir) for run_dir in args.run_dirs]  # all or nothing
    args.out.mkdir(parents=True, exist_ok=True)
    for record in records:
        path = args.out / f"{record['run']}.json"
        atomic_write_text(path, json.dumps(record, indent=1) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
