"""The tables of "Pedestrians that react" (docs/driving_study.md) from the result files of
``studies/driving/pedestrians.sh``: every policy under every pedestrian model, and the headline
recipe's runs trained on one model and tested on each (when they exist).

    python -m studies.driving.pedestrian_tables --results results/agents/pedestrians --protocol test
    python -m studies.driving.pedestrian_tables --protocol test_offsets --out results/agents/pedestrians/x.md

Result names are ``agents.evaluate``'s: ``<policy>[_peds-<model>]_<protocol>.json`` (no suffix: replay).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from agents.errors import UserError, command

#: the pedestrian models, in table order
MODELS = ("replay", "yield", "social_force")
#: the baselines' rows after the bundled policies
BASELINE_ROWS = ("human", "constant-speed", "stopped")
#: trained-on prefixes of the headline recipe's runs (studies/driving/reactive_1500k.json) -> the model
#: they were trained among
TRAINED_ON = {"ppo1500k_rp_": "replay", "ppo1500k_yl_": "yield", "ppo1500k_sf_": "social_force"}
#: the headline recipe's 10 M-step runs (trained among replayed pedestrians), tested under every model
HEADLINE_RUNS = "ppo10m_"


def _suffix(model: str) -> str:
    return "" if model == "replay" else f"_peds-{model}"


def _rate(entry: dict[str, Any]) -> str:
    return f"{entry['rate']:.2f} ({entry['count']})"


def _ms(entry: dict[str, Any]) -> str:
    return "-" if entry.get("mean") is None else f"{entry['mean']:.2f} ± {entry['std']:.2f}"


#: the first header cell of each protocol's tables (they are spliced into the README and the driving report)
FIRST_COLUMN = {"test": "policy", "test_offsets": "policy, start offsets 5, 10, 15"}
CROSS_FIRST = {"test": "trained among \\ tested among, HBS test (58 episodes per seed)",
               "test_offsets": "trained among \\ tested among, start offsets 5, 10, 15 (174 episodes per seed)"}
HEADLINE_FIRST = {"test": "`headline` recipe, 10 M steps, HBS test (58 episodes per seed)",
                  "test_offsets": "`headline` recipe, 10 M steps, start offsets 5, 10, 15 (174 episodes per seed)"}
README_FIRST = {"test": "driver, HBS test (58 episodes)",
                "test_offsets": "driver, HBS test from start offsets 5, 10, 15 (174 episodes)"}

COLUMNS = ["policy", "pedestrians", "episodes", "success", "collision (published total)", "unavoidable",
           "avoidable", "after a missed forecast", "timeout", "intrusion %", "pedestrian deviation mean / max m",
           "pedestrians deviated > 0.1 m", "forecast ADE / FDE m"]


def policy_row(label: str, model: str, table: dict[str, Any]) -> list[str]:
    dev = table.get("pedestrian_deviation") or {}
    fs = table.get("forecast_scores")
    n = table["collision"]["count"]
    unavoidable = table.get("collisions_unavoidable")
    return [
        label,
        model,
        str(table["episodes"]),
        _rate(table["success"]),
        _rate(table["collision"]),
        "-" if unavoidable is None else f"{unavoidable} / {n}",
        "-" if unavoidable is None else str(table["collisions_avoidable"]),
        "-" if fs is None else f"{table['collisions_missed_forecast']} / {n}",
        _rate(table["timeout"]),
        _ms(table["intrusion_ratio"]),
        "-" if not dev else f"{dev['mean']:.3f} / {dev['max']:.2f}",
        "-" if not dev else f"{100 * dev['deviated_share']:.1f} %",
        "-" if fs is None else f"{fs['ade']:.2f} / {'-' if fs['fde'] is None else format(fs['fde'], '.2f')}",
    ]


def readme_cell(table: dict[str, Any]) -> str:
    n = table["collision"]["count"]
    unavoidable = table.get("collisions_unavoidable")
    split = "" if unavoidable is None else f" ({unavoidable} unavoidable)"
    dev = table.get("pedestrian_deviation") or {}
    moved = f", {100 * dev['deviated_share']:.0f} % moved" if dev.get("deviated_share") else ""
    return f"success {table['success']['rate']:.2f}, collision {table['collision']['rate']:.2f}: {n}{split}{moved}"


def policy_tables(results: Path, protocol: str) -> tuple[list[list[str]], list[str]]:
    """Rows of every policy found under every model, and the files read."""
    from agents.evaluate import load_result

    names = sorted({re.sub(r"(_peds-[a-z_]+)?_" + re.escape(protocol) + r"\.json$", "", p.name)
                    for p in results.glob(f"*_{protocol}.json")})
    names = [n for n in names if not n.startswith((*TRAINED_ON, HEADLINE_RUNS))]  # the runs have their own tables
    order = sorted(names, key=lambda n: (n in BASELINE_ROWS, BASELINE_ROWS.index(n) if n in BASELINE_ROWS else 0, n))
    rows, files = [], []
    for name in order:
        for model in MODELS:
            path = results / f"{name}{_suffix(model)}_{protocol}.json"
            if path.exists():
                rows.append(policy_row(name, model, load_result(path)["table"]))
                files.append(str(path))
    return rows, files


def cross_cell(tables: list[dict[str, Any]]) -> str:
    """One trained-among x tested-among cell from the seeds' result tables: success and collision rate
    as mean ± std over the seeds, then pooled over every episode: successes with their 95 %
    Clopper-Pearson interval, and the collisions with how many the car could have avoided."""
    import numpy as np

    from sharedspace_env.metrics import clopper_pearson

    s = np.array([t["success"]["rate"] for t in tables])
    c = np.array([t["collision"]["rate"] for t in tables])
    k, n = sum(t["success"]["count"] for t in tables), sum(t["episodes"] for t in tables)
    lo, hi = clopper_pearson(k, n)
    hits = sum(t["collision"]["count"] for t in tables)
    avoidable = [t.get("collisions_avoidable") for t in tables]
    split = "" if None in avoidable else f" ({sum(avoidable)} avoidable)"
    intrusion = [t.get("intrusion_ratio", {}).get("mean") for t in tables]
    into = "" if None in intrusion else f", intrusion {np.mean(intrusion):.1f} %"
    return (f"success {s.mean():.2f} ± {s.std():.2f}, collision {c.mean():.2f} ± {c.std():.2f} "
            f"({len(tables)} seed{'' if len(tables) == 1 else 's'}); "
            f"pooled {k / n:.3f} [{lo:.3f}, {hi:.3f}], {hits} collisions{split}{into}")


def _seed_tables(results: Path, prefix: str, forecaster: str, protocol: str
                 ) -> tuple[dict[str, list[dict[str, Any]]], list[str]]:
    """The result tables of the runs ``<prefix>pcg_cached_s*`` tested with ``forecaster``, per pedestrian
    model tested among (only models with a result), and the files read."""
    from agents.evaluate import load_result

    by_model: dict[str, list[dict[str, Any]]] = {}
    files: list[str] = []
    for model in MODELS:
        for path in sorted(results.glob(f"{prefix}pcg_cached_s*_eval-{forecaster}{_suffix(model)}_{protocol}.json")):
            by_model.setdefault(model, []).append(load_result(path)["table"])
            files.append(str(path))
    return by_model, files


def _model_table(first: str, rows: dict[str, dict[str, list[dict[str, Any]]]]) -> list[str]:
    """A table with one column per model tested among: ``rows`` label -> :func:`_seed_tables`' dict."""
    lines = [f"| {first} | " + " | ".join(MODELS) + " |", "|---|" + "---|" * len(MODELS)]
    for label, by_model in rows.items():
        cells = [cross_cell(by_model[m]) if m in by_model else "-" for m in MODELS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def cross_table(results: Path, protocol: str, forecaster: str = "pcg") -> tuple[list[str], list[str]]:
    """Trained among X (rows), tested among Y (columns) with ``forecaster`` (the result names'
    ``_eval-<forecaster>``): one :func:`cross_cell` per pair; the rows and the files read (empty when
    no run was evaluated)."""
    rows, files = {}, []
    for prefix, trained in TRAINED_ON.items():
        rows[trained], read = _seed_tables(results, prefix, forecaster, protocol)
        files += read
    if not files:
        return [], []
    first = CROSS_FIRST.get(protocol, f"trained among \\ tested among ({protocol})")
    if forecaster != "pcg":
        first += f", tested with {forecaster}"
    return _model_table(first, {m: rows.get(m, {}) for m in MODELS}), files


def headline_table(results: Path, protocol: str) -> tuple[list[str], list[str]]:
    """The headline recipe's 10 M-step runs under each model: one :func:`cross_cell` per model over
    their seeds; the rows and the files read (empty when none was evaluated)."""
    by_model, files = _seed_tables(results, HEADLINE_RUNS, "pcg", protocol)
    if not files:
        return [], []
    first = HEADLINE_FIRST.get(protocol, f"headline recipe, 10 M steps ({protocol})")
    return _model_table(first, {"trained among replay": by_model}), files


def markdown(results: Path, protocol: str) -> str:
    from agents.evaluate import load_result

    rows, files = policy_tables(results, protocol)
    if not rows:
        raise UserError(f"{results}: no result files *_{protocol}.json (run studies/driving/pedestrians.sh)")
    what = ("the 58 HBS test scenarios" if protocol == "test"
            else "the 58 HBS test scenarios from start offsets 5, 10, 15")
    lines = [f"Policies under each pedestrian model, {what} (deterministic policies; "
             "`bash studies/driving/pedestrians.sh`; definitions: sharedspace_env.metrics).", ""]
    # the README's summary: one row per driver, one column per model
    names = list(dict.fromkeys(r[0] for r in rows))
    lines += ["| " + " | ".join([README_FIRST.get(protocol, protocol), *MODELS]) + " |", "|---|" + "---|" * len(MODELS)]
    for name in names:
        cells = []
        for model in MODELS:
            path = results / f"{name}{_suffix(model)}_{protocol}.json"
            cells.append(readme_cell(load_result(path)["table"]) if path.exists() else "-")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Success and collision rates; the collisions as a count, with how many were unavoidable (the "
              "pedestrian appeared on the car, or walked into it standing) and the share of pedestrians moved more "
              "than 0.1 m off their recording.", ""]
    columns = [FIRST_COLUMN.get(protocol, protocol), *COLUMNS[1:]]
    lines += ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    cross, cross_files = cross_table(results, protocol)
    if cross:
        lines += ["", "The headline recipe's settings at 1.5 M env steps, trained among one model (rows; validated "
                  "among it) and tested among each (columns), online PCG forecasts "
                  "(studies/driving/reactive_1500k.json):", ""]
        lines += cross
    cached, cached_files = cross_table(results, protocol, "pcg_cached")
    if cached:
        lines += ["", "The same runs tested with the forecasts they were trained with (`pcg_cached`: the model on "
                  "the crowd without the ego; a diagnostic of the stand-in):", ""]
        lines += cached
    headline, headline_files = headline_table(results, protocol)
    if headline:
        lines += ["", "The headline recipe's 10 M-step runs (trained among replayed pedestrians) under each model, "
                  "online PCG forecasts:", ""]
        lines += headline
    read = files + cross_files + cached_files + headline_files
    lines += ["", "Files: " + ", ".join(Path(f).name for f in read) + "."]
    return "\n".join(lines) + "\n"


@command
def main(argv=None) -> str:
    from agents.errors import ArgumentParser
    from predictor.data.atomic import atomic_write_text

    p = ArgumentParser(prog="python -m studies.driving.pedestrian_tables", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", default="results/agents/pedestrians", help="the result files' directory")
    p.add_argument("--protocol", default="test", help="test (58 episodes) or test_offsets (174)")
    p.add_argument("--out", default=None, help="markdown file to write")
    args = p.parse_args(argv)
    text = markdown(Path(args.results), args.protocol)
    if args.out:
        atomic_write_text(args.out, text)
    print(text)
    return text


if __name__ == "__main__":
    main()
