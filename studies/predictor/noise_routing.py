"""Can a predictor be accurate on clean tracks and robust on noisy ones by telling them apart?

Routes every window to a clean-trained or a noise-trained checkpoint by the roughness of its observed
tracks (:func:`predictor.robustness.observed_roughness`: the RMS third difference of every
pedestrian's observed positions, pooled over the window, so one tracker's noise level is estimated
from all its tracks at once; nothing after the forecast frame is read). For each routing threshold
it gives the deterministic ADE at each noise level and the share of windows routed to the clean
model. A useful router needs a threshold at which the clean model's accuracy on clean tracks is
kept and the robust model's under noise is kept too.

    python -m studies.predictor.noise_routing --clean runs/predictor/hbs/pcg-s0/best.pt \\
        --robust runs/predictor/hbs-noise/pcg-s0/best.pt --split val \\
        --out results/predictor/augmentation/noise_routing.md
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

LEVELS = (0.0, 0.002, 0.005, 0.01, 0.02, 0.05)
THRESHOLDS = (0.025, 0.030, 0.035, 0.040, 0.050)


def per_target_errors(model, windows) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic ADE of every target (n,) m, and the window of each target (n,)."""
    import torch

    from predictor.metrics import agent_errors
    from predictor.train import Tensors, predict_tensors

    data = Tensors(windows, model.config)
    with torch.inference_mode():
        mean, _, b = predict_tensors(model, data, torch.arange(len(data)))
    O = data.obs_len
    err, _ = agent_errors(mean[0], b["positions"][:, O:].transpose(1, 2))  # (B, M) m
    wi, _ = torch.nonzero(b["is_target"], as_tuple=True)
    return err[b["is_target"]].numpy(), wi.numpy()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.predictor.noise_routing",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--clean", required=True, help="the clean-trained checkpoint")
    p.add_argument("--robust", required=True, help="the noise-trained checkpoint")
    p.add_argument("--data", default="hbs")
    p.add_argument("--split", choices=("val", "test"), default="val")
    p.add_argument("--noise-seed", type=int, default=12345)
    p.add_argument("--out", required=True, help="markdown file to write")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    from predictor.checkpoint import build_model, load_checkpoint
    from predictor.data.atomic import atomic_write_text
    from predictor.history import noisy_windows
    from predictor.robustness import observed_roughness
    from predictor.train import load_splits

    torch.set_num_threads(1)
    _, _, val_ws, test_ws, note = load_splits("none", args.data, download=False)
    ws = val_ws if args.split == "val" else test_ws
    models = {k: build_model(load_checkpoint(path)) for k, path in (("clean", args.clean), ("robust", args.robust))}
    rows = {}
    for lv in LEVELS:
        noisy = noisy_windows(ws, lv, seed=args.noise_seed)
        O = noisy.obs_len
        rough = observed_roughness(noisy.positions[:, :O], noisy.present[:, :O], noisy.agent_class == 0)
        errs = {}
        for k, m in models.items():
            errs[k], wi = per_target_errors(m, noisy)
        rows[lv] = (errs, rough[wi], rough)
        print(f"{lv * 100:g} cm: clean {errs['clean'].mean():.3f}, robust {errs['robust'].mean():.3f}, "
              f"median roughness {np.median(rough[np.isfinite(rough)]) * 1000:.1f} mm", file=sys.stderr)
    head = "| | " + " | ".join(f"{lv * 100:g} cm" for lv in LEVELS) + " |"
    lines = [
        f"# Routing by observed roughness ({args.split} split)",
        "",
        f"- data: {note}",
        f"- clean-trained: `{args.clean}`; noise-trained: `{args.robust}`",
        f"- Gaussian noise on every agent's observed positions, noise seed {args.noise_seed}; deterministic ADE (m), "
        "mean over targets; a window goes to the clean model when its pooled RMS third difference is at most the "
        "threshold (the share of windows so routed in brackets)",
        f"- command: `python -m studies.predictor.noise_routing {' '.join(sys.argv[1:] if argv is None else argv)}`",
        "",
        "Median pooled roughness (RMS third difference of the observed pedestrian positions, mm):",
        "",
        head,
        "|---" * (len(LEVELS) + 1) + "|",
        "| median | " + " | ".join(f"{np.median(r[np.isfinite(r)]) * 1000:.1f}" for _, _, r in rows.values()) + " |",
        "",
        "Deterministic ADE (m):",
        "",
        "| model | " + " | ".join(f"{lv * 100:g} cm" for lv in LEVELS) + " |",
        "|---" * (len(LEVELS) + 1) + "|",
        "| clean-trained alone | " + " | ".join(f"{e['clean'].mean():.3f}" for e, _, _ in rows.values()) + " |",
        "| noise-trained alone | " + " | ".join(f"{e['robust'].mean():.3f}" for e, _, _ in rows.values()) + " |",
    ]
    for thr in THRESHOLDS:
        cells = []
        for errs, rough_t, rough_w in rows.values():
            routed = np.where(rough_t <= thr, errs["clean"], errs["robust"])
            cells.append(f"{routed.mean():.3f} ({np.mean(rough_w <= thr) * 100:.0f} %)")
        lines.append(f"| routed at {thr * 1000:g} mm | " + " | ".join(cells) + " |")
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
