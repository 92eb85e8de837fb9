"""Choose the safety filter's settings on the validation split (never on test).

Reads the ``*_validation_offsets.json`` result files ``agents.evaluate`` wrote into a directory (one
per run and filter setting, ``--safety-filter`` recorded in the file's protocol; files without a
filter are the reference rows), pools each setting's episodes over its runs, and picks the setting
with the highest pooled validation success rate; ties: fewer pedestrian collisions, then the order of
``--prefer`` (settings fixed before any evaluation), then fewer changed actions. The validation
cars fail rarely, so ties are common, and then the setting fixed beforehand is kept.
Writes a markdown table and, beside it, a JSON file with the chosen options.

    python -m agents.analysis.safety_filter results/agents/safety_validation \\
        --out results/agents/safety_filter_validation.md --prefer '{"margin": 0.3, "horizon": 1.0}'
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agents.analysis.episodes import print_and_write
from agents.errors import ArgumentParser, UserError, command
from sharedspace_env.safety import safety_options


def setting_label(options: dict | None) -> str:
    """``"margin 0.3 m, horizon 1 s"`` (plus any other option that differs from the defaults)."""
    if options is None:
        return "no filter"
    options, defaults = safety_options(options), safety_options({})
    extra = [
        f"{k} {options[k]}" for k in sorted(options) if k not in ("margin", "horizon") and options[k] != defaults[k]
    ]
    return ", ".join([f"margin {options['margin']:g} m", f"horizon {options['horizon']:g} s", *extra])


def pool(directory: Path) -> dict[str, dict]:
    """``{label: pooled counts}`` of every validation result file in ``directory``."""
    rows: dict[str, dict] = {}
    files = sorted(directory.glob("*_validation_offsets.json"))
    if not files:
        raise UserError(
            f"{directory}: no *_validation_offsets.json result files (run agents.evaluate "
            "--split validation --start-offsets ... --out-dir there first)"
        )
    for path in files:
        from agents.evaluate import load_result

        payload = load_result(path)
        proto, table = payload["protocol"], payload["table"]
        if proto.get("split") != "validation":
            raise UserError(f"{path}: split {proto.get('split')!r}; only validation results may choose the filter")
        options = proto.get("safety_filter")
        row = rows.setdefault(
            setting_label(options),
            {
                "options": options,
                "runs": [],
                "episodes": 0,
                "success": 0,
                "collision": 0,
                "timeout": 0,
                "interventions": 0,
                "decisions": 0,
            },
        )
        row["runs"].append(str(proto.get("policy", payload["policy"])))
        row["episodes"] += int(table["episodes"])
        for key in ("success", "collision", "timeout"):
            row[key] += int(table[key]["count"])
        sf = table.get("safety_interventions", {"count": 0, "decisions": 0})
        row["interventions"] += int(sf["count"])
        row["decisions"] += int(sf["decisions"])
    return rows


def choose(rows: dict[str, dict], prefer: list[dict]) -> str:
    """Label of the chosen filter setting (see the module docstring for the rule)."""
    filtered = {k: v for k, v in rows.items() if v["options"] is not None}
    if not filtered:
        raise UserError("no result file with a safety filter to choose from")
    order = [setting_label(p) for p in prefer]

    def key(label: str):
        r = filtered[label]
        rank = order.index(label) if label in order else len(order)
        return (
            -r["success"] / r["episodes"],
            r["collision"] / r["episodes"],
            rank,
            r["interventions"] / max(r["decisions"], 1),
        )

    return min(filtered, key=key)


def markdown(rows: dict[str, dict], chosen: str, directory: Path) -> str:
    lines = [
        "| setting | runs | episodes | success | collision | timeout | actions changed |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, r in rows.items():
        n = r["episodes"]
        changed = (
            f"{100 * r['interventions'] / r['decisions']:.1f} %" if r["decisions"] and r["options"] is not None else "-"
        )
        mark = " (chosen)" if label == chosen else ""
        lines.append(
            f"| {label}{mark} | {len(r['runs'])} | {n} | {r['success']} ({r['success'] / n:.3f}) | "
            f"{r['collision']} ({r['collision'] / n:.3f}) | {r['timeout']} ({r['timeout'] / n:.3f}) | {changed} |"
        )
    runs = sorted({p for r in rows.values() for p in r["runs"]})
    files = sum(len(r["runs"]) for r in rows.values())
    return (
        f"Safety filter settings on the validation split (start frames 5, 10 and 15 of every validation car), "
        f"pooled over runs {', '.join(runs)} ({files} result files in `{directory}`). Rule: highest pooled "
        "success; ties: fewer collisions, then the setting fixed beforehand, then fewer changed actions. "
        "The test split was not used.\n\n" + "\n".join(lines) + "\n"
    )


@command
def main(argv: list[str] | None = None) -> str:
    p = ArgumentParser(
        prog="python -m agents.analysis.safety_filter",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("directory", type=Path)
    p.add_argument("--out", type=Path, default=None, help="markdown file; the chosen options go to the .json beside it")
    p.add_argument(
        "--prefer",
        action="append",
        default=[],
        metavar="JSON",
        help="a setting fixed beforehand (tie-break order); may be repeated",
    )
    args = p.parse_args(argv)
    try:
        prefer = [json.loads(t) for t in args.prefer]
        for option in prefer:
            setting_label(option)
    except (json.JSONDecodeError, KeyError, ValueError, TypeError) as exc:
        raise UserError(f"--prefer: expected a JSON object of safety filter options ({exc})") from None
    rows = pool(args.directory)
    chosen = choose(rows, prefer)
    text = markdown(rows, chosen, args.directory)
    print_and_write(text, args.out)
    if args.out:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(
            args.out.with_name(args.out.stem + ".json"),
            json.dumps({"chosen": rows[chosen]["options"], "rows": rows}, indent=1) + "\n",
        )
    return chosen


if __name__ == "__main__":
    main()
