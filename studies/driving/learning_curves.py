"""Validation success against env steps, one curve per run, from training records or run directories.

    python -m studies.driving.learning_curves results/agents/training/ppo10m_*.json runs/ppo40m_pcg_cached_s0 \
        --out docs/img/learning_curves.png

Each input is a training record (``agents.analysis.training_record``'s JSON) or a run directory of
``agents.train`` (its ``selection.json``, so a run still training shows its curve so far). Runs are grouped
by their name without the ``_s<seed>`` suffix: one colour per group, one line per seed. Only validation
evaluations are read (the file's ``split`` is checked).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from agents.errors import ArgumentParser, UserError, command


def read_history(path: Path) -> tuple[str, list[tuple[int, float]]]:
    """(run name, [(env steps, validation success rate)]) of a record file or a run directory."""
    try:
        if path.is_dir():
            name, history = path.name, json.loads((path / "selection.json").read_text())["history"]
        else:
            record = json.loads(path.read_text())
            name, history = record["run"], record["selection"]["history"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
        raise UserError(f"{path}: neither a training record nor a run directory with selection.json ({error})") \
            from None
    splits = {h.get("split") for h in history}
    if splits - {"validation"}:
        raise UserError(f"{path}: evaluations on {sorted(s for s in splits if s)}; learning curves use validation")
    return name, [(int(h["num_timesteps"]), float(h["success_rate"])) for h in history]


def plot(paths: list[Path], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[tuple[str, list]]] = {}
    for path in paths:
        name, curve = read_history(path)
        groups.setdefault(re.sub(r"_s\d+$", "", name), []).append((name, curve))
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    for k, (group, runs) in enumerate(sorted(groups.items())):
        for j, (_name, curve) in enumerate(sorted(runs)):
            if curve:
                steps, success = zip(*curve, strict=True)
                ax.plot([s / 1e6 for s in steps], success, color=f"C{k}", alpha=0.8, lw=1.2,
                        label=f"{group} ({len(runs)} seed{'s' if len(runs) > 1 else ''})" if j == 0 else None)
    ax.axhline(0.97, color="grey", ls="--", lw=1, label="target success 0.97")
    ax.set_xlabel("env steps (millions)")
    ax.set_ylabel("validation success (144 episodes)")
    ax.set_ylim(0, 1.0)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


@command
def main(argv=None) -> None:
    parser = ArgumentParser(prog="python -m studies.driving.learning_curves", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("inputs", nargs="+", type=Path, help="training records (JSON) or run directories")
    parser.add_argument("--out", type=Path, required=True, help="the figure (PNG)")
    parser.add_argument("--title", default="Validation success during training (48 scenarios x start frames 5, 10, 15)")
    args = parser.parse_args(argv)
    plot(args.inputs, args.out, args.title)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
