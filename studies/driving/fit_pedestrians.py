"""Fit the defaults of a reactive pedestrian model on HBS training scenarios, and check them on validation.

    python -m studies.driving.fit_pedestrians --model yield                       # the grid on train
    python -m studies.driving.fit_pedestrians --model social_force
    python -m studies.driving.fit_pedestrians --model yield --check validation    # the chosen point on validation
    python -m studies.driving.fit_pedestrians --summary        # the table of docs/environment.md, from the files

Two egos whose motion does not depend on the crowd (:mod:`sharedspace_env.scripted`): a car standing
still from its first decision (the paper's rules: 1 m circle), which the replayed pedestrians walk
into, and the recorded human car (the human-replay rules), around which the recorded pedestrians
already moved as they did. The models react to the ego only where it differs from the recorded car
(:mod:`sharedspace_env.pedestrians`), so the recorded car changes nothing whatever the parameters
(checked here at every grid point: its deviation must be 0). The rule, the smallest disturbance of
the recording that keeps the pedestrians from walking into a standing car:

1. every point of the model's grid (:data:`GRIDS`; the other options at their schema defaults) is
   rolled out on the split's scenarios with both egos;
2. *admissible*: the stopped car is walked into (a pedestrian overlaps it) in at most 2 of every 58
   scenarios (``floor(2 n / 58)`` of the split's ``n``, the target the reactive models must meet on
   the 58 test scenarios), and the recorded car moves no pedestrian off its recording;
3. chosen: the admissible point with the smallest mean deviation of the pedestrians from their
   recording around the stopped car (per scenario, over its pedestrians and decision states;
   averaged over scenarios), compared to the millimetre; ties by fewer walk-ins, then the smaller
   maximum deviation, then grid order.

``anticipation`` is not fitted (a standing car has no velocity to anticipate): 1 s for ``yield``,
0.5 s for ``social_force``, the schema defaults.

The chosen point becomes the model's defaults in ``sharedspace_env.pedestrians`` (a test checks they
agree with ``results/pedestrians/fit_<model>_train.json``). ``--check validation`` rolls the
chosen point out on validation; test numbers are not part of the fit. Results:
``results/pedestrians/fit_<model>_<split>.{json,md}``.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

from agents.errors import UserError, command

#: the fitted options' grids; every other option keeps its schema default
GRIDS: dict[str, dict[str, list]] = {
    "yield": {
        "reaction_distance": [1.0, 1.5, 2.0, 3.0],
        "clearance": [0.0, 0.1, 0.2, 0.4],
        "stop_distance": [0.0, 0.2, 0.5],
    },
    "social_force": {
        "strength": [5.0, 10.0, 25.0, 50.0],
        "range": [0.1, 0.2, 0.3, 0.5],
        "sidestep": [0.0, 0.5, 1.0],
    },
}
#: walk-ins allowed per 58 scenarios
WALK_INS_PER_58 = 2
OUT_DIR = Path("results/pedestrians")


def allowed_walk_ins(n: int) -> int:
    """Walk-in collisions admissible on ``n`` scenarios: ``floor(2 n / 58)``."""
    return (WALK_INS_PER_58 * n) // 58


def _envs():
    import gymnasium as gym

    import sharedspace_env  # noqa: F401 - registers the env
    from sharedspace_env.env import HUMAN_REPLAY_CONFIG, PAPER_CONFIG

    stopped = gym.make("SharedSpace-v0", config={**PAPER_CONFIG, "forecaster": "none"})
    recorded = gym.make("SharedSpace-v0", config=dict(HUMAN_REPLAY_CONFIG))
    return {"stopped": stopped, "recorded": recorded}


def evaluate_point(envs: dict, model_name: str, options: dict, split: str, ids=None) -> dict:
    """Both egos' rollouts of ``{"type": model_name, **options}`` on ``split``: their summaries."""
    from sharedspace_env.pedestrians import make_pedestrian_model
    from sharedspace_env.scripted import scripted_rollout

    out = {}
    for ego, env in envs.items():
        base = env.unwrapped
        base.reset(seed=0)
        scenario_ids = base.scenarios.split_ids(split) if ids is None else ids
        cfg = {**base.config, "pedestrians": {"type": model_name, **options}}
        model = make_pedestrian_model(cfg, base.data_dt, num_envs=len(scenario_ids))
        out[ego] = scripted_rollout(env, model, scenario_ids, ego).summary()
    return out


def choose(points: list[dict], n: int) -> dict | None:
    """The rule of the module docstring over evaluated ``points`` (``{"options", "stopped", "recorded"}``)."""
    ok = [p for p in points if p["stopped"]["collisions"] <= allowed_walk_ins(n)
          and p["recorded"]["max_deviation"] == 0.0]
    if not ok:
        return None
    return min(ok, key=lambda p: (round(p["stopped"]["mean_deviation"], 3), p["stopped"]["collisions"],
                                  p["stopped"]["max_deviation"], points.index(p)))


def markdown(model: str, split: str, replay: dict, points: list[dict], chosen: dict | None, n: int) -> str:
    keys = list(GRIDS[model])
    lines = [f"# Fit of the `{model}` pedestrian model on HBS {split} ({n} scenarios)", "",
             f"Command: `python -m studies.driving.fit_pedestrians --model {model} --split {split}`. Rule: the "
             f"stopped car walked into in at most {allowed_walk_ins(n)} scenarios (2 per 58) and no pedestrian moved "
             "by the recorded car, then the smallest mean deviation around the stopped car (to the millimetre; ties: "
             "fewer walk-ins) "
             "(studies/driving/fit_pedestrians.py).", "",
             f"Replay (no reaction): the stopped car is walked into in {replay['stopped']['collisions']} of {n} "
             "scenarios.", ""]
    if chosen is not None:
        lines += ["Chosen: " + ", ".join(f"`{k}` = {chosen['options'][k]}" for k in keys) + ".", ""]
    else:
        lines += ["No grid point meets the walk-in target.", ""]
    lines += ["| " + " | ".join(keys) + " | stopped car: walk-ins | mean deviation m | max deviation m "
              "| pedestrians deviated > 0.1 m | recorded car: max deviation m |",
              "|" + "---|" * (len(keys) + 5)]
    for p in sorted(points, key=lambda p: (p["stopped"]["collisions"], p["stopped"]["mean_deviation"])):
        mark = " **(chosen)**" if p is chosen else ""
        cells = [str(p["options"][k]) for k in keys]
        st = p["stopped"]
        cells += [f"{st['collisions']}{mark}", f"{st['mean_deviation']:.4f}", f"{st['max_deviation']:.2f}",
                  f"{100 * st['deviated_share']:.2f} %", f"{p['recorded']['max_deviation']:.2g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_table(out_dir: Path = OUT_DIR) -> str:
    """The fits and their validation checks (``results/pedestrians/fit_<model>_{train,validation}.json``)
    as the markdown table of docs/environment.md."""
    lines = ["| model | fitted defaults | train (195): stopped car walked into, replay -> model | mean deviation "
             "there m | validation (48): walked into, replay -> model | mean deviation there m | recorded car: "
             "max deviation m |", "|---|---|---|---|---|---|---|"]
    for model in GRIDS:
        try:
            fit = json.loads((out_dir / f"fit_{model}_train.json").read_text())
            check = json.loads((out_dir / f"fit_{model}_validation.json").read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"{out_dir}: the fit and check of {model!r} are needed ({exc})") from None
        chosen, m, r = fit["chosen"], check["model_result"], check["replay"]
        options = ", ".join(f"`{k}` {v}" for k, v in chosen["options"].items())
        recorded = max(chosen["recorded"]["max_deviation"], m["recorded"]["max_deviation"])
        lines.append(f"| `{model}` | {options} | {fit['replay']['stopped']['collisions']} -> "
                     f"{chosen['stopped']['collisions']} | {chosen['stopped']['mean_deviation']:.3f} | "
                     f"{r['stopped']['collisions']} -> {m['stopped']['collisions']} | "
                     f"{m['stopped']['mean_deviation']:.3f} | {recorded:g} |")
    return "\n".join(lines) + "\n"


def build_parser():
    from agents.errors import ArgumentParser

    p = ArgumentParser(prog="python -m studies.driving.fit_pedestrians", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=None, help=f"the pedestrian model: {', '.join(GRIDS)}")
    p.add_argument("--summary", action="store_true", help="instead: print the table of the fits and checks")
    p.add_argument("--split", default="train", help="the split the grid is fitted on (default train)")
    p.add_argument("--check", default=None, metavar="SPLIT",
                   help="instead of fitting: roll the chosen point of the --split fit out on SPLIT (e.g. validation)")
    p.add_argument("--out-dir", default=str(OUT_DIR), help=f"where the result files go (default {OUT_DIR})")
    p.add_argument("--no-progress", action="store_true")
    return p


@command
def main(argv=None) -> dict:
    from agents.errors import check_choice
    from predictor.data.atomic import atomic_write_text

    parser = build_parser()
    args = parser.parse_args(argv)
    out_dir = Path(args.out_dir)
    if args.summary:
        text = summary_table(out_dir)
        print(text, end="")
        return {"summary": text}
    if args.model is None:
        parser.error("--model is required (or --summary)")
    check_choice("--model", args.model, list(GRIDS))
    envs = _envs()
    fit_path = out_dir / f"fit_{args.model}_{args.split}.json"
    if args.check:
        try:
            fit = json.loads(fit_path.read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"--check needs the fit {fit_path} (run without --check first): {exc}") from None
        if fit["chosen"] is None:
            raise UserError(f"{fit_path}: no grid point was chosen")
        options = fit["chosen"]["options"]
        result = {"model": args.model, "split": args.check, "fitted_on": args.split, "options": options,
                  "replay": evaluate_point(envs, "replay", {}, args.check),
                  "model_result": evaluate_point(envs, args.model, options, args.check)}
        n = result["replay"]["stopped"]["scenarios"]
        result["walk_ins_allowed"] = allowed_walk_ins(n)
        path = out_dir / f"fit_{args.model}_{args.check}.json"
        atomic_write_text(path, json.dumps(result, indent=1) + "\n")
        m, r = result["model_result"], result["replay"]
        print(f"{args.model} on {args.check} ({n} scenarios), options {options}: stopped car walked into in "
              f"{m['stopped']['collisions']} (replay {r['stopped']['collisions']}, allowed {allowed_walk_ins(n)}), "
              f"mean deviation there {m['stopped']['mean_deviation']:.4f} m, "
              f"max {m['stopped']['max_deviation']:.2f} m, "
              f"{100 * m['stopped']['deviated_share']:.2f} % of the pedestrians deviated; around the recorded car "
              f"max deviation {m['recorded']['max_deviation']:.2g} m. Written to {path}")
        return result
    from tqdm import tqdm

    grid = GRIDS[args.model]
    combos = [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]
    replay = evaluate_point(envs, "replay", {}, args.split)
    n = replay["stopped"]["scenarios"]
    points = []
    for options in tqdm(combos, desc=f"fit {args.model} on {args.split}", disable=args.no_progress):
        points.append({"options": options, **evaluate_point(envs, args.model, options, args.split)})
    chosen = choose(points, n)
    result = {"model": args.model, "split": args.split, "grid": grid, "walk_ins_allowed": allowed_walk_ins(n),
              "replay": replay, "points": points, "chosen": chosen}
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(fit_path, json.dumps(result, indent=1) + "\n")
    text = markdown(args.model, args.split, replay, points, chosen, n)
    atomic_write_text(fit_path.with_suffix(".md"), text)
    print(text.split("\n\n")[3] if chosen else "no grid point meets the walk-in target")
    print(f"written to {fit_path} and {fit_path.with_suffix('.md')}")
    return result


if __name__ == "__main__":
    main()
