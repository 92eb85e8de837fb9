"""``python -m agents.bundle RUN_DIR --name NAME``: package a trained policy for shipping.

Writes ``agents/policies/NAME/`` (or ``--out-root``): ``policy.zip`` (the policy network only, no
optimizer or rollout state), ``normalization.json`` (frozen observation statistics),
``config.json`` (the run's TrainConfig) and ``selection.json`` (the run's validation history, when
there is one). The directory is built beside the target and renamed into place
(``predictor.data.atomic.atomic_directory``), so a crash never leaves half a bundle. Write the model
card (``MODEL_CARD.md``) afterwards.

    python -m agents.bundle runs/ppo2_pcg_cached_s2 --name ppo_paper_pcg
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path
from typing import Sequence

from predictor.data.atomic import atomic_directory

POLICIES_DIR = Path(__file__).resolve().parent / "policies"


def bundle_policy(source: str | os.PathLike, out_dir: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Bundle ``source`` (a run directory, whose ``best/`` is used, or a policy directory written by
    agents.train) into ``out_dir``. Returns ``out_dir``."""
    from agents.errors import UserError
    from agents.policy import load_model, resolve_policy_path

    src = resolve_policy_path(str(source)).parent
    for name in ("normalization.json", "config.json"):
        if not (src / name).is_file():
            raise UserError(f"{src} has no {name}; expected a policy directory written by agents.train")
    out = Path(out_dir)
    if out.exists() and not overwrite:
        raise UserError(f"{out} exists; pass overwrite=True (--overwrite) to replace it")
    model = load_model(next(src / n for n in ("model.zip", "policy.zip") if (src / n).is_file()))
    with atomic_directory(out) as tmp:
        getattr(model, "policy", model).save(str(tmp / "policy.zip"))
        for name in ("normalization.json", "config.json"):
            shutil.copy2(src / name, tmp / name)
        run_dir = src.parent
        if (run_dir / "selection.json").is_file():
            shutil.copy2(run_dir / "selection.json", tmp / "selection.json")
        if (out / "MODEL_CARD.md").is_file():
            shutil.copy2(out / "MODEL_CARD.md", tmp / "MODEL_CARD.md")  # keep the card when refreshing weights
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from agents.errors import ArgumentParser, cli_errors

    p = ArgumentParser(
        prog="python -m agents.bundle", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("source", help="a run directory (its best/ is used) or a policy directory")
    p.add_argument("--name", required=True, help="the bundled policy's name (a directory under --out-root)")
    p.add_argument("--out-root", default=str(POLICIES_DIR), help=f"default {POLICIES_DIR}")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bundle of that name")
    args = p.parse_args(argv)
    with cli_errors():
        out = bundle_policy(args.source, Path(args.out_root) / args.name, overwrite=args.overwrite)
    print(f"bundled {args.source} -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
