"""The README's predictor tables, from the result files of ``studies/predictor/tables.sh``.

    python -m studies.predictor.readme_tables --results results/predictor --out results/predictor/readme_tables.md
    python -m studies.driving.tables README.md      # splices them into the README

Three tables, each with the command that made its numbers:

1. HBS test, clean tracks (``tables.json``): every model trained clean and with the adopted noise
   augmentation, deterministic and best-of-20 joint ADE / FDE, beside the paper's Table I / II;
2. robustness (``tables_robustness_gaussian.json``, ``tables_robustness_random-walk.json``):
   deterministic ADE under observation noise, with the change against constant velocity at the same level;
3. cross-dataset (``cross_hbs.json``, ``cross_dut.json``): deterministic ADE on the HBS test split and
   the DUT test clips by training data;
4. protocols (``tables.json``, ``protocol-{a,c,d,acd}.json``, ``pcg-independent-sampling.json``; the
   report's, not the README's): the clean-trained models under the reference code's switches, which
   read the future, and PV-CG with the paper's independent sampling.

A model without a result is left out; learned models are the mean ± population std over their seeds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agents.errors import ArgumentParser, UserError, command
from predictor.data.atomic import atomic_write_text
from predictor.evaluate import PAPER
from predictor.models import MODEL_LABELS
from studies.predictor.cross_dataset import MODELS as CROSS_MODELS
from studies.predictor.cross_dataset import TRAINING_LABEL

#: the models in the order of the paper's tables, the diagnostic map after the baselines
ORDER = ("linear", "constant-velocity", "least-squares", "vanilla-lstm", "social-lstm", "social-lstm-ttc", "p-cg",
         "v-cg", "pcg")
TRAINING = {"": "clean", "@noise": "noise-augmented"}
#: baselines without weights: their forecast does not depend on the training data
UNTRAINED = ("linear", "constant-velocity")
#: the cross table's training data, in the order and with the labels of the cross-dataset report
CROSS_TRAINING = {t: where if how == "clean" else f"{where}, {how}" for t, (where, how) in TRAINING_LABEL.items()}


def _read(results: Path, name: str) -> dict | None:
    path = results / f"{name}.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise UserError(
            f"{path}: not JSON ({error.msg}, line {error.lineno}); rerun studies/predictor/tables.sh"
        ) from None


def _stat(c: dict | None, digits: int = 3) -> str:
    if not c:
        return "n/a"
    return f"{c['mean']:.{digits}f}" + (f"±{c['std']:.{digits}f}" if c.get("n", 1) > 1 else "")


def _pair(metrics: dict, rule: str) -> str:
    return f"{_stat(metrics[rule].get('ade'))} / {_stat(metrics[rule].get('fde'))}"


def _command(result: dict) -> str:
    return result["header"]["command"]


def _runs(models: dict):
    """(run name, model, training suffix) in the table order."""
    for model in ORDER:
        for suffix in TRAINING:
            if f"{model}{suffix}" in models:
                yield f"{model}{suffix}", model, suffix


def clean_table(result: dict) -> list[str]:
    models = result["models"]
    lines = [f"`{_command(result)}` ({result['header']['windows']} windows):", "",
             "| model, HBS test (ADE / FDE m) | training | seeds | deterministic | best-of-20 joint "
             "| paper, best-of-20 |",
             "|---|---|---|---|---|---|"]
    for name, model, suffix in _runs(models):
        d = models[name]
        paper = f"{PAPER[model][0]:.3f} / {PAPER[model][1]:.3f}" if model in PAPER and not suffix else ""
        lines.append(f"| {MODEL_LABELS[model]} | {'-' if model in UNTRAINED else TRAINING[suffix]} | "
                     f"{len(d['checkpoints'])} | {_pair(d['metrics'], 'deterministic')} | "
                     f"{_pair(d['metrics'], 'joint')} | {paper} |")
    return lines


def robustness_table(gaussian: dict, walk: dict | None) -> list[str]:
    def level(x: float) -> str:
        return f"{x * 100:g} cm"

    cols = [("gaussian", lv) for lv in gaussian["levels"]]
    if walk:
        cols += [("random-walk", lv) for lv in walk["levels"] if lv > 0]
    src = {"gaussian": gaussian, "random-walk": walk}
    head = ["clean" if lv == 0 else f"{'Gaussian' if m == 'gaussian' else 'random walk'} {level(lv)}" for m, lv in cols]
    cmds = [f"`{src[m]['header']['command']}`" for m in ("gaussian", "random-walk") if src[m]]
    lines = [" and ".join(cmds) + ":", "",
             "| model, HBS test (deterministic ADE m) | training | " + " | ".join(head) + " |",
             "|---|---|" + "---|" * len(head)]
    cv = {m: src[m]["models"].get("constant-velocity") for m in src if src[m]}
    for name, model, suffix in _runs(gaussian["models"]):
        cells = []
        for m, lv in cols:
            d = src[m]["models"].get(name)
            c = d["levels"].get(f"{lv:g}") if d else None
            if not c:
                cells.append("n/a")
                continue
            cell = _stat(c["det_ade"])
            ref = cv[m]["levels"].get(f"{lv:g}") if cv.get(m) else None
            if ref and model != "constant-velocity":
                cell += f" ({c['det_ade']['mean'] / ref['det_ade']['mean'] - 1:+.0%})"
            cells.append(cell)
        lines.append(f"| {MODEL_LABELS[model]} | {'-' if model in UNTRAINED else TRAINING[suffix]} | "
                     + " | ".join(cells) + " |")
    return lines


def cross_table(cross: dict[str, dict]) -> list[str]:
    cmds = " and ".join(f"`{r['header']['command']}`" for r in cross.values())
    lines = [cmds + ":", "",
             "| model, deterministic ADE / FDE m | trained on | seeds | HBS test | DUT test clips "
             "| DUT vs constant velocity |",
             "|---|---|---|---|---|---|"]
    dut_models = cross.get("dut", {}).get("models", {})
    cv = next((d for n, d in dut_models.items() if n.startswith("constant-velocity@")), None)
    for model in CROSS_MODELS:
        for training, label in CROSS_TRAINING.items():
            name = f"{model}@{training}"
            got = {k: r["models"].get(name) for k, r in cross.items()}
            if not any(got.values()):
                continue
            if model == "linear" or (model == "constant-velocity" and training != "hbs"):
                continue  # no weights (the same forecast whatever the training data); linear: Tables I/II
            if training in ("dut", "hbs+dut"):
                continue  # clean training on DUT's filtered tracks: as its noise-augmented row (cross_dataset.md)
            seeds = max(len(d["checkpoints"]) for d in got.values() if d)
            cells = [_pair(got[k]["metrics"], "deterministic") if got.get(k) else "n/a" for k in ("hbs", "dut")]
            d = got.get("dut")
            rel = ""
            if d and cv and model != "constant-velocity":
                ratio = d["metrics"]["deterministic"]["ade"]["mean"] / cv["metrics"]["deterministic"]["ade"]["mean"]
                rel = f"{ratio - 1:+.1%}"
            where = "-" if model in UNTRAINED else label
            lines.append(f"| {MODEL_LABELS[model]} | {where} | {seeds} | {cells[0]} | {cells[1]} | {rel} |")
    return lines


#: the protocol variants of table 4: result name -> label
PROTOCOLS = {"tables": "leak-free (ours)", "protocol-c": "c: no grid entry within d_min",
             "protocol-a": "a: chained from the true first future position", "protocol-d": "d: true vehicle futures",
             "protocol-acd": "a + c + d (the reference code)"}


def protocol_table(results: Path) -> list[str]:
    """Clean-trained Vanilla LSTM and PV-CG under each protocol variant (those with a result file), and
    PV-CG's best-of-20 with the paper's independent sampling; empty when no variant was run."""
    got = {name: r for name in PROTOCOLS if (r := _read(results, name)) is not None}
    if len(got) < 2:
        return []
    lines = ["`bash studies/predictor/tables.sh` (`PARTS=\"main protocol\"`; the switches are defined in "
             "`predictor.rollout`):", "",
             "| protocol, HBS test (ADE / FDE m) | Vanilla LSTM, deterministic | Vanilla LSTM, best-of-20 joint "
             "| PV-CG, deterministic | PV-CG, best-of-20 joint |", "|---|---|---|---|---|"]
    for name, label in PROTOCOLS.items():
        if name not in got:
            continue
        models = got[name]["models"]
        cells = [_pair(models[m]["metrics"], rule) if m in models else "n/a"
                 for m in ("vanilla-lstm", "pcg") for rule in ("deterministic", "joint")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    ind = _read(results, "pcg-independent-sampling")
    if ind:
        lines.append("| leak-free, independent sampling (the paper's), seed 0 | | | "
                     f"{_pair(ind['models']['pcg']['metrics'], 'deterministic')} | "
                     f"{_pair(ind['models']['pcg']['metrics'], 'joint')} |")
    return lines


def render(results: Path) -> str:
    main = _read(results, "tables")
    gaussian = _read(results, "tables_robustness_gaussian")
    if main is None or gaussian is None:
        raise UserError(
            f"{results}: no tables.json or tables_robustness_gaussian.json (run studies/predictor/tables.sh)"
        )
    parts = ["# The README's predictor tables", "", "## Clean HBS", ""] + clean_table(main)
    parts += ["", "## Tracking noise", ""] + robustness_table(gaussian, _read(results, "tables_robustness_random-walk"))
    cross = {k: r for k in ("hbs", "dut") if (r := _read(results, f"cross_{k}")) is not None}
    if cross:
        parts += ["", "## Cross-dataset", ""] + cross_table(cross)
    protocols = protocol_table(results)
    if protocols:
        parts += ["", "## Protocols", ""] + protocols
    return "\n".join(parts) + "\n"


@command
def main(argv=None) -> None:
    parser = ArgumentParser(prog="python -m studies.predictor.readme_tables", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=Path("results/predictor"), help="the result files' directory")
    parser.add_argument("--out", type=Path, default=None, help="write the tables here (atomically); else print them")
    args = parser.parse_args(argv)
    text = render(args.results)
    if args.out:
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}")
    else:
        print(text)


if __name__ == "__main__":
    main()
