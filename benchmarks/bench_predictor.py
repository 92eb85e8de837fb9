"""Speed of the predictor on HBS: features, training epoch, best-of-20 evaluation, inference.

    SHAREDSPACE_DATA=/dir/with/hbs.csv python benchmarks/bench_predictor.py [--checkpoint PATH] [--json OUT]

Targets (issue 3): features for all windows < 30 s, one epoch < 5 s, 200 epochs < 20 min, one
best-of-20 test evaluation < 60 s, >= 10,000 batched pedestrian forecasts/s; the env needs one
B=1, M=40 predict call in well under 2 ms. Reference: the paper's code needs ~8 min per epoch and
~30 min per best-of-20 evaluation on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint",
                    help="learned checkpoint for the evaluation and inference timings (default: bundled pv-cg)")
    ap.add_argument("--model", default="pcg", help="model whose training epoch is timed")
    ap.add_argument("--json", help="also write the numbers here")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    torch.set_num_threads(1)
    from agents.machine import cpu_model, package_versions
    from predictor.checkpoint import load_checkpoint
    from predictor.data import build_windows, load_hbs
    from predictor.evaluate import evaluate_checkpoint
    from predictor.inference import Predictor, bundled_checkpoint
    from predictor.interaction import window_grids
    from predictor.models import ModelConfig, TrajectoryLSTM
    from predictor.train import Tensors, TrainConfig, load_splits, training_loss

    out = {"cpu_model": cpu_model(), "cpu_count": os.cpu_count(), "packages": package_versions()}
    load0 = os.getloadavg()[0]
    print(f"machine: {out['cpu_model']}, {os.cpu_count()} cores, 1 torch thread; 1-min load average {load0:.2f} "
          "at start (other jobs share the machine, e.g. RL training on the other core)")
    out["load_average_start"] = load0
    rec = load_hbs()
    ws = build_windows(rec)
    t = time.perf_counter()
    window_grids(ws)
    out["features_all_windows_s"] = time.perf_counter() - t
    print(f"features (both grids, every frame of all {len(ws)} HBS windows): {out['features_all_windows_s']:.2f} s   "
          "[target < 30 s]")

    _, train_ws, _, test_ws, _ = load_splits()
    tr = Tensors(train_ws)
    cfg = TrainConfig()
    torch.manual_seed(0)
    model = TrajectoryLSTM(ModelConfig(model=args.model))
    opt = torch.optim.RMSprop(model.parameters(), lr=cfg.lr)
    order = torch.randperm(len(tr))
    t = time.perf_counter()
    for s in range(0, len(tr), cfg.batch_size):
        loss = training_loss(model, tr.batch(order[s : s + cfg.batch_size]), tr.dt, tr.obs_len, cfg.loss)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
    out["epoch_s"] = time.perf_counter() - t
    print(f"one training epoch ({args.model}, {len(tr)} windows, batch {cfg.batch_size}, {cfg.loss} loss): "
          f"{out['epoch_s']:.2f} s   [target < 5 s; paper code ~480 s]")
    print(f"  -> 200 epochs extrapolated (without validation): {out['epoch_s'] * 200 / 60:.1f} min   "
          "[target < 20 min; paper code ~26 h]")

    path = args.checkpoint or str(bundled_checkpoint("pv-cg"))
    ck = load_checkpoint(path)
    te = Tensors(test_ws)
    t = time.perf_counter()
    evaluate_checkpoint(ck, te, n_samples=20, seed=0)
    out["best_of_20_eval_s"] = time.perf_counter() - t
    print(f"best-of-20 + deterministic evaluation of {path} on {len(test_ws)} test windows: "
          f"{out['best_of_20_eval_s']:.1f} s   [target < 60 s; paper code ~30 min]")

    pred = Predictor.load(path)
    rng = np.random.default_rng(0)

    def scene(B, M, peds):
        pos = (rng.uniform(0, 40, (B, 1, M, 2))
               + np.arange(6)[None, :, None, None] * rng.uniform(-0.6, 0.6, (B, 1, M, 2)))
        pres = np.ones((B, 6, M), bool)
        cls = np.where(np.arange(M) < peds, 0, 1)[None].repeat(B, 0)
        return pos.astype(np.float32), pres, cls, cls == 0

    x = scene(1, 40, 30)
    for _ in range(20):
        pred.predict(*x)
    n = 300
    t = time.perf_counter()
    for _ in range(n):
        pred.predict(*x)
    out["predict_B1_M40_ms"] = (time.perf_counter() - t) / n * 1e3
    print(f"Predictor.predict B=1, M=40 (30 pedestrians): {out['predict_B1_M40_ms']:.2f} ms per call = "
          f"{30 / out['predict_B1_M40_ms'] * 1e3:,.0f} forecasts/s   [env wants well under 2 ms]")
    x = scene(256, 40, 30)
    pred.predict(*x)
    t = time.perf_counter()
    for _ in range(5):
        pred.predict(*x)
    dt = (time.perf_counter() - t) / 5
    out["batched_forecasts_per_s"] = 256 * 30 / dt
    print(f"batched Predictor.predict B=256, M=40: {out['batched_forecasts_per_s']:,.0f} pedestrian forecasts/s   "
          "[target >= 10,000]")
    out["load_average_end"] = os.getloadavg()[0]
    print(f"1-min load average {out['load_average_end']:.2f} at the end")
    if args.json:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
