"""The cross-dataset table: predictors trained on HBS, on DUT or on both, tested on both test splits.

    python -m studies.predictor.cross_dataset --results results/predictor --out results/predictor/cross_dataset.md

Reads ``cross_hbs.json`` and ``cross_dut.json`` written by ``python -m predictor evaluate --data hbs|dut --name
cross_<data>`` (``studies/predictor/tables.sh``); run names are ``MODEL@TRAINING`` (e.g. ``pcg@dut-noise``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from predictor.data.atomic import atomic_write_text
from predictor.models import MODEL_LABELS

MODELS = ("constant-velocity", "linear", "least-squares", "vanilla-lstm", "pcg")
#: training data (the run-name suffix after "@") -> (trained on, how), in the table's order
TRAINING_LABEL = {
    "hbs": ("HBS", "clean"), "hbs-noise": ("HBS", "noise-augmented"),
    "hbs-noise-rotate": ("HBS", "noise-augmented + rotated"), "dut": ("DUT", "clean"),
    "dut-noise": ("DUT", "noise-augmented"),
    "dut-finetune": ("DUT", "pv-cg-rotated fine-tuned, noise-augmented + rotated"),
    "hbs+dut": ("HBS + DUT", "clean"),
    "hbs+dut-noise": ("HBS + DUT", "noise-augmented"),
}
TRAININGS = tuple(TRAINING_LABEL)


def _cell(metrics: dict, rule: str) -> str:
    m = metrics[rule]

    def f(k: str) -> str:
        c = m.get(k)
        if not c:
            return "n/a"
        return f"{c['mean']:.3f}" + (f" ± {c['std']:.3f}" if c["n"] > 1 else "")

    return f"{f('ade')} / {f('fde')}"


def render(results: dict[str, dict]) -> str:
    heads = {k: r["header"] for k, r in results.items()}
    lines = [
        "# Cross-dataset: trained on HBS, on DUT or on both; tested on the HBS test split and the DUT test clips",
        "",
    ]
    for k, h in heads.items():
        lines.append(f"- {k.upper()} test: {h['data']}; {h['windows']} windows, {h['targets']} target slots; "
                     f"`{h['command']}`")
    lines += [
        "- deterministic = the mean rollout; best-of-20 joint = the paper's rule "
        "(the sampled rollout with the lowest window ADE).",
        "- constant velocity and linear regression have no weights: their 'training' data only fits the "
        "constant-velocity sampling noise on that data's validation split (the deterministic forecast is the same).",
        "- mean ± population std over training seeds; ADE / FDE in metres.",
        "",
        "| model | trained on | training | seeds | HBS test: deterministic | HBS test: best-of-20 joint "
        "| DUT test: deterministic | DUT test: best-of-20 joint | DUT deterministic ADE vs constant velocity |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    cv_dut = None
    if "dut" in results:
        for name, d in results["dut"]["models"].items():
            if name.startswith("constant-velocity@"):
                cv_dut = d["metrics"]["deterministic"]["ade"]["mean"]
                break
    for model in MODELS:
        for training in TRAININGS:
            name = f"{model}@{training}"
            got = {k: r["models"].get(name) for k, r in results.items()}
            if not any(got.values()):
                continue
            seeds = max(len(d["checkpoints"]) for d in got.values() if d)
            where, how = TRAINING_LABEL[training]
            cells = [MODEL_LABELS[model], where, how, str(seeds)]
            for k in ("hbs", "dut"):
                d = got.get(k)
                cells += [_cell(d["metrics"], r) if d else "n/a" for r in ("deterministic", "joint")]
            d = got.get("dut")
            if d and cv_dut:
                cells.append(f"{d['metrics']['deterministic']['ade']['mean'] / cv_dut - 1:+.1%}")
            else:
                cells.append("n/a")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.predictor.cross_dataset", description=__doc__.splitlines()[0])
    ap.add_argument("--results", default="results/predictor")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    results = {}
    for k in ("hbs", "dut"):
        p = Path(args.results) / f"cross_{k}.json"
        if p.is_file():
            results[k] = json.loads(p.read_text())
    if not results:
        raise SystemExit(
            f"error: no cross_hbs.json or cross_dut.json in {args.results} (run studies/predictor/tables.sh)"
        )
    text = render(results)
    if args.out:
        atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
