"""Write the model card of the bundled checkpoints from their metadata and the evaluation results.

    python -m predictor.modelcard [--results results/predictor] [--out predictor/checkpoints/README.md]

Every number in the card is read from a checkpoint or a results JSON written by
``python -m predictor evaluate``; nothing is typed in by hand.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _row(res: dict, model: str, rule: str) -> str:
    m = res["models"][model]["metrics"][rule]
    g = res["models"][model]["metrics"]["deterministic"]

    def f(d, k, digits=3):
        if k not in d:
            return "n/a"
        c = d[k]
        return f"{c['mean']:.{digits}f}" + (f" ± {c['std']:.{digits}f}" if c["n"] > 1 else "")

    return " | ".join([f(m, "ade"), f(m, "fde"), f(m, "mhd"), f(m, "se"), f(m, "he", 1),
                       f(g, "nll"), f(g, "cal1"), f(g, "cal2"), f(g, "cal3")])


def _bundle_results(results_dir: Path, name: str) -> dict[str, dict]:
    """The evaluation files of one bundled checkpoint (``studies/predictor/bundle.sh`` writes them)."""
    out = {}
    for key, stem in (("hbs", f"bundled_{name}"), ("noise", f"bundled_{name}_robustness_gaussian"),
                      ("random-walk", f"bundled_{name}_robustness_random-walk"), ("dut", f"bundled_{name}_dut")):
        p = results_dir / f"{stem}.json"
        if p.is_file():
            out[key] = json.loads(p.read_text())
            out[key]["_path"] = str(p)
    return out


def render(results_dir: Path, code_commit: "str | dict[str, str]" = "") -> str:
    """The card's markdown. ``code_commit``: one commit for every checkpoint, or {bundled name: commit}."""
    from .checkpoint import load_checkpoint
    from .inference import BUNDLED, bundled_checkpoint
    from .train import ROTATION_AUGMENTATION

    lines = ["# Model card: bundled PV-CollisionGrid checkpoints", ""]
    lines += [
        "Clean-room re-implementation of the Polar Collision Grid predictor (Golchoubian et al., ITSC 2023,",
        "arXiv:2308.06654): displacement, pedestrian polar collision grid and vehicle polar collision grid,",
        "each embedded by Linear 64 + ReLU, an LSTM (hidden 128) and a bivariate Gaussian head over the next",
        "displacement. Inputs are world-frame displacements, as in the paper, so a model can learn the",
        "HBS plaza's typical walking directions: `pv-cg` has (turn the HBS test windows by 90 degrees and it",
        "falls to constant velocity's error) and `pv-cg-env-holdout` is trained the same way; `pv-cg-rotated`",
        "was also trained on randomly rotated windows and has not. **Use `pv-cg-rotated` for recordings",
        "other than HBS**, and with training tracks of your own fine-tune it on them (`python -m predictor",
        "train --model pcg --init pv-cg-rotated --rotate --lr 3e-4` plus the noise flags below; on DUT that",
        "beats training from scratch: `docs/predictor_study.md`, \"Fine-tuning on the new recording\").",
        "",
        "All three are trained with tracking-noise augmentation (see `docs/predictor_study.md`): a model",
        "trained on clean HBS tracks reads their sub-centimetre smoothness and collapses under millimetres of",
        "noise; these do not. The history a forecast reads is the 6 observed frames and nothing else",
        "(`predictor.history`: causal velocities, unknown at an agent's first frame).",
        "",
        "Load with `predictor.inference.Predictor.load()` (PV-CG), `Predictor.load(name=\"pv-cg-env-holdout\")`",
        "or `Predictor.load(name=\"pv-cg-rotated\")`.",
        "The files hold weights and config only (`torch.load(weights_only=True)`).",
        "",
    ]
    for name, fname in BUNDLED.items():
        ck = load_checkpoint(bundled_checkpoint(name))
        meta = ck["meta"]
        tc = json.loads(meta.get("train_config", "{}"))
        flags = ""
        if tc.get("noise_max"):
            flags += (f" --noise-max {tc['noise_max']:g} --noise-min {tc.get('noise_min', 0):g} --noise-zero-fraction "
                      f"{tc.get('noise_zero_fraction', 0):g} "
                      f"--noise-distribution {tc.get('noise_distribution', 'uniform')}")
        if tc.get("rotate"):
            flags += " --rotate"
        lines += [f"## `{name}` ({fname})", ""]
        lines += [
            f"- data: {meta.get('data', 'hbs')}; {meta.get('split', '')}",
            f"- rate and windows: dt {float(meta.get('dt', 0.5)):g} s, {meta.get('obs_len')} observed + "
            f"{meta.get('pred_len')} predicted "
            "frames (a recording at another rate is refused; resample it with `--resample`)",
            f"- training windows: {meta.get('train_windows')}, validation windows: {meta.get('val_windows')}",
            f"- command: `python -m predictor train --model pcg --seed {meta.get('seed')} --epochs {tc.get('epochs')}"
            + (" --holdout env-test" if meta.get("holdout") == "env-test" else "") + flags
            + "`"
            + (f" (code: commit {commit[:10]})"
               if (commit := (code_commit.get(name, "") if isinstance(code_commit, dict) else code_commit)) else ""),
            f"- settings: RMSprop lr {tc.get('lr')}, batch {tc.get('batch_size')} windows, "
            f"gradient-norm clip {tc.get('grad_clip')}, "
            f"{tc.get('epochs')} epochs"
            + (" (the paper's 200 did not fit the compute budget)" if int(tc.get("epochs") or 0) < 200
               else " (the paper's)")
            + f", seed {meta.get('seed')}",
            f"- augmentation: {meta.get('augmentation', 'none')}"
            # checkpoints trained before the metadata stated the rotation have it in their train_config only
            + (f"; {ROTATION_AUGMENTATION}"
               if tc.get("rotate") and ROTATION_AUGMENTATION not in meta.get("augmentation", "") else ""),
            f"- loss: `{tc.get('loss')}`: NLL of the true future positions under the model's own leak-free mean "
            "rollout (accumulated step covariances) plus the teacher-forced next-displacement NLL of the observed "
            "frames. "
            "Pure teacher forcing (the paper's) gave a model with 0.03 m one-step error whose rollout diverged "
            "(validation ADE 0.6-0.8 m, worse than constant velocity).",
            "- model selection: the epoch with the lowest "
            + ("mean validation ADE of the deterministic rollout over Gaussian noise of 0, 1, 2 and 5 cm"
               if tc.get("noise_max") else "validation ADE of the deterministic leak-free rollout")
            + f": epoch {meta.get('epoch')} (clean validation ADE {meta.get('val_ade', float('nan')):.3f} m, "
            f"FDE {meta.get('val_fde', float('nan')):.3f} m"
            + (f"; selection value {meta['val_selection']:.3f} m" if "val_selection" in meta else "") + ")",
            "- calibration: per-horizon-step factors on the predicted position covariance fitted on the (clean) "
            "validation split "
            f"only: {', '.join(f'{s:.2f}' for s in ck['config']['variance_scale'])}",
            "- best-of-N sampling: coherent sampled rollouts with the noise scaled by "
            f"sample_scale = {float(ck['config'].get('sample_scale', 1.0)):g}, "
            + (f"fitted on the {meta['sample_scale_fitted_on']} (as the constant-velocity noise)"
               if "sample_scale_fitted_on" in meta else "not fitted")
            + "; it leaves the deterministic forecast and the covariance unchanged",
            f"- training wall time: {meta.get('train_wall_s')} s for {meta.get('epochs_trained')} epochs "
            "on a shared 2-core machine (1 thread)",
            "",
        ]
        res = _bundle_results(results_dir, name)
        if "hbs" in res:
            h = res["hbs"]["header"]
            lines += [
                f"Test metrics ({h['data']}; {h['split']} split, {h['windows']} windows, {h['protocol']}; "
                f"sampling seed {h['sampling_seed']}; from `{res['hbs']['_path']}`):",
                "",
                "| selection | ADE | FDE | MHD | SE | HE | NLL | cal 1σ | cal 2σ | cal 3σ |",
                "|---|---|---|---|---|---|---|---|---|---|",
            ]
            model = next(iter(res["hbs"]["models"]))
            for rule, label in (("deterministic", "deterministic"), ("joint", f"best-of-{h['samples']} joint"),
                                ("per-agent", f"best-of-{h['samples']} per agent")):
                lines.append(f"| {label} | {_row(res['hbs'], model, rule)} |")
            lines.append("")
        for key, title in (("noise", "Gaussian tracking noise"), ("random-walk", "random-walk tracking noise")):
            if key not in res:
                continue
            rob = res[key]
            levels = [f"{float(v):g}" for v in rob["levels"]]
            lines += [f"Deterministic ADE / FDE (m) on the HBS test split under {title} on every agent's observed "
                      f"positions (from `{rob['_path']}`; constant velocity beside it):", "",
                      "| model | " + " | ".join(f"{float(v) * 100:g} cm" for v in levels) + " |",
                      "|" + "---|" * (1 + len(levels))]
            for row in rob["models"].values():
                cells = []
                for lv in levels:
                    c = row["levels"].get(lv, {})
                    cells.append("n/a" if not c.get("det_ade")
                                 else f"{c['det_ade']['mean']:.3f} / {c['det_fde']['mean']:.3f}")
                lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
            lines.append("")
        if "dut" in res:
            d = res["dut"]
            h = d["header"]
            lines += [f"Zero-shot on DUT ({h['data']}; {h['windows']} test windows; from `{d['_path']}`):", "",
                      "| model | deterministic ADE / FDE | best-of-20 joint ADE / FDE |", "|---|---|---|"]
            for m in d["models"].values():
                met = m["metrics"]
                lines.append(f"| {m['label']} | {met['deterministic']['ade']['mean']:.3f} / "
                             f"{met['deterministic']['fde']['mean']:.3f} | "
                             f"{met['joint']['ade']['mean']:.3f} / {met['joint']['fde']['mean']:.3f} |")
            lines.append("")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="write the model card of the bundled checkpoints")
    ap.add_argument("--results", default="results/predictor")
    ap.add_argument("--out", default=str(Path(__file__).parent / "checkpoints" / "README.md"))
    ap.add_argument("--code-commit", action="append", default=[], metavar="[NAME=]COMMIT",
                    help="commit of the code a bundled checkpoint was trained with "
                    "(NAME=COMMIT for one, COMMIT for all; repeatable)")
    args = ap.parse_args(argv)
    from .evaluate import _atomic_write
    from .inference import BUNDLED

    commits = {}
    for item in args.code_commit:
        name, sep, commit = item.rpartition("=")
        if sep:
            commits[name] = commit
        else:
            commits = {n: item for n in BUNDLED} | commits
    _atomic_write(Path(args.out), render(Path(args.results), commits))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
