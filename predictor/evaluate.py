"""Evaluation: Tables I and II on the test split, written as markdown, CSV and JSON.

Protocols (selection rules), all reported and labelled:

* ``deterministic``: the mean rollout (own mean fed back); NLL and calibration come from it.
* ``best-of-N joint`` (the paper's): N sampled rollouts per window, the one with the lowest
  window-level ADE is kept and all metrics are computed on it.
* ``best-of-N per agent``: each target's own lowest-ADE sample.

Both best-of-N rules look at the true future to choose a sample (that is what "best-of-N" means);
the forecasts themselves never read it under the leak-free protocol.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from .baselines import ConstantVelocityConfig, constant_velocity, least_squares_map, linear_regression
from .checkpoint import CheckpointError, build_model, load_checkpoint
from .data.atomic import atomic_write_text
from .data.recording import is_vehicle
from .errors import UsageError
from .metrics import agent_errors, collision_rates, gaussian_metrics, select, trajectory_metrics
from .models import MODEL_LABELS, ModelConfig
from .rollout import Protocol
from .train import Tensors, check_windows_match, predict_tensors

_SOCIAL = ModelConfig("social-lstm")
#: target groups by the interaction grids at the forecast frame (last observed frame).
GRID_GROUPS = {"pgrid": "non-empty pedestrian grid", "vgrid": "non-empty vehicle grid", "nogrid": "both grids empty"}
METRICS = ("ade", "fde", "mhd", "mhd_std", "se", "he", "nll", "cal1", "cal2", "cal3", "col_pp", "col_pv") + tuple(
    f"{k}_{g}" for g in GRID_GROUPS for k in ("ade", "fde", "n")
)
RULES = ("deterministic", "joint", "per-agent")
TABLE_I = ("linear", "constant-velocity", "least-squares", "vanilla-lstm", "social-lstm", "p-cg", "v-cg", "pcg")
TABLE_II = ("social-lstm", "social-lstm-ttc", "pcg")
#: the paper's Table I / II (HBS, best-of-20, reference-code protocol): ADE, FDE, MHD, SE, HE.
PAPER = {
    "linear": (0.696, 1.238, 2.995, 0.390, 44.0),
    "vanilla-lstm": (0.305, 0.676, 2.855, 0.240, 32.7),
    "social-lstm": (0.309, 0.677, 2.852, 0.244, 31.5),
    "p-cg": (0.304, 0.664, 2.811, 0.235, 32.6),
    "v-cg": (0.305, 0.669, 2.827, 0.232, 32.9),
    "pcg": (0.295, 0.648, 2.791, 0.235, 31.7),
    "social-lstm-ttc": (0.298, 0.658, 2.827, 0.234, 32.3),
}


SAMPLING_LABEL = {
    "coherent": "coherent: one standard normal per sampled rollout and agent scales the Cholesky factor of the model's "
    "accumulated position covariance (smooth paths), sample fed back; "
    "the noise is scaled by the checkpoint's sample_scale, fitted on the validation split for best-of-20 joint ADE "
    "(as the constant-velocity noise); the covariances (NLL, calibration) are not scaled",
    "independent": "independent: each step's displacement drawn from its own predicted Gaussian and fed back "
    "(the paper's; not scaled by sample_scale)",
}


def forecast(ckpt: dict, data: Tensors, idx: torch.Tensor, n_samples: int, generator: torch.Generator,
             protocol: Protocol, model=None, sampling: str = "coherent"):
    """(S, B, M, P, 2) forecasts, (S, B, M, P, 2, 2) covariances (or None) and the batch."""
    kind = ckpt["kind"]
    if kind == "learned":
        return predict_tensors(model, data, idx, n_samples=n_samples, generator=generator, protocol=protocol,
                               sampling=sampling)
    b = data.batch(idx)
    O = data.obs_len
    obs = (b["positions"][:, :O], b["velocities"][:, :O], b["present"][:, :O], b["agent_class"])
    if kind == "linear":
        mean, _ = linear_regression(obs[0], obs[2], obs[3], pred_len=data.pred_len)
        return mean, None, b
    if kind == "least-squares":
        sd = ckpt["state_dict"]
        mean, _ = least_squares_map(*obs, sd["weights"], sd["bias"], pred_len=data.pred_len, dt=data.dt)
        return mean, None, b
    cfg = ConstantVelocityConfig(float(ckpt["config"].get("heading_std", 0.0)),
                                 float(ckpt["config"].get("speed_std", 0.0)))
    mean, cov, _ = constant_velocity(*obs, pred_len=data.pred_len, dt=data.dt, n_samples=n_samples, config=cfg,
                                     generator=generator)
    return mean, (cov if n_samples == 0 and (cfg.heading_std > 0 or cfg.speed_std > 0) else None), b


def evaluate_checkpoint(
    ckpt: dict, data: Tensors, *, n_samples: int = 20, seed: int = 0, protocol: Protocol = Protocol(),
    batch_size: int = 64, sampling: str = "coherent"
) -> dict[str, dict[str, float]]:
    """Metrics of one checkpoint under every selection rule: {rule: {metric: value}}."""
    model = build_model(ckpt) if ckpt["kind"] == "learned" else None
    sampled = ckpt["kind"] not in ("linear", "least-squares")
    gen = torch.Generator().manual_seed(seed)
    sums: dict[str, dict[str, float]] = {r: {} for r in RULES}
    # per-target sums by grid occupancy: {rule: {group: [ade sum, fde sum, targets]}}
    sub: dict[str, dict[str, list[float]]] = {r: {g: [0.0, 0.0, 0] for g in GRID_GROUPS} for r in RULES}
    weight = 0
    O = data.obs_len
    with torch.inference_mode():
        for s in range(0, len(data), batch_size):
            idx = torch.arange(s, min(s + batch_size, len(data)))
            true = None
            runs = [("deterministic", 0)] + ([("sampled", n_samples)] if sampled and n_samples > 0 else [])
            for what, ns in runs:
                mean, cov, b = forecast(ckpt, data, idx, ns, gen, protocol, model, sampling)
                true = b["positions"][:, O:].transpose(1, 2)
                mask = b["is_target"]
                last = b["positions"][:, O - 1]
                veh = is_vehicle(b["agent_class"]).unsqueeze(1) & b["present"][:, O:]
                vpos, vpres = true, veh.transpose(1, 2)
                rules = ["deterministic"] if what == "deterministic" else ["joint", "per-agent"]
                if what == "deterministic" and len(runs) == 1:
                    rules = list(RULES)  # a deterministic model: every rule picks the same forecast
                for rule in rules:
                    pick = select(mean, true, mask, "first" if rule == "deterministic" else rule)
                    m = trajectory_metrics(pick, true, mask, last, data.dt)
                    m.update(collision_rates(pick, mask, vpos, vpres))
                    if rule == "deterministic" and cov is not None:
                        m.update(gaussian_metrics(mean[0], cov[0], true, mask))
                    ade_t, fde_t = agent_errors(pick, true)
                    occ_p = b["ped_grid"][:, O - 1].sum(-1) > 0
                    occ_v = b["veh_grid"][:, O - 1].sum(-1) > 0
                    for g, sel in (("pgrid", occ_p), ("vgrid", occ_v), ("nogrid", ~occ_p & ~occ_v)):
                        sel = sel & mask
                        acc = sub[rule][g]
                        acc[0] += float(ade_t[sel].sum())
                        acc[1] += float(fde_t[sel].sum())
                        acc[2] += int(sel.sum())
                    n = int(mask.any(-1).sum())
                    for k, v in m.items():
                        # squared errors are averaged before the root: accumulate squares
                        vv = v * v if k in ("se", "he") else v
                        sums[rule][k] = sums[rule].get(k, 0.0) + vv * n
            weight += int(b["is_target"].any(-1).sum())
    out = {}
    for rule, d in sums.items():
        out[rule] = {k: (math.sqrt(v / weight) if k in ("se", "he") else v / weight) for k, v in d.items()}
        for g, (a, f, n) in sub[rule].items():
            if n:
                out[rule].update({f"ade_{g}": a / n, f"fde_{g}": f / n, f"n_{g}": float(n)})
    return out


def sample_scale_of(ckpt: dict) -> float | None:
    """The coherent-sampling noise factor of a learned checkpoint (1.0 if it predates the field);
    None for the non-learned baselines."""
    if ckpt["kind"] != "learned":
        return None
    return float(ckpt["config"].get("sample_scale", 1.0))


def aggregate(per_seed: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, dict[str, float]]]:
    """{rule: {metric: {"mean", "std", "n"}}} over seeds (population std; 0 for one seed)."""
    out: dict = {}
    for rule in RULES:
        out[rule] = {}
        for k in METRICS:
            vals = [r[rule][k] for r in per_seed if k in r[rule]]
            if vals:
                out[rule][k] = {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "n": len(vals)}
    return out


def _fmt(cell: dict | None, digits: int = 3) -> str:
    if not cell:
        return "n/a"
    s = f"{cell['mean']:.{digits}f}"
    if cell["n"] > 1:
        s += f" ± {cell['std']:.{digits}f}"
    return s


def render_markdown(results: dict) -> str:
    h = results["header"]
    lines = [
        f"# Predictor evaluation: {h['split']} split",
        "",
        f"- data: {h['data']}",
        f"- windows: {h['windows']} ({h['split']} split), targets: {h['targets']}",
        f"- rollout protocol: {h['protocol']}",
        f"- selection rules: deterministic = mean rollout; best-of-{h['samples']} joint = the sampled rollout with the "
        f"lowest window-level ADE (the paper's rule); best-of-{h['samples']} per agent = each target's "
        "lowest-ADE sample",
        f"- sampled rollouts of learned models: {h.get('sampling', '')}",
        f"- sampling seed: {h['sampling_seed']}; 'seeds' = number of training seeds averaged "
        "(mean ± population std; the seed values and checkpoints are in the JSON)",
        f"- command: `{h['command']}`",
        "- MHD = the paper's definition (largest distance between any predicted and any true point); "
        "MHD-std = modified Hausdorff distance (Dubuisson & Jain)",
        "- cal k = fraction of true positions inside the k-sigma ellipse minus 0.393 / 0.865 / 0.989 "
        "(negative = over-confident); NLL in nats per position; from the deterministic rollout's Gaussians",
        f"- interaction features: at the forecast frame {h['grid_occupancy']['ped']:.1%} of the targets have a "
        f"non-empty pedestrian grid and {h['grid_occupancy']['veh']:.1%} a non-empty vehicle grid",
        "- col pp / pv = fraction of targets whose forecast comes within 0.7 m of another target's forecast "
        "/ 1 m of a (true) vehicle position"
        + (f"; the true futures give {h['true_future_collision_rates']['col_pp']:.3f} / "
           f"{h['true_future_collision_rates']['col_pv']:.3f}" if h.get("true_future_collision_rates") else ""),
        f"- Social LSTM: {_SOCIAL.social_cells} x {_SOCIAL.social_cells} = {_SOCIAL.social_cells ** 2} cells over a "
        f"{_SOCIAL.social_size:g} m square around the agent (world-axis-aligned), summed hidden states of the "
        "pedestrians in each cell; "
        f"+ TTC filter: only neighbours with 0 <= TTC < {_SOCIAL.ped_ttc_threshold:g} s "
        f"(d_min {_SOCIAL.ped_d_min:g} m) are pooled",
        "",
    ]
    models = results["models"]

    def table(title: str, order, rule: str, with_paper: bool):
        rows = ordered(models, order)
        if not rows:
            return
        lines.append(f"## {title}")
        lines.append("")
        cols = ["model", "seeds", "ADE", "FDE", "MHD", "MHD-std", "SE", "HE", "NLL", "cal 1σ", "cal 2σ", "cal 3σ",
                "col pp", "col pv"]
        if with_paper:
            cols += ["paper ADE/FDE/MHD/SE/HE"]
        lines.append("| " + " | ".join(cols) + " |")
        lines.append("|" + "---|" * len(cols))
        for m in rows:
            r = models[m]["metrics"][rule]
            g = models[m]["metrics"]["deterministic"]
            cells = [models[m]["label"], str(len(models[m]["checkpoints"]))]
            cells += [_fmt(r.get(k)) for k in ("ade", "fde", "mhd", "mhd_std", "se")] + [_fmt(r.get("he"), 1)]
            cells += [_fmt(g.get(k)) for k in ("nll", "cal1", "cal2", "cal3")]
            cells += [_fmt(r.get(k)) for k in ("col_pp", "col_pv")]
            if with_paper:
                cells.append(" / ".join(f"{v:g}" for v in PAPER[base_model(m)]) if base_model(m) in PAPER else "—")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")

    n = h["samples"]
    table(f"Table I, best-of-{n} joint (the paper's protocol for selection)", TABLE_I, "joint", True)
    table("Table I, deterministic (mean rollout)", TABLE_I, "deterministic", False)
    table(f"Table I, best-of-{n} per agent", TABLE_I, "per-agent", False)
    table(f"Table II, best-of-{n} joint", TABLE_II, "joint", True)
    table("Table II, deterministic", TABLE_II, "deterministic", False)
    grouped = [m for m in ordered(models, TABLE_I + ("social-lstm-ttc",)) if "n_pgrid" in models[m]["metrics"]["joint"]]
    if grouped:
        j0 = models[grouped[0]]["metrics"]["joint"]

        def cnt(g: str) -> int:
            return int(j0[f"n_{g}"]["mean"]) if f"n_{g}" in j0 else 0

        lines.append(
            f"## ADE / FDE by interaction-grid occupancy at the forecast frame (best-of-{n} joint | deterministic)"
        )
        lines.append("")
        lines.append(
            "Per-target means (not per window) over the targets whose pedestrian grid is non-empty ("
            + f"{cnt('pgrid')} targets), whose vehicle grid is non-empty ({cnt('vgrid')}), "
            f"and whose two grids are empty ({cnt('nogrid')})."
        )
        lines.append("")
        lines.append("| model | seeds | "
                     + " | ".join(f"{GRID_GROUPS[g]}: joint ADE / FDE ‖ det. ADE / FDE" for g in GRID_GROUPS) + " |")
        lines.append("|" + "---|" * (2 + len(GRID_GROUPS)))
        for m in grouped:
            mm = models[m]["metrics"]
            cells = [models[m]["label"], str(len(models[m]["checkpoints"]))]
            for g in GRID_GROUPS:
                cells.append(" | ".join(f"{_fmt(mm[r].get('ade_' + g))} / {_fmt(mm[r].get('fde_' + g))}"
                                        for r in ("joint", "deterministic")).replace(" | ", " ‖ "))
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    scale_txt = [
        f"{models[m]['label']} {', '.join(f'{v:g}' for v in models[m]['sample_scale'])}"
        for m in models
        if any(v is not None for v in models[m].get("sample_scale", []))
    ]
    if scale_txt:
        lines.append("sample_scale of the learned checkpoints (one per training seed; noise factor of the coherent "
                     "sampled rollouts, fitted on validation): " + "; ".join(scale_txt) + ".")
        lines.append("")
    lines.append("Linear regression is deterministic: its three rows are the same forecast. Constant velocity: "
                 "deterministic = no noise; best-of-N samples heading/speed noise fitted on validation.")
    lines.append("The paper's numbers come from its reference code's rollout (see the protocol note in "
                 "predictor/rollout.py), not from this leak-free protocol.")
    return "\n".join(lines) + "\n"


def render_csv(results: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["model", "rule", "metric", "mean", "std", "seeds", "split", "windows", "protocol", "samples",
                "sampling_seed"])
    h = results["header"]
    for m, d in results["models"].items():
        for rule, ms in d["metrics"].items():
            for k, c in ms.items():
                w.writerow([m, rule, k, f"{c['mean']:.6f}", f"{c['std']:.6f}", c["n"], h["split"], h["windows"],
                            h["protocol"], h["samples"], h["sampling_seed"]])
    return buf.getvalue()


def _atomic_write(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def base_model(name: str) -> str:
    """The model of a ``--runs`` name: ``MODEL`` or ``MODEL@VARIANT`` (e.g. ``pcg@noise`` for the
    noise-trained PV-CG beside the clean-trained ``pcg``)."""
    return name.split("@", 1)[0]


def run_label(name: str) -> str:
    """Table label of a ``--runs`` name: the model's label, with the variant in brackets."""
    base, _, variant = name.partition("@")
    label = MODEL_LABELS.get(base, base)
    return f"{label} [{variant}]" if variant else label


def ordered(names, order) -> list[str]:
    """``names`` (an iterable or dict of ``--runs`` names) in table order: by ``order`` of their base
    model, variants after the plain model, in the order given."""
    names = list(names)
    out = []
    for m in order:
        out += [n for n in names if base_model(n) == m]
    return out


def parse_runs(specs: list[str]) -> dict[str, list[str]]:
    """['pcg=a.pt,b.pt', ...] -> {'pcg': ['a.pt', 'b.pt']}."""
    out: dict[str, list[str]] = {}
    for s in specs:
        if "=" not in s:
            raise UsageError(f"--runs entry {s!r} must look like MODEL=CKPT[,CKPT...] "
                             "(a checkpoint file or a bundled name: pv-cg, pv-cg-env-holdout)")
        name, paths = s.split("=", 1)
        out.setdefault(name.strip(), []).extend(p for p in paths.split(",") if p)
    return out


def run_evaluation(runs: dict[str, list[str]], windows, *, note: str, split: str, samples: int = 20, seed: int = 0,
                   protocol: Protocol = Protocol(), command: str = "", log=print, sampling: str = "coherent") -> dict:
    """Evaluate every checkpoint; returns the results dict (header, models)."""
    data = Tensors(windows)
    O = data.obs_len
    tg = data.is_target
    occ_p = float((data.ped_grid[:, O - 1].sum(-1) > 0)[tg].float().mean()) if bool(tg.any()) else float("nan")
    occ_v = float((data.veh_grid[:, O - 1].sum(-1) > 0)[tg].float().mean()) if bool(tg.any()) else float("nan")
    b = data.batch(torch.arange(len(data)))
    true = b["positions"][:, O:].transpose(1, 2)
    veh = (is_vehicle(b["agent_class"]).unsqueeze(1) & b["present"][:, O:]).transpose(1, 2)
    true_col = collision_rates(true, b["is_target"], true, veh) if len(data) else {}
    del b, true, veh
    results = {
        "header": {
            "split": split,
            "data": note,
            "windows": len(windows),
            "targets": int(windows.n_targets.sum()),
            "protocol": protocol.label(),
            "samples": samples,
            "sampling": SAMPLING_LABEL[sampling],
            "sampling_seed": seed,
            "command": command,
            "grid_occupancy": {"ped": occ_p, "veh": occ_v},
            "true_future_collision_rates": true_col,
        },
        "models": {},
    }
    for name, paths in runs.items():
        per_seed, seeds, secs, scales = [], [], [], []
        for p in paths:
            ck = load_checkpoint(p)
            check_windows_match(ck, windows)
            if ck["meta"].get("model", base_model(name)) != base_model(name):
                raise CheckpointError(f"{p} holds model {ck['meta'].get('model')!r}, listed under {name!r} in --runs")
            t0 = time.perf_counter()
            per_seed.append(evaluate_checkpoint(ck, data, n_samples=samples, seed=seed, protocol=protocol,
                                                sampling=sampling))
            secs.append(time.perf_counter() - t0)
            seeds.append(ck["meta"].get("seed"))
            scales.append(sample_scale_of(ck))
            log(f"{name} {p}: det ADE {per_seed[-1]['deterministic']['ade']:.4f}, "
                f"best-of-{samples} joint ADE {per_seed[-1]['joint']['ade']:.4f} ({secs[-1]:.1f} s)")
        results["models"][name] = {
            "label": run_label(name),
            "checkpoints": paths,
            "training_seeds": seeds,
            "sample_scale": scales,
            "eval_seconds": secs,
            "per_seed": per_seed,
            "metrics": aggregate(per_seed),
        }
    return results


def write_results(results: dict, out_dir: str | Path, name: str) -> list[Path]:
    out = Path(out_dir)
    paths = [out / f"{name}.md", out / f"{name}.csv", out / f"{name}.json"]
    _atomic_write(paths[0], render_markdown(results))
    _atomic_write(paths[1], render_csv(results))
    _atomic_write(paths[2], json.dumps(results, indent=1))
    return paths


def parse_noise_levels(text: str) -> list[float]:
    """'0,0.01,0.02' -> [0.0, 0.01, 0.02] (metres); a clear error otherwise."""
    try:
        levels = [float(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        raise UsageError(
            f"--noise: expected comma-separated noise levels in metres, e.g. 0,0.01,0.02, got {text!r}"
        ) from None
    if not levels or any(not math.isfinite(v) or v < 0 for v in levels):
        raise UsageError(f"--noise: noise levels must be finite numbers >= 0 (metres), got {text!r}")
    return levels


def robustness_table(results_by_level: dict[float, dict], noise_model: str) -> dict:
    """{model: {level: {"det_ade", "det_fde", "joint_ade", "joint_fde", each {"mean","std","n"}}}} plus the
    constant-velocity reference at each level."""
    out: dict = {"noise_model": noise_model, "levels": sorted(results_by_level), "models": {}}
    for lv, res in sorted(results_by_level.items()):
        for name, d in res["models"].items():
            m = d["metrics"]
            row = out["models"].setdefault(name, {"label": d["label"], "seeds": len(d["checkpoints"]), "levels": {}})
            row["levels"][f"{lv:g}"] = {
                "det_ade": m["deterministic"].get("ade"), "det_fde": m["deterministic"].get("fde"),
                "joint_ade": m["joint"].get("ade"), "joint_fde": m["joint"].get("fde"),
            }
    return out


def render_robustness(rob: dict, header: dict) -> str:
    levels = [f"{lv:g}" for lv in rob["levels"]]
    cv = rob["models"].get("constant-velocity")
    agents = {"all": "every agent (targets and neighbours)", "targets": "the targets only",
              "neighbours": "the neighbours only"}[header["noise"]["agents"]]
    lines = [
        f"# Robustness to tracking noise: {header['split']} split",
        "",
        f"- data: {header['data']}",
        f"- windows: {header['windows']}; noise: {rob['noise_model']} on the observed positions of "
        f"{agents}, "
        f"levels {', '.join(f'{float(v) * 100:g} cm' for v in levels)}; velocities re-derived from the noisy "
        "positions; the future (scored) is as "
        f"recorded; noise seed {header.get('noise_seed', 0)} (the same noisy tracks for every model)",
        f"- rollout protocol: {header['protocol']}; best-of-{header['samples']} joint = the paper's rule",
        f"- command: `{header['command']}`",
        "",
        "## Deterministic ADE / FDE (m) by noise level"
        + (" (in brackets: ADE relative to constant velocity at the same level)" if cv else ""),
        "",
        "| model | seeds | " + " | ".join(f"{float(v) * 100:g} cm" for v in levels) + " |",
        "|" + "---|" * (2 + len(levels)),
    ]

    def cell(row, lv, a, f, rel=False):
        c = row["levels"].get(lv)
        if not c or not c.get(a):
            return "n/a"
        txt = f"{_fmt(c[a])} / {_fmt(c[f])}"
        if rel and cv and cv["levels"].get(lv, {}).get(a) and c is not cv["levels"].get(lv):
            txt += f" ({c[a]['mean'] / cv['levels'][lv][a]['mean'] - 1:+.0%})"
        return txt

    order = ordered(rob["models"], TABLE_I + ("social-lstm-ttc",))
    order += [m for m in rob["models"] if m not in order]
    for m in order:
        row = rob["models"][m]
        lines.append(f"| {row['label']} | {row['seeds']} | "
                     + " | ".join(cell(row, lv, "det_ade", "det_fde", rel=True) for lv in levels) + " |")
    lines += ["", f"## Best-of-{header['samples']} joint ADE / FDE (m) by noise level", "",
              "| model | seeds | " + " | ".join(f"{float(v) * 100:g} cm" for v in levels) + " |",
              "|" + "---|" * (2 + len(levels))]
    for m in order:
        row = rob["models"][m]
        lines.append(f"| {row['label']} | {row['seeds']} | "
                     + " | ".join(cell(row, lv, "joint_ade", "joint_fde") for lv in levels) + " |")
    return "\n".join(lines) + "\n"


def resolve_checkpoint_path(spec: str) -> str:
    """A checkpoint file, or the name of a bundled checkpoint (``pv-cg``, ``pv-cg-env-holdout``)."""
    from .inference import BUNDLED, bundled_checkpoint

    if not Path(spec).exists() and spec in BUNDLED:
        return str(bundled_checkpoint(spec))
    return spec


def main_evaluate(args) -> int:
    from .history import noisy_windows, rotated_windows
    from .train import load_splits

    torch.set_num_threads(1)
    runs = {name: [resolve_checkpoint_path(p) for p in paths] for name, paths in parse_runs(args.runs).items()}
    protocol = Protocol.parse(args.protocol)
    levels = parse_noise_levels(args.noise)
    _, _, val_ws, test_ws, note = load_splits("none", args.data, scene=args.scene, resample_hz=args.resample,
                                              download=not args.no_download)
    ws = test_ws if args.split == "test" else val_ws
    if args.max_windows:
        ws = ws.subset(np.arange(min(args.max_windows, len(ws))))
    try:
        rotated = rotated_windows(ws, args.rotate, seed=args.noise_seed)
    except ValueError as exc:
        raise UsageError(f"--rotate: {exc}") from None
    if rotated is not ws:
        ws = rotated
        note += (f"; every window rotated about the origin by {args.rotate} degrees" if args.rotate != "random" else
                 f"; every window rotated about the origin by a random angle (seed {args.noise_seed})")
    command = ("python -m predictor " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("__main__.py")
               else "python -m predictor evaluate " + " ".join(f"--runs {r}" for r in args.runs))
    by_level = {}
    for lv in levels:
        noisy = noisy_windows(ws, lv, model=args.noise_model, seed=args.noise_seed, agents=args.noise_agents)
        res = run_evaluation(runs, noisy, note=note, split=args.split, samples=args.samples, seed=args.seed,
                             protocol=protocol, command=command, log=lambda s: print(s, file=sys.stderr),
                             sampling=args.sampling)
        res["header"]["noise"] = {"sigma_m": lv, "model": args.noise_model, "seed": args.noise_seed,
                                  "agents": args.noise_agents}
        tag = "" if args.noise_agents == "all" else f"_{args.noise_agents}"
        name = args.name if lv == 0 else f"{args.name}_{args.noise_model}{lv * 100:g}cm{tag}"
        paths = write_results(res, args.out, name)
        by_level[lv] = res
        if len(levels) == 1:
            print(render_markdown(res))
        print("wrote " + ", ".join(str(p) for p in paths), file=sys.stderr)
    if len(levels) > 1:
        rob = robustness_table(by_level, args.noise_model)
        header = {**by_level[levels[0]]["header"], "noise_seed": args.noise_seed}
        rob["header"] = header
        text = render_robustness(rob, header)
        stem = Path(args.out) / (f"{args.name}_robustness_{args.noise_model}"
                                 + ("" if args.noise_agents == "all" else f"_{args.noise_agents}"))
        _atomic_write(stem.with_suffix(".md"), text)
        _atomic_write(stem.with_suffix(".json"), json.dumps(rob, indent=1))
        print(text)
        print(f"wrote {stem}.md, {stem}.json", file=sys.stderr)
    return 0
