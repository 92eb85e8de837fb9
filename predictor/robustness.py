"""How strongly a forecaster amplifies tracking noise: the noise gain of its mean forecast.

For a forecaster f that maps the observed positions of a target to its predicted positions, the
noise gain at horizon step k is the Frobenius norm of the Jacobian d p_k / d (observed positions of
the target itself): with small i.i.d. noise of std sigma on the observed positions, the forecast
moves by about gain_k * sigma (root mean square over the two coordinates). Constant velocity has
gain sqrt(2 ((k+1)^2 + k^2)) at step k (13.0 at the 6th step). A model that reads the curvature or
the jerk of the observed track has a far larger gain; on a smoothed recording such higher-order
differences carry the future, on a real tracker's output they carry mostly noise.

The interaction grids are held at their clean values (the gain is the target's own track's
effect); :func:`predictor.history.noisy_windows` with ``agents="neighbours"`` measures the rest.
"""

from __future__ import annotations

import numpy as np
import torch

from .history import history_velocities
from .rollout import rollout


def noise_gain(model, windows, *, max_targets: int = 400, seed: int = 0) -> dict:
    """Noise gain of a learned model's deterministic rollout, per horizon step.

    Args:
        model: a :class:`predictor.models.TrajectoryLSTM` in eval mode.
        windows: a :class:`predictor.data.WindowSet`; up to ``max_targets`` targets are used
            (windows drawn with ``seed``).

    Returns:
        ``{"median": (P,), "p90": (P,), "per_frame_median": (O,), "targets": n}``: the gain at each
        predicted step (median and 90th percentile over targets) and, at the last step, the median
        norm of the Jacobian block of each observed frame (which frames the forecast leans on).
    """
    from .train import Tensors

    rng = np.random.default_rng(seed)
    order = rng.permutation(len(windows))
    n_t = np.cumsum(windows.n_targets[order])
    keep = order[: int(np.searchsorted(n_t, max_targets)) + 1]
    data = Tensors(windows.subset(np.sort(keep)), model.config)
    b = data.batch(torch.arange(len(data)))
    O, P = data.obs_len, data.pred_len
    pos = b["positions"][:, :O].clone().requires_grad_(True)
    pres = b["present"][:, :O]
    vel = history_velocities(pos, pres, data.dt)
    mean, _, _ = rollout(model, pos, vel, pres, b["agent_class"], pred_len=P, dt=data.dt,
                         obs_grids=(b["ped_grid"][:, :O], b["veh_grid"][:, :O]))
    bi, mi = torch.nonzero(b["is_target"], as_tuple=True)
    jac = np.zeros((len(bi), P, 2, O, 2))
    for k in range(P):
        for c in range(2):
            g = torch.autograd.grad(mean[0, bi, mi, k, c].sum(), pos, retain_graph=True)[0]
            jac[:, k, c] = g[bi, :, mi].numpy()
    gain = np.sqrt((jac**2).sum(axis=(2, 3, 4)))  # (n, P)
    per_frame = np.sqrt((jac[:, -1] ** 2).sum(axis=(1, 3)))  # (n, O)
    return {"median": np.median(gain, 0), "p90": np.percentile(gain, 90, 0),
            "per_frame_median": np.median(per_frame, 0), "targets": int(len(bi))}


def observed_roughness(positions: np.ndarray, present: np.ndarray, is_pedestrian: np.ndarray) -> np.ndarray:
    """How rough the observed tracks of each window are: a tracker's noise level, estimated from all its tracks.

    The root mean square of the third differences of every pedestrian's observed positions (where
    four consecutive frames are present), pooled over the window's pedestrians. A track at constant
    acceleration has none; i.i.d. tracking noise of std s per coordinate adds ``sqrt(40) s`` (20 s^2
    per coordinate); a walker's own jerk adds the rest. Only the observed frames are read.

    Args:
        positions: (B, O, M, 2) metres, the observed frames.
        present: (B, O, M) bool.
        is_pedestrian: (B, M) bool.

    Returns:
        (B,) metres; inf for a window with no pedestrian observed over four consecutive frames.
    """
    p = np.asarray(positions, np.float64)
    if p.ndim != 4 or p.shape[-1] != 2 or np.shape(present) != p.shape[:3] or np.shape(is_pedestrian) != (
            p.shape[0], p.shape[2]):
        raise ValueError(f"positions must be (B, O, M, 2) with present (B, O, M) and is_pedestrian (B, M), got "
                         f"{p.shape}, {np.shape(present)}, {np.shape(is_pedestrian)}")
    pres = np.asarray(present, bool) & np.asarray(is_pedestrian, bool)[:, None, :]
    d3 = p[:, 3:] - 3 * p[:, 2:-1] + 3 * p[:, 1:-2] - p[:, :-3]  # (B, O-3, M, 2)
    ok = pres[:, 3:] & pres[:, 2:-1] & pres[:, 1:-2] & pres[:, :-3]
    n = ok.sum((1, 2))
    sq = np.where(ok, (d3**2).sum(-1), 0.0).sum((1, 2))
    return np.where(n > 0, np.sqrt(sq / np.maximum(n, 1)), np.inf)


def constant_velocity_gain(pred_len: int) -> np.ndarray:
    """(P,) the noise gain of constant velocity from the last backward difference."""
    k = np.arange(1, pred_len + 1)
    return np.sqrt(2.0 * ((k + 1) ** 2 + k**2))


def least_squares_gain(weights: torch.Tensor, bias: torch.Tensor, obs_len: int, pred_len: int,
                       dt: float = 0.5) -> np.ndarray:
    """(P,) the noise gain of a least-squares map (:func:`predictor.baselines.least_squares_map`);
    the map is linear, so its Jacobian is the same for every track."""
    from .baselines import least_squares_map

    pos = torch.zeros(1, obs_len, 1, 2, dtype=torch.float64, requires_grad=True)
    pres = torch.ones(1, obs_len, 1, dtype=torch.bool)
    vel = history_velocities(pos, pres, dt)
    mean, _ = least_squares_map(pos, vel, pres, torch.zeros(1, 1, dtype=torch.long), weights.double(), bias.double(),
                                pred_len=pred_len, dt=dt)
    gains = []
    for k in range(pred_len):
        sq = 0.0
        for c in range(2):
            g = torch.autograd.grad(mean[0, 0, 0, k, c], pos, retain_graph=True)[0]
            sq += float((g**2).sum())
        gains.append(np.sqrt(sq))
    return np.array(gains)


def main_noise_gain(args) -> int:
    import sys

    from .checkpoint import build_model, load_checkpoint
    from .data.atomic import atomic_write_text
    from .errors import UsageError
    from .evaluate import parse_runs, resolve_checkpoint_path, run_label
    from .train import load_splits

    _, _, val_ws, test_ws, note = load_splits("none", args.data, scene=args.scene, resample_hz=args.resample,
                                              download=not args.no_download)
    ws = test_ws if args.split == "test" else val_ws
    P = ws.pred_len
    rows = [("Constant velocity", "-", constant_velocity_gain(P), None)]
    for name, paths in parse_runs(args.runs).items():
        for path in paths:
            ck = load_checkpoint(resolve_checkpoint_path(path))
            if ck["kind"] == "learned":
                r = noise_gain(build_model(ck), ws, max_targets=args.max_targets)
                rows.append((run_label(name), path, r["median"], r["p90"]))
                print(f"{name} {path}: median gain per step {np.round(r['median'], 1)}; last step by observed frame "
                      f"{np.round(r['per_frame_median'], 1)} ({r['targets']} targets)", file=sys.stderr)
            elif ck["kind"] == "least-squares":
                sd = ck["state_dict"]
                rows.append((run_label(name), path, least_squares_gain(sd["weights"], sd["bias"], ws.obs_len, P, ws.dt),
                             None))
            else:
                raise UsageError(
                    f"{path}: noise-gain needs a learned or least-squares checkpoint, got kind {ck['kind']!r}"
                )
    head = [
        f"# Noise gain of the mean forecast ({args.split} split)",
        "",
        f"- data: {note}",
        "- gain at step k: Frobenius norm of d(forecast position at step k) / d(the target's own observed positions), "
        "median [90th percentile] over targets; grids held at their clean values. Small i.i.d. tracking noise of std s "
        "moves the forecast by about gain x s (root mean square over both coordinates).",
        f"- command: `python -m predictor noise-gain --runs {' '.join(args.runs)}`",
        "",
        "| model | checkpoint | " + " | ".join(f"step {k + 1}" for k in range(P)) + " |",
        "|" + "---|" * (2 + P),
    ]
    for label, path, med, p90 in rows:
        cells = [f"{m:.1f}" + (f" [{q:.1f}]" if p90 is not None else "")
                 for m, q in zip(med, p90 if p90 is not None else med, strict=True)]
        head.append(f"| {label} | {path} | " + " | ".join(cells) + " |")
    text = "\n".join(head) + "\n"
    print(text)
    if args.out:
        atomic_write_text(args.out, text)
    return 0
