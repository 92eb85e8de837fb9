"""Prediction figure in the style of the paper's Fig. 2: one test window, per model a panel with
observed, true and predicted paths (samples and the mean), and the polar collision grids of one
pedestrian drawn around it (inner ring: pedestrian grid, outer ring: vehicle grid; sector k spans
the k-th 45 degrees counter-clockwise from the pedestrian's heading; darker = shorter TTC)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import torch


def pick_window(data, grids_ped: torch.Tensor, grids_veh: torch.Tensor) -> int:
    """A busy test window: most targets with a non-empty grid at the forecast frame, a vehicle present."""
    O = data.obs_len
    tg = data.is_target
    score = ((grids_ped[:, O - 1].sum(-1) > 0) | (grids_veh[:, O - 1].sum(-1) > 0)) & tg
    has_veh = ((data.agent_class == 1) & data.present[:, O - 1]).any(-1)
    s = score.sum(-1).float() + 3 * has_veh.float() + (grids_veh[:, O - 1].sum((-1, -2)) > 0).float() * 3
    return int(torch.argmax(s))


def draw_grid(ax, center, heading, ped_cells, veh_cells, ped_thr=9.0, veh_thr=8.0, r0=0.6, r1=1.4, r2=2.2):
    from matplotlib.patches import Wedge

    n = len(ped_cells)
    for k in range(n):
        a0 = math.degrees(heading) + 360.0 * k / n
        a1 = a0 + 360.0 / n
        for cells, thr, ri, ro, cmap in ((ped_cells, ped_thr, r0, r1, "Blues"), (veh_cells, veh_thr, r1, r2, "Reds")):
            v = float(cells[k]) / thr
            import matplotlib

            color = matplotlib.colormaps[cmap](0.15 + 0.85 * v) if v > 0 else (1, 1, 1, 0.0)
            ax.add_patch(Wedge(center, ro, a0, a1, width=ro - ri, facecolor=color, edgecolor="0.5", lw=0.4, zorder=5))


def make_figure(runs: dict[str, str], windows, out: str | Path, *, window: int = -1, agent: int = -1, samples: int = 20,
                seed: int = 0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .checkpoint import load_checkpoint
    from .evaluate import forecast
    from .models import MODEL_LABELS
    from .rollout import Protocol
    from .train import Tensors

    data = Tensors(windows)
    w = pick_window(data, data.ped_grid, data.veh_grid) if window < 0 else window
    if not 0 <= w < len(data):
        raise ValueError(f"--window {w} is outside the {len(data)} windows of the split")
    O = data.obs_len
    b = data.batch(torch.tensor([w]))
    tg = b["is_target"][0]
    gp, gv = b["ped_grid"][0, O - 1], b["veh_grid"][0, O - 1]
    if agent < 0:
        agent = int(torch.argmax(((gp.sum(-1) + gv.sum(-1)) * tg.float())))
    if not bool(tg[agent]):
        raise ValueError(f"--agent {agent} is not a target of window {w} (targets are slots 0..{int(tg.sum()) - 1})")
    names = list(runs)
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 5.2), squeeze=False)
    pos = b["positions"][0].numpy()
    pres = b["present"][0].numpy()
    cls = b["agent_class"][0].numpy()
    tgn = tg.numpy()
    for ax, name in zip(axes[0], names, strict=True):
        ck = load_checkpoint(runs[name])
        from .checkpoint import build_model

        model = build_model(ck) if ck["kind"] == "learned" else None
        with torch.inference_mode():
            det, _, _ = forecast(ck, data, torch.tensor([w]), 0, torch.Generator().manual_seed(seed), Protocol(), model)
            smp, _, _ = forecast(ck, data, torch.tensor([w]), samples, torch.Generator().manual_seed(seed), Protocol(),
                                 model)
        det, smp = det[:, 0].numpy(), smp[:, 0].numpy()
        for m in range(pos.shape[1]):
            obs = pres[:O, m]
            if not obs.any():
                continue
            if cls[m] in (1, 2):
                ax.plot(pos[:O, m, 0][obs], pos[:O, m, 1][obs], "-", color="tab:red", lw=3, alpha=0.8)
                ax.plot(*pos[O - 1, m], "s", color="tab:red", ms=8) if obs[-1] else None
                continue
            if not tgn[m]:
                ax.plot(pos[:O, m, 0][obs], pos[:O, m, 1][obs], "-", color="0.7", lw=1)
                continue
            for s in range(smp.shape[0]):
                ax.plot(np.r_[pos[O - 1, m, 0], smp[s, m, :, 0]], np.r_[pos[O - 1, m, 1], smp[s, m, :, 1]], "-",
                        color="tab:orange", lw=0.6, alpha=0.35)
            ax.plot(pos[:O, m, 0], pos[:O, m, 1], "-o", color="tab:blue", lw=1.5, ms=2)
            ax.plot(pos[O - 1 :, m, 0], pos[O - 1 :, m, 1], "--", color="tab:green", lw=1.5)
            ax.plot(np.r_[pos[O - 1, m, 0], det[0, m, :, 0]], np.r_[pos[O - 1, m, 1], det[0, m, :, 1]], "-",
                    color="tab:purple", lw=1.8)
        v = b["velocities"][0, O - 1, agent].numpy()
        draw_grid(ax, pos[O - 1, agent], math.atan2(v[1], v[0]), gp[agent].numpy(), gv[agent].numpy())
        pts = pos[:, tgn].reshape(-1, 2)
        lo, hi = pts.min(0) - 3.0, pts.max(0) + 3.0
        span = float((hi - lo).max())
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
        ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
        ax.set_title(f"{MODEL_LABELS.get(name, name)}", fontsize=11)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color="tab:blue", marker="o", ms=2, label="observed"),
        Line2D([], [], color="tab:green", ls="--", label="true future"),
        Line2D([], [], color="tab:orange", alpha=0.6, label=f"{samples} samples"),
        Line2D([], [], color="tab:purple", lw=1.8, label="mean rollout"),
        Line2D([], [], color="tab:red", lw=3, label="vehicle (observed)"),
        Line2D([], [], color="0.7", label="other pedestrians"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=9)
    fig.suptitle(f"HBS test window {w} (frames {int(windows.start[w])}-{int(windows.start[w]) + windows.seq_len - 1}); "
                 f"polar grids of target slot {agent} (inner: pedestrians, outer: vehicles)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out)
    return out


def main_figure(args) -> int:
    from .evaluate import parse_runs
    from .train import load_splits

    runs = {k: v[0] for k, v in parse_runs(args.runs).items()}
    _, _, _, test_ws, _ = load_splits("none", args.data, scene=args.scene, resample_hz=args.resample,
                                      download=not args.no_download)
    path = make_figure(runs, test_ws, args.out, window=args.window, agent=args.agent, samples=args.samples,
                       seed=args.seed)
    print(f"wrote {path}", file=sys.stderr)
    return 0
