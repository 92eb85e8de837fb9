"""``python -m predictor {train,calibrate,evaluate,noise-gain,figure}``: train, recalibrate, evaluate and draw the PCG
predictor and baselines."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    from .data.datasets import add_data_arguments
    from .train import ALL_MODELS

    p = argparse.ArgumentParser(prog="python -m predictor",
                                description="Polar Collision Grid pedestrian predictor and baselines on HBS, DUT or "
                                "your own data.")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser(
        "train", help="train one model (paper defaults: RMSprop, lr 1e-3, 200 epochs, emb 64, hidden 128, grad clip)"
    )
    t.add_argument("--model", required=True, choices=ALL_MODELS,
                   help="'pcg' is PV-CollisionGrid; 'least-squares' is the diagnostic linear map")
    t.add_argument("--out", required=True, help="run directory (last.pt every epoch, best.pt, history.json)")
    t.add_argument("--epochs", type=int, default=200)
    t.add_argument("--batch-size", type=int, default=16, help="windows per batch (default 16)")
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--grad-clip", type=float, default=10.0, help="max gradient norm")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--holdout", choices=("none", "env-test"), default="none",
                   help="env-test: drop train/val windows overlapping the env's test scenarios")
    t.add_argument("--loss", choices=("rollout", "teacher-forcing"), default="rollout",
                   help="rollout (default): NLL of the own mean rollout's positions plus teacher-forced NLL on "
                   "observed frames; teacher-forcing: the paper's")
    t.add_argument("--noise-max", type=float, default=0.0, metavar="M",
                   help="noise augmentation: largest per-window sigma of Gaussian tracking noise on the observed "
                   "positions, metres (0 = off)")
    t.add_argument("--noise-min", type=float, default=0.0, metavar="M",
                   help="smallest per-window sigma, metres (log-uniform needs > 0)")
    t.add_argument("--noise-zero-fraction", type=float, default=0.0, metavar="P",
                   help="share of training windows left clean")
    t.add_argument("--noise-distribution", choices=("uniform", "log-uniform"), default="uniform",
                   help="how a window's sigma is drawn")
    t.add_argument("--rotate", action="store_true",
                   help="rotation augmentation: every training window rotated about the origin by a random angle, so "
                   "the model does not learn the recording's walking directions")
    t.add_argument("--init", default="", metavar="CHECKPOINT",
                   help="fine-tune: start from this checkpoint's weights (a bundled name such as pv-cg-rotated, or a "
                   "path; the same --model) instead of random ones")
    t.add_argument("--device", default="cpu", help="torch device for training (default cpu, one thread); e.g. cuda")
    t.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    # --data hbs | dut | PATH (several joined with '+': hbs+dut), --scene, --resample, --no-download
    add_data_arguments(t)
    t.add_argument("--no-progress", action="store_true")

    c = sub.add_parser(
        "calibrate",
        help="refit variance_scale and sample_scale of learned checkpoints on their validation split and rewrite them "
        "in place (atomically)",
        description="For each learned checkpoint: refit the per-horizon covariance factors (variance_scale, "
        "calibration at 1/2/3 sigma) and then the coherent-sampling noise factor (sample_scale, lowest best-of-20 "
        "joint ADE) on the validation split of the checkpoint's own holdout setting, and rewrite the file atomically. "
        "Weights are not changed.",
    )
    c.add_argument("checkpoints", nargs="+", metavar="CKPT", help="learned checkpoint files (e.g. runs/pcg-s0/best.pt)")
    c.add_argument("--keep-variance-scale", action="store_true",
                   help="fit sample_scale only; keep the stored variance_scale")
    add_data_arguments(c, default=None)  # default: the data the checkpoint was trained on

    e = sub.add_parser("evaluate", help="Tables I/II on the test split (markdown, CSV, JSON)")
    e.add_argument("--runs", nargs="+", required=True, metavar="MODEL=CKPT[,CKPT...]",
                   help="checkpoints per model, one per seed, e.g. pcg=runs/pcg-s0/best.pt,runs/pcg-s1/best.pt")
    e.add_argument("--out", default="results/predictor", help="directory for table.md/.csv/.json")
    e.add_argument("--name", default="tables", help="file stem of the outputs")
    e.add_argument("--samples", type=int, default=20, help="N of best-of-N (default 20)")
    e.add_argument("--seed", type=int, default=0, help="sampling seed")
    e.add_argument("--protocol", default="leak-free",
                   help="'leak-free' or reference-code switches from 'acd' (e.g. 'a', 'acd')")
    e.add_argument("--split", choices=("test", "val"), default="test")
    e.add_argument("--sampling", choices=("coherent", "independent"), default="coherent",
                   help="how learned models draw sampled rollouts (see predictor/rollout.py); 'independent' is the "
                   "paper's")
    add_data_arguments(e)
    e.add_argument("--max-windows", type=int, default=0, help="evaluate only the first N windows (0 = all)")
    e.add_argument("--noise", default="0", metavar="SIGMAS",
                   help="comma-separated tracking-noise levels in metres added to every agent's observed positions, "
                   "e.g. 0,0.01,0.02,0.05: one evaluation per level and a robustness table (default 0: clean)")
    e.add_argument("--noise-model", choices=("gaussian", "random-walk"), default="gaussian",
                   help="gaussian: i.i.d. per frame; random-walk: a drifting error, Gaussian increments per frame")
    e.add_argument("--noise-seed", type=int, default=0, help="seed of the noise draw (the same for every model)")
    e.add_argument("--rotate", default="0", metavar="DEGREES|random",
                   help="score every window rotated about the origin by this angle, or by a random angle of its own "
                   "('random', drawn from --noise-seed): walking directions the model never saw (default 0)")
    e.add_argument("--noise-agents", choices=("all", "targets", "neighbours"), default="all",
                   help="whose observed positions get the noise (default all; targets / neighbours tell the two "
                   "effects apart)")

    g = sub.add_parser("noise-gain",
                       help="how strongly each model's forecast amplifies tracking noise on the target's own track",
                       description="For each checkpoint: the Frobenius norm of the Jacobian of the mean forecast at "
                       "every horizon step with respect to the target's own observed positions (grids held clean), "
                       "median and 90th percentile over test targets; small i.i.d. noise of std s moves the forecast "
                       "by about gain * s. Constant velocity's gain is printed beside.")
    g.add_argument("--runs", nargs="+", required=True, metavar="MODEL=CKPT",
                   help="learned or least-squares checkpoints (files or bundled names)")
    g.add_argument("--split", choices=("test", "val"), default="test")
    g.add_argument("--max-targets", type=int, default=400)
    g.add_argument("--out", default=None, help="markdown file to write (atomically)")
    add_data_arguments(g)

    f = sub.add_parser("figure", help="a test window in the style of the paper's Fig. 2")
    f.add_argument("--runs", nargs="+", required=True, metavar="MODEL=CKPT")
    f.add_argument("--window", type=int, default=-1, help="test window index (default: a busy one)")
    f.add_argument("--agent", type=int, default=-1,
                   help="target slot whose polar grid is drawn (default: the one with most grid entries)")
    f.add_argument("--samples", type=int, default=20)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--out", default="results/predictor/figure.png")
    add_data_arguments(f)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    from .checkpoint import CheckpointError
    from .data.errors import user_errors
    from .errors import UsageError

    torch.set_num_threads(1)
    with user_errors():
        try:
            return _run(args)
        except (CheckpointError, UsageError) as exc:
            raise SystemExit(f"error: {exc}") from None


def _run(args) -> int:
    if args.command == "train":
        from .train import PredictorTrainConfig, train

        cfg = PredictorTrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, grad_clip=args.grad_clip,
                                   seed=args.seed, holdout=args.holdout, loss=args.loss, noise_max=args.noise_max,
                                   noise_min=args.noise_min, noise_zero_fraction=args.noise_zero_fraction,
                                   noise_distribution=args.noise_distribution, rotate=args.rotate,
                                   init=args.init, device=args.device)
        cfg.augmentation()  # validates the noise settings before any data is loaded
        path = train(args.model, args.out, cfg, resume=args.resume, progress=not args.no_progress, data=args.data,
                     scene=args.scene, resample_hz=args.resample, download=not args.no_download)
        print(f"wrote {path}")
        return 0
    if args.command == "calibrate":
        from .train import calibrate_checkpoint

        for path in args.checkpoints:
            calibrate_checkpoint(path, data=args.data, keep_variance_scale=args.keep_variance_scale, scene=args.scene,
                                 resample_hz=args.resample, download=not args.no_download)
        return 0
    if args.command == "evaluate":
        from .evaluate import main_evaluate

        return main_evaluate(args)
    if args.command == "noise-gain":
        from .robustness import main_noise_gain

        return main_noise_gain(args)
    if args.command == "figure":
        from .figures import main_figure

        return main_figure(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
