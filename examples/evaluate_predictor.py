"""Load the bundled PV-CollisionGrid predictor, forecast one HBS test window, and plot it.

    SHAREDSPACE_DATA=/dir/with/hbs.csv python examples/evaluate_predictor.py --window 500 --out forecast.png

The forecast is leak-free: the predictor sees only the 6 observed frames (3 s) and rolls out 6 steps
(3 s) feeding back its own predictions. The plot shows the observed past, the true future, the mean
forecast and its 2-sigma ellipses at the last step.
"""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--window", type=int, default=500, help="index into the 1,081 test windows")
    parser.add_argument("--checkpoint", default="pv-cg", help="bundled name (pv-cg, pv-cg-env-holdout) or a path")
    parser.add_argument("--out", default="forecast.png")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import torch
    from matplotlib.patches import Ellipse

    from predictor.data import build_windows, load_hbs, split_windows
    from predictor.inference import BUNDLED, Predictor

    torch.set_num_threads(1)
    rec = load_hbs()
    windows = build_windows(rec)
    test = windows.subset(split_windows(windows, rec.num_frames).test)
    w = test.subset(np.array([args.window]))  # a batch of one window
    obs_len = w.obs_len

    predictor = Predictor.load(name=args.checkpoint) if args.checkpoint in BUNDLED else Predictor.load(args.checkpoint)
    # inputs: the observed frames only, (B, obs_len, M, ...); targets = the window's target pedestrians
    mean, cov = predictor.predict(w.positions[:, :obs_len], w.present[:, :obs_len], w.agent_class, w.is_target)
    k = int(w.n_targets[0])
    past, future = w.positions[0, :obs_len, :k], w.positions[0, obs_len:, :k]
    pred = mean[0, :k]  # (k, pred_len, 2) metres
    ade = np.linalg.norm(pred - future.transpose(1, 0, 2), axis=-1).mean()
    print(
        f"test window {args.window} (frames {w.start[0]}-{w.start[0] + w.seq_len - 1}): {k} pedestrians, "
        f"ADE {ade:.3f} m"
    )

    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    others = ~w.is_target[0] & w.valid[0]
    for m in np.nonzero(others)[0]:
        seen = w.present[0, :obs_len, m]
        colour = {0: "0.6", 1: "tab:red", 2: "tab:purple"}[int(w.agent_class[0, m])]
        ax.plot(*w.positions[0, :obs_len, m][seen].T, color=colour, lw=1, alpha=0.6)
    for i in range(k):
        ax.plot(*past[:, i].T, "o-", color="tab:blue", ms=3, label="observed" if i == 0 else None)
        ax.plot(
            *np.vstack([past[-1, i], future[:, i]]).T,
            "o-",
            color="tab:green",
            ms=3,
            label="true future" if i == 0 else None,
        )
        ax.plot(
            *np.vstack([past[-1, i], pred[i]]).T,
            "s--",
            color="tab:orange",
            ms=3,
            label="forecast (mean)" if i == 0 else None,
        )
        vals, vecs = np.linalg.eigh(cov[0, i, -1])
        angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
        ax.add_patch(
            Ellipse(
                pred[i, -1],
                *(2 * 2 * np.sqrt(np.maximum(vals[::-1], 0))),
                angle=angle,
                fill=False,
                color="tab:orange",
                alpha=0.6,
            )
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"HBS test window {args.window}: {args.checkpoint}, deterministic rollout, 2-sigma at 3 s\n"
        "(observed part of the others: grey pedestrians, red cars, purple cyclists)"
    )
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
