"""Throughput of SharedSpace-v0 on one CPU core (HBS train scenarios, random actions, resets included).

The headline is steps per CPU-second of this process (``time.process_time``; torch uses one
thread), which other jobs on a shared machine disturb far less than wall time; both are printed.

    SHAREDSPACE_DATA=/dir/with/hbs.csv python benchmarks/bench_env.py [--steps 3000] [--json results/env/bench_env.json]

Reference figures beside ours: the published HBS crowd-navigation env runs about 315 steps per
CPU-second without forecasts and 27-29 with its learned predictor (measured on this machine by the
project). Targets: >= 2,000 steps/s without forecasts, >= 500 with online PCG forecasts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from agents.machine import cpu_model, package_versions

REFERENCE = {"none": "315", "pcg": "27-29", "pcg_cached": "27-29", "constant_velocity": "-", "ground_truth": "-"}
TARGET = {"none": ">= 2000", "pcg": ">= 500"}


def measure(config: dict, steps: int, seed: int = 0, passes: int = 1, safety_filter: dict | None = None) -> tuple[float, float]:
    """(steps per CPU-second, steps per wall-second) of the last of ``passes`` identical runs
    (same seed and actions: later passes see warm caches); ``safety_filter``: options of a
    ``ForecastSafetyFilter`` around the env."""
    import gymnasium as gym
    import numpy as np

    env = gym.make("sharedspace_env:SharedSpace-v0", config=config)  # the module prefix registers the id
    if safety_filter is not None:
        from sharedspace_env.safety import ForecastSafetyFilter

        env = ForecastSafetyFilter(env, **safety_filter)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, 2)).astype(np.float32)
    actions[:, 0] = np.abs(actions[:, 0])  # mostly forward, so episodes are not all stand-stills
    env.reset(seed=seed)
    for a in actions[: min(200, steps)]:  # warm-up: caches, first windows, lazy imports
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    for _ in range(passes):
        env.reset(seed=seed + 1)
        t0, c0 = time.perf_counter(), time.process_time()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return steps / cpu, steps / wall


def time_predict(predictor, agents=(5, 20, 60), repeats: int = 20) -> dict:
    """CPU milliseconds per ``predict`` call with one scene of M agents (15 pedestrian targets at most)."""
    import numpy as np

    rng = np.random.default_rng(0)
    out = {}
    for m in agents:
        pos = rng.uniform(0, 50, (1, 6, m, 2))
        pres = np.ones((1, 6, m), bool)
        cls = np.zeros((1, m), np.int64)
        cls[:, -1] = 1
        tg = np.zeros((1, m), bool)
        tg[:, : min(m - 1, 15)] = True
        predictor.predict(pos, pres, cls, tg)
        t0 = time.process_time()
        for _ in range(repeats):
            predictor.predict(pos, pres, cls, tg)
        out[m] = round((time.process_time() - t0) / repeats * 1000, 2)
    return out


def measure_vec(config: dict, steps: int, n_envs: int, kind: str) -> float:
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    def make():
        return gym.make("sharedspace_env:SharedSpace-v0", config=config)

    cls = DummyVecEnv if kind == "dummy" else SubprocVecEnv
    venv = cls([make] * n_envs)
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(50):
        venv.step(rng.uniform(0, 1, (n_envs, 2)).astype(np.float32))
    t0 = time.perf_counter()
    rounds = max(steps // n_envs, 1)
    for _ in range(rounds):
        venv.step(rng.uniform(0, 1, (n_envs, 2)).astype(np.float32))
    rate = rounds * n_envs / (time.perf_counter() - t0)
    venv.close()
    return rate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="timed steps per configuration (default 3000)")
    parser.add_argument("--pcg-steps", type=int, default=300, help="timed steps for the PCG forecasters")
    parser.add_argument("--json", default=None, help="write the results as JSON here (atomic)")
    parser.add_argument("--no-vec", action="store_true", help="skip the vector-env measurements")
    parser.add_argument("--pedestrians-only", action="store_true",
                        help="only the pedestrian models' rows (paper rules, constant-velocity forecasts)")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from sharedspace_env.env import PAPER_CONFIG

    rows = []

    def row(name, config, steps, note="", passes=1, safety_filter=None):
        per_cpu, per_wall = measure(config, steps, passes=passes, safety_filter=safety_filter)
        fc = config.get("forecaster", "constant_velocity")
        rows.append(
            {
                "setting": name,
                "forecaster": fc,
                "steps_per_cpu_s": round(per_cpu, 1),
                "steps_per_wall_s": round(per_wall, 1),
                "reference_steps_per_cpu_s": REFERENCE.get(fc, "-"),
                "target": TARGET.get(fc, "-"),
                "note": note,
            }
        )
        print(
            f"{name:<42}{per_cpu:>8.0f} /CPU-s {per_wall:>8.0f} /wall-s   reference {REFERENCE.get(fc, '-'):>6}   "
            f"target {TARGET.get(fc, '-'):>8}  {note}",
            flush=True,
        )

    print(f"SharedSpace-v0 throughput, one core ({cpu_model()}, torch threads 1, load average {os.getloadavg()[0]:.1f})")
    paper_cv = {**PAPER_CONFIG, "forecaster": "constant_velocity"}
    for model in ("replay", "yield", "social_force"):  # config["pedestrians"]
        row(f"paper rules, constant velocity, {model} pedestrians", {**paper_cv, "pedestrians": model}, args.steps,
            "pedestrian model")
    if not args.pedestrians_only:
        other_rows(row, rows, args, paper_cv)
    if not (args.no_vec or args.pedestrians_only):
        for kind, n in (("dummy", 4), ("subproc", 2)):
            rate = measure_vec({"forecaster": "none"}, args.steps, n, kind)
            rows.append({"setting": f"{kind} vec env x{n}, no forecasts", "forecaster": "none", "steps_per_s": round(rate, 1), "reference": "-", "target": "-", "note": "total over envs"})
            print(f"{kind + ' vec env x' + str(n) + ', no forecasts':<42}{rate:>10.0f} steps/s   (total over envs; 2 cores shared)", flush=True)
    write_json(args, argv, rows)
    return 0


def other_rows(row, rows: list, args, paper_cv: dict) -> None:
    """Every configuration but the pedestrian models' (``row`` measures one and appends it to ``rows``)."""
    import torch

    from sharedspace_env.env import PAPER_CONFIG

    row("no forecasts (default env)", {"forecaster": "none"}, args.steps)
    row("no forecasts (paper rules: unicycle, circle)", {**PAPER_CONFIG, "forecaster": "none"}, args.steps)
    row("constant-velocity forecasts", {"forecaster": "constant_velocity"}, args.steps)
    row("  paper rules, constant velocity, behind the safety filter", paper_cv, args.steps, "sharedspace_env.safety defaults", safety_filter={})
    row("ground-truth forecasts", {"forecaster": "ground_truth"}, args.steps)
    pcg_note = ""
    try:
        from predictor.inference import Predictor

        predictor = Predictor.load(name="pv-cg-env-holdout")  # the env's default checkpoint
        pcg_note = "bundled pv-cg-env-holdout checkpoint"
    except Exception as exc:  # noqa: BLE001 - report any reason the checkpoint is unavailable
        predictor = None
        print(f"(the trained checkpoint is not available: {exc})")
        try:  # same architecture with untrained weights: the compute cost is the same, the forecasts are not
            from predictor.inference import Predictor
            from predictor.models import ModelConfig, TrajectoryLSTM

            torch.manual_seed(0)
            predictor = Predictor(TrajectoryLSTM(ModelConfig()), name="untrained")
            pcg_note = "UNTRAINED weights: timing only"
        except Exception as exc2:  # noqa: BLE001
            print(f"online PCG: skipped ({exc2})")
    if predictor is not None:
        row("online PCG forecasts", {"forecaster": "pcg", "pcg_predictor": predictor}, args.pcg_steps, pcg_note)
        row("cached PCG (ego-independent), cold memo", {"forecaster": "pcg_cached", "pcg_predictor": predictor}, args.pcg_steps, pcg_note)
        row("cached PCG (ego-independent), warm memo", {"forecaster": "pcg_cached", "pcg_predictor": predictor}, args.pcg_steps, pcg_note + "; 2nd pass over the same episodes", passes=2)
        per_call = time_predict(predictor)
        print("  Predictor.predict per call (B=1), CPU: " + ", ".join(f"M={m}: {ms:.1f} ms" for m, ms in per_call.items()))
        rows.append({"setting": "Predictor.predict per call, B=1", "cpu_ms_by_agents": per_call, "note": pcg_note})


def write_json(args, argv, rows) -> None:
    if args.json:
        path = Path(args.json)
        payload = {
            "command": "python benchmarks/bench_env.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "python": sys.version.split()[0],
            "machine": platform.machine(),
            "cpu_model": cpu_model(),
            "cpu_count": os.cpu_count(),
            "packages": package_versions(),
            "load_average_at_end": [round(x, 2) for x in os.getloadavg()],  # shared machine: other jobs slow these numbers
            "results": rows,
        }
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(path, json.dumps(payload, indent=2) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
