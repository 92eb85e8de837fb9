"""Validation success against env steps, one curve per run, from training records or run directories.

    python -m studies.driving.learning_curves results/agents/training/ppo10m_*.json runs/ppo40m_pcg_cached_s0 \
        --out docs/img/learning_curves.png

Each input is a training record (``agents.analysis.training_record``'s JSON) or a run directory of
``agents.train`` (its ``selection.json``, so a run still training shows its curve so far). Runs are grouped
by their name without the ``_s<seed>`` suffix: one colour per group, one line per seed. Only validation
evaluations are read (the file's ``split`` is checked).

The left panel shows every evaluation; the right one the trailing mean over the last ``--window``
evaluations (10 by default: the statistic of the driving study's budget rule, the mean validation
success of a run's last 10 evaluations), on an axis zoomed to where the runs differ (``--zoom-from``).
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


def trailing_mean(values: list[float], window: int) -> list[float]:
    """Mean of each value and the ``window - 1`` before it (fewer at the start): (len(values),)."""
    if window < 1:
        raise UserError(f"--window must be at least 1, got {window}")
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v
        if i >= window:
            total -= values[i - window]
        out.append(total / min(i + 1, window))
    return out


def plot(paths: list[Path], out: Path, title: str, window: int = 10, zoom_from: float = 0.9) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[tuple[str, list]]] = {}
    for path in paths:
        name, curve = read_history(path)
        groups.setdefault(re.sub(r"_s\d+$", "", name), []).append((name, curve))
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(12, 4.5), dpi=110)
    for k, (group, runs) in enumerate(sorted(groups.items())):
        for j, (_name, curve) in enumerate(sorted(runs)):
            if curve:
                steps, success = zip(*curve, strict=True)
                millions = [s / 1e6 for s in steps]
                label = f"{group} ({len(runs)} seed{'s' if len(runs) > 1 else ''})" if j == 0 else None
                ax.plot(millions, success, color=f"C{k}", alpha=0.8, lw=1.2, label=label)
                smooth = trailing_mean(list(success), window)
                zoom.plot(millions, smooth, color=f"C{k}", alpha=0.8, lw=1.2, label=label)
    for axis in (ax, zoom):
        axis.axhline(0.97, color="grey", ls="--", lw=1, label="target success 0.97")
        axis.set_xlabel("env steps (millions)")
        axis.grid(alpha=0.3)
    ax.set_ylabel("validation success (144 episodes)")
    ax.set_ylim(0, 1.0)
    ax.set_title("every evaluation", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    zoom.set_ylabel(f"mean of the last {window} evaluations")
    zoom.set_ylim(zoom_from, 1.002)
    zoom.set_title(f"trailing mean over {window} evaluations (zoomed)", fontsize=10)
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    fig.savefig(partial, format="png")  # then renamed: a figure is never left half written
    plt.close(fig)
    partial.replace(out)


@command
def main(argv=None) -> None:
    parser = ArgumentParser(prog="python -m studies.driving.learning_curves", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("inputs", nargs="+", type=Path, help="training records (JSON) or run directories")
    parser.add_argument("--out", type=Path, required=True, help="the figure (PNG)")
    parser.add_argument("--title", default="Validation success during training (48 scenarios x start frames 5, 10, 15)")
    parser.add_argument("--window", type=int, default=10, help="evaluations in the right panel's trailing mean")
    parser.add_argument("--zoom-from", type=float, default=0.9, help="the right panel's lowest success shown")
    args = parser.parse_args(argv)
    plot(args.inputs, args.out, args.title, args.window, args.zoom_from)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
