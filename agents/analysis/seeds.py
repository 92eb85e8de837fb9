"""Tables over many result files of ``agents.evaluate``: mean ± std over training seeds, the seeds'
pooled rates, and measured rows beside the published table.

    python -m agents.evaluate --seeds "headline=results/agents/ppo2rs_pcg_cached_s0_eval-pcg_test.json,..." --out t.md
    python -m agents.evaluate --summarize results/agents/human_test.json results/agents/ppo_paper_pcg_test.json
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from agents.errors import UserError
from agents.evaluate import headline_cells, load_result
from agents.published import PUBLISHED, published_cells


def summary_markdown(paths: Sequence[Path]) -> str:
    """Measured results (files written by this command) next to the published table."""
    cols = ["source", "policy", "episodes", "success", "collision", "timeout", "vehicle coll. + out of bounds",
            "nav time s", "path m", "intrusion %"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for name in PUBLISHED:
        cells = published_cells(name)
        lines.append("| " + " | ".join(["published (T-IV 2024)", name, "58", *cells[:3], "-", *cells[3:]]) + " |")
    for path_ in paths:
        payload = load_result(path_)
        t, proto = payload["table"], payload["protocol"]
        forecaster = proto.get("forecaster") or proto.get("env_config", {}).get("forecaster", "?")
        label = f"{payload['policy']} ({proto.get('rules')}, forecaster {forecaster}, split {proto.get('split')}" + (
            f", start offsets {proto['start_offsets']})" if proto.get("start_offsets") else ")")
        others = t["vehicle_collision"]["count"] + t["out_of_bounds"]["count"]
        cells = headline_cells(t)
        lines.append(
            "| "
            + " | ".join([f"measured: {path_}", label, str(t["episodes"]), *cells[:3], str(others), *cells[3:]])
            + " |"
        )
    notes = (
        "\nMeasured rows: deterministic policy, one episode per scenario (per start offset for the larger "
        "protocol); rates with 95% Clopper-Pearson intervals; metrics as defined in sharedspace_env.metrics. "
        "Collision = pedestrian collision; vehicle collisions and leaving the plaza are counted apart.\n"
    )
    return "\n".join(lines) + "\n" + notes


def seeds_table(groups: dict[str, Sequence[Path]]) -> dict[str, dict[str, Any]]:
    """Across-seed statistics of result files: {label: {metric: {"mean", "std", "min", "max", "values"}}}.

    For every result file (one training seed each) the rate (success, collision, timeout) or the
    per-episode mean (nav time s, path m, intrusion %) is taken; the label's entry is the mean,
    population std, min and max of those per-seed values. All files of a label must hold the same
    protocol (split, start offsets, episode count) or a :class:`UserError` names the odd one.
    """
    out: dict[str, dict[str, Any]] = {}
    for label, paths in groups.items():
        payloads = [load_result(p) for p in paths]
        ref = payloads[0]
        for p, pl in zip(paths, payloads, strict=True):
            for key in ("split", "start_offsets"):
                if pl["protocol"].get(key) != ref["protocol"].get(key):
                    raise UserError(
                        f"{p}: {key} {pl['protocol'].get(key)!r} differs from {paths[0]}'s {ref['protocol'].get(key)!r}"
                    )
            if pl["table"]["episodes"] != ref["table"]["episodes"]:
                raise UserError(f"{p}: {pl['table']['episodes']} episodes, {paths[0]} has {ref['table']['episodes']}")
        entry: dict[str, Any] = {
            "seeds": len(payloads),
            "episodes": ref["table"]["episodes"],
            "files": [str(p) for p in paths],
            "policies": [pl["policy"] for pl in payloads],
        }
        for metric, field_ in (
            ("success", "rate"),
            ("collision", "rate"),
            ("timeout", "rate"),
            ("nav_time", "mean"),
            ("path_length", "mean"),
            ("intrusion_ratio", "mean"),
        ):
            vals = [pl["table"][metric][field_] for pl in payloads]
            vals = [float(v) for v in vals if v is not None]
            entry[metric] = (
                {
                    "mean": float(np.mean(vals)),
                    "std": float(np.std(vals)),
                    "min": min(vals),
                    "max": max(vals),
                    "values": vals,
                }
                if vals
                else None
            )
        entry["pooled"] = _pooled_rates(payloads)
        out[label] = entry
    return out


def _pooled_rates(payloads: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Outcome counts summed over the seeds' result files, with 95 % Clopper-Pearson intervals.

    The interval treats every episode as independent, so it covers the episode noise of the pooled
    estimate, not the spread between training seeds (that is the per-seed std)."""
    from sharedspace_env.metrics import clopper_pearson

    n = sum(int(pl["table"]["episodes"]) for pl in payloads)
    pooled: dict[str, Any] = {"episodes": n}
    for metric in ("success", "collision", "timeout"):
        k = sum(int(pl["table"][metric]["count"]) for pl in payloads)
        pooled[metric] = {
            "count": k,
            "rate": k / n if n else None,
            "ci95": [float(v) for v in clopper_pearson(k, n)] if n else None,
        }
    for key in ("collisions_reversing", "collisions_standing", "collisions_appeared"):  # None when a file predates it
        have = all(key in pl["table"] for pl in payloads)
        pooled[key] = sum(int(pl["table"][key]) for pl in payloads) if have else None
    return pooled


def seeds_markdown(stats: dict[str, dict[str, Any]]) -> str:
    """The :func:`seeds_table` as markdown: mean ± std over seeds [min, max]."""
    cols = [
        "policy",
        "seeds",
        "episodes / seed",
        "success",
        "collision",
        "timeout",
        "nav time s",
        "path m",
        "intrusion %",
    ]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]

    def cell(e, digits=2):
        if e is None:
            return "-"
        return f"{e['mean']:.{digits}f} ± {e['std']:.{digits}f} [{e['min']:.{digits}f}, {e['max']:.{digits}f}]"

    for label, e in stats.items():
        lines.append(
            f"| {label} | {e['seeds']} | {e['episodes']} | "
            + " | ".join(
                cell(e[m]) for m in ("success", "collision", "timeout", "nav_time", "path_length", "intrusion_ratio")
            )
            + " |"
        )
    notes = (
        "\nOne result file per training seed (deterministic policy); each cell is the mean ± population std over "
        "seeds of the per-seed rate or per-seed episode mean, [min, max] over seeds. Files: "
        + "; ".join(f"{k}: {', '.join(v['files'])}" for k, v in stats.items())
        + ".\n"
    )
    pooled = [
        "",
        "Pooled over seeds (all episodes of all seeds; count / episodes, rate, 95 % Clopper-Pearson interval "
        "treating episodes as independent, so it shows the episode noise, not the seed spread):",
        "",
        "| policy | episodes | success | collision | timeout | collisions while reversing | collisions below 0.5 m/s "
        "| collisions with a pedestrian who just appeared |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, e in stats.items():
        pl = e["pooled"]
        diag = [
            "-" if pl.get(k) is None else f"{pl[k]} / {pl['collision']['count']}"
            for k in ("collisions_reversing", "collisions_standing", "collisions_appeared")
        ]
        pooled.append(
            f"| {label} | {pl['episodes']} | "
            + " | ".join(
                f"{pl[m]['count']} ({pl[m]['rate']:.3f} [{pl[m]['ci95'][0]:.3f}, {pl[m]['ci95'][1]:.3f}])"
                if pl[m]["rate"] is not None
                else "-"
                for m in ("success", "collision", "timeout")
            )
            + " | "
            + " | ".join(diag)
            + " |"
        )
    return "\n".join(lines) + "\n" + notes + "\n".join(pooled) + "\n"
