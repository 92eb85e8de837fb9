"""Throughput of SharedSpace-v0 on one CPU core: the single env and the batched core, in one run.

The headline is env steps per CPU-second of this process (``time.process_time``; torch uses one
thread), which other jobs on a shared machine disturb far less than wall time; both are recorded.
HBS train scenarios, random mostly-forward actions, resets included (the batched core resets ended
episodes in the same step, as SB3 does).

    SHAREDSPACE_DATA=/dir/with/hbs.csv python benchmarks/bench_env.py [--sizes 1,16,64,256] [--json PATH]

Sections:

1. the single env (``gymnasium.make("SharedSpace-v0")``), as before: every forecaster, default and
   paper rules;
2. the batched core (:class:`sharedspace_env.core.SharedSpaceCore`), paper rules, for N envs stepped
   together: no forecasts, precomputed PCG forecasts (``pcg_cached``: the table of the whole
   recording is loaded from its disk cache, or built first, outside the timing) and online PCG
   (one batched predictor call per step), each with its ratio to the single env with the same
   forecaster and rules measured in this run; without the in-loop forecast diagnostics (training's
   setting, ``forecast_diagnostics=False``), and one row at the largest N with them (evaluation's); the
   online PCG rows give the ceiling the model's matrix products set (:func:`matmul_ceiling`); the
   Gymnasium vector env and the SB3 adapter around the core at the largest N (their per-step
   overhead on top of the core);
3. with ``--pedestrians``: the pedestrian models (``config["pedestrians"]``: replay, yield, social_force)
   in the single env (paper rules, constant-velocity forecasts) and in the batched core (paper rules,
   precomputed PCG forecasts) at the largest N; only this section runs.

Targets (batched core, paper rules): >= 50,000 env steps per CPU-s with precomputed PCG forecasts,
>= 5,000 with online PCG. Reference: the published HBS crowd-navigation env runs about 315 steps per
CPU-second without forecasts and 27-29 with its learned predictor (measured on this machine by the
project).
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
CORE_TARGET = {"pcg_cached": 50_000, "pcg": 5_000}


def _actions(rng, shape):
    import numpy as np

    a = rng.uniform(-1, 1, shape).astype(np.float32)
    a[..., 0] = np.abs(a[..., 0])  # mostly forward, so episodes are not all stand-stills
    return a


def measure(config: dict, steps: int, seed: int = 0, passes: int = 1,
            safety_filter: dict | None = None) -> tuple[float, float]:
    """Single env: (steps per CPU-second, steps per wall-second) of the last of ``passes`` identical
    runs (same seed and actions: later passes see warm caches); ``safety_filter``: options of a
    ``ForecastSafetyFilter`` around the env."""
    import gymnasium as gym
    import numpy as np

    env = gym.make("sharedspace_env:SharedSpace-v0", config=config)  # the module prefix registers the id
    if safety_filter is not None:
        from sharedspace_env.safety import ForecastSafetyFilter

        env = ForecastSafetyFilter(env, **safety_filter)
    actions = _actions(np.random.default_rng(seed), (steps, 2))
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


def measure_batched(config: dict, n: int, steps: int, kind: str = "core", seed: int = 0, scores: bool = False) -> dict:
    """Batched: env steps per CPU-second and per wall-second of ``n`` envs stepped together for about
    ``steps`` env steps (at least 10 batched steps), after 10 warm-up steps. ``kind``: ``"core"``,
    ``"gymnasium"`` (:class:`SharedSpaceVectorEnv`, next-step autoreset) or ``"sb3"``
    (:class:`SharedSpaceVecEnv`). ``scores``: with the in-loop forecast diagnostics (evaluation's
    setting; training's is False)."""
    import numpy as np

    from sharedspace_env.core import CoreSpec, SharedSpaceCore

    c0 = time.process_time()
    if kind == "core":
        core = SharedSpaceCore(CoreSpec.from_env_config(config), n, progress=True, forecast_diagnostics=scores)
        core.reset(seeds=[seed + i for i in range(n)])
        step = lambda a: core.step(a, autoreset="same_step")  # noqa: E731
        table = getattr(core.forecaster, "table", None)
    elif kind == "gymnasium":
        from sharedspace_env.vector import SharedSpaceVectorEnv

        env = SharedSpaceVectorEnv(n, config, progress=True, forecast_diagnostics=scores)
        env.reset(seed=seed)
        step, table = env.step, getattr(env.core.forecaster, "table", None)
    else:
        from sharedspace_env.vector import SharedSpaceVecEnv

        env = SharedSpaceVecEnv(config, n, seed=seed, progress=True, forecast_diagnostics=scores)
        env.reset()
        step, table = env.step, getattr(env.core.forecaster, "table", None)
    setup = time.process_time() - c0
    counted = _count_forecast_rows(core) if kind == "core" else None
    rounds = max(steps // n, 10)
    actions = _actions(np.random.default_rng(seed), (rounds + 10, n, 2))
    for a in actions[:10]:
        step(a)
    if counted is not None:
        counted[0] = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions[10:]:
        step(a)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {"steps_per_cpu_s": round(rounds * n / cpu, 1), "steps_per_wall_s": round(rounds * n / wall, 1),
           "batched_steps": rounds, "setup_cpu_s": round(setup, 2)}
    if counted is not None:
        out["rolled_out_pedestrians_per_env_step"] = round(counted[0] / (rounds * n), 3)
    if table is not None:
        out["forecast_table"] = table.source
    return out


def _count_forecast_rows(core) -> list | None:
    """For the online PCG forecaster: count the pedestrians each batched call rolls out (a one-item
    list, updated in place), by wrapping its :class:`BatchPredictor`; None for other forecasters."""
    batch = getattr(core.forecaster, "batch", None)
    if batch is None:
        return None
    counted = [0]
    predict = batch.predict

    def counting(positions, present, agent_class, targets):
        counted[0] += int((present[:, -1] & (agent_class == 0)).sum())  # rolled: present pedestrians
        return predict(positions, present, agent_class, targets)

    batch.predict = counting
    return counted


def matmul_ceiling(predictor, rows_per_env_step: float, call_rows: int = 512, repeats: int = 40) -> dict | None:
    """The env steps per CPU-second that online PCG could reach if its matrix products were all it did.

    One forecast of one pedestrian embeds and advances the LSTM cell over the 6 observed frames and
    the first 5 forecast steps and applies the output head at each of the 6 forecast steps; its
    multiply-accumulates (MACs) follow from the weight shapes of the numpy rollout. The rate of
    torch's single-threaded matrix product is measured here at the LSTM cell's shape with
    ``call_rows`` rows (about one batched call of 64 envs). Ceiling = MAC rate / (MACs per forecast x
    pedestrians rolled out per env step). None without a bundled fast-path model.
    """
    import torch

    from sharedspace_env.forecasters import FORECAST_HORIZON, OBS_LEN

    fast = getattr(predictor, "_fast", None)
    if fast is None:
        return None
    cells = OBS_LEN + FORECAST_HORIZON - 1
    macs = cells * (fast.W_embed.numel() + fast.W_cell.numel()) + FORECAST_HORIZON * fast.W_head.numel()
    x = torch.randn(call_rows, fast.W_cell.shape[0])
    torch.mm(x, fast.W_cell)
    c0 = time.process_time()
    for _ in range(repeats):
        torch.mm(x, fast.W_cell)
    rate = repeats * x.shape[0] * fast.W_cell.numel() / (time.process_time() - c0)
    return {"macs_per_forecast": int(macs), "matmul_gmac_per_cpu_s": round(rate / 1e9, 2),
            "rolled_out_pedestrians_per_env_step": rows_per_env_step,
            "matmul_ceiling_steps_per_cpu_s": round(rate / (macs * rows_per_env_step), 1)}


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


def _print_rate(name: str, res: dict, tail: str = "") -> None:
    cpu, wall = res["steps_per_cpu_s"], res["steps_per_wall_s"]
    print(f"{name:<52}{cpu:>9.0f} /CPU-s {wall:>8.0f} /wall-s   {tail}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add = parser.add_argument
    add("--steps", type=int, default=3000, help="timed single-env steps per configuration (default 3000)")
    add("--pcg-steps", type=int, default=600, help="timed single-env steps with the PCG forecasters (default 600)")
    add("--sizes", default="1,16,64,256", help="numbers of batched envs (default 1,16,64,256)")
    add("--core-steps", type=int, default=40_000, help="timed env steps per batched configuration (default 40000)")
    add("--core-pcg-steps", type=int, default=4_000, help="the same with online PCG (default 4000)")
    add("--single-only", action="store_true", help="only the single env")
    add("--batched-only", action="store_true", help="only the batched core and the single-env rows it is compared to")
    add("--json", default=None, help="write the results as JSON here (atomic)")
    add("--no-vec", action="store_true", help="skip the SB3 DummyVecEnv/SubprocVecEnv rows of the single env")
    add("--pedestrians", action="store_true", help="only section 3: the pedestrian models, single env and core")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]

    import torch

    torch.set_num_threads(1)
    from sharedspace_env.env import PAPER_CONFIG

    load_start = [round(x, 2) for x in os.getloadavg()]
    print(f"SharedSpace-v0 throughput, one core ({cpu_model()}, torch threads 1, load average {load_start[0]:.1f})")
    rows, single_rate = [], {}
    predictor, pcg_note = _predictor()
    everything = not args.batched_only

    def row(name, config, steps, note="", passes=1, safety_filter=None):
        per_cpu, per_wall = measure(config, steps, passes=passes, safety_filter=safety_filter)
        fc = config.get("forecaster", "constant_velocity")
        fc = fc["type"] if isinstance(fc, dict) else fc
        rows.append({"setting": name, "env": "single", "forecaster": fc, "steps_per_cpu_s": round(per_cpu, 1),
                     "steps_per_wall_s": round(per_wall, 1), "reference_steps_per_cpu_s": REFERENCE.get(fc, "-"),
                     "target": TARGET.get(fc, "-"), "note": note})
        res = {"steps_per_cpu_s": per_cpu, "steps_per_wall_s": per_wall}
        _print_rate(name, res, f"reference {REFERENCE.get(fc, '-'):>6}   target {TARGET.get(fc, '-'):>8}  {note}")
        return per_cpu

    paper = dict(PAPER_CONFIG)
    if args.pedestrians:
        print("\n3. pedestrian models")
        for model in ("replay", "yield", "social_force"):
            row(f"single env, paper rules, constant velocity, {model}",
                {**paper, "forecaster": "constant_velocity", "pedestrians": model}, args.steps)
        if predictor is not None and sizes:
            n = max(sizes)
            for model in ("replay", "yield", "social_force"):
                config = {**paper, "forecaster": {"type": "pcg_cached", "predictor": predictor}, "pedestrians": model}
                res = measure_batched(config, n, args.core_steps)
                rows.append({"setting": f"batched core N={n}, precomputed PCG, {model} pedestrians", "env": "core",
                             "num_envs": n, "forecaster": "pcg_cached", "pedestrians": model, **res})
                _print_rate(f"N={n}, precomputed PCG, {model}", res)
        _write(args, argv, rows, load_start)
        return 0
    print("\n1. single env")
    if everything:
        row("no forecasts (default env)", {"forecaster": "none"}, args.steps)
    single_rate["none"] = row("no forecasts (paper rules: unicycle, circle)", {**paper, "forecaster": "none"},
                              args.steps)
    if everything:
        row("constant-velocity forecasts", {"forecaster": "constant_velocity"}, args.steps)
        paper_cv = {**paper, "forecaster": "constant_velocity"}
        row("paper rules, constant-velocity forecasts", paper_cv, args.steps)
        row("  the same behind the safety filter", paper_cv, args.steps, "sharedspace_env.safety defaults",
            safety_filter={})
        row("ground-truth forecasts", {"forecaster": "ground_truth"}, args.steps)
    if predictor is not None:
        online = {**paper, "forecaster": {"type": "pcg", "predictor": predictor}}
        cached = {**paper, "forecaster": {"type": "pcg_cached", "predictor": predictor}}
        single_rate["pcg"] = row("paper rules, online PCG forecasts", online, args.pcg_steps, pcg_note)
        if everything:
            row("paper rules, cached PCG (ego-independent), cold memo", cached, args.pcg_steps, pcg_note)
        single_rate["pcg_cached"] = row("paper rules, cached PCG (ego-independent), warm memo", cached, args.pcg_steps,
                                        pcg_note + "; 2nd pass over the same episodes", passes=2)
        if everything:
            per_call = time_predict(predictor)
            calls = ", ".join(f"M={m}: {ms:.1f} ms" for m, ms in per_call.items())
            print(f"  Predictor.predict per call (B=1), CPU: {calls}")
            rows.append({"setting": "Predictor.predict per call, B=1", "env": "single", "cpu_ms_by_agents": per_call,
                         "note": pcg_note})
    if not args.no_vec and everything:
        for kind, n in (("dummy", 4), ("subproc", 2)):
            rate = _measure_sb3_vec({"forecaster": "none"}, args.steps, n, kind)
            name = f"{kind} vec env x{n}, no forecasts"
            rows.append({"setting": name, "env": "single", "forecaster": "none", "steps_per_s": round(rate, 1),
                         "note": "total over envs, wall clock"})
            print(f"{name:<52}{rate:>9.0f} steps/s (wall; total over envs; 2 cores shared)", flush=True)

    if not args.single_only:
        print("\n2. batched core, paper rules (ratio = to the single env with the same forecaster and rules above); "
              "no in-loop forecast diagnostics, as in training, unless the row says so")
        settings = [("none", "no forecasts", args.core_steps)]
        if predictor is not None:
            settings += [("pcg_cached", "precomputed PCG forecasts", args.core_steps),
                         ("pcg", "online PCG, one batched call per step", args.core_pcg_steps)]
        for fc, label, steps in settings:
            config = {**paper, "forecaster": {"type": fc, **({"predictor": predictor} if fc != "none" else {})}}
            for n in sizes:
                res = measure_batched(config, n, steps)
                ratio = res["steps_per_cpu_s"] / single_rate[fc] if fc in single_rate else float("nan")
                target = CORE_TARGET.get(fc)
                rows.append({"setting": f"batched core N={n}, {label}", "env": "core", "num_envs": n, "forecaster": fc,
                             **res, "ratio_to_single_env": round(ratio, 2), "target_steps_per_cpu_s": target,
                             "note": pcg_note if fc != "none" else ""})
                goal = f">= {target:,}" if target else "-"
                table = f"   table from {res['forecast_table']}" if "forecast_table" in res else ""
                _print_rate(f"N={n}, {label}", res, f"x{ratio:.1f} single env   target {goal:>9}{table}")
                rolled = res.get("rolled_out_pedestrians_per_env_step")
                ceiling = matmul_ceiling(predictor, rolled) if fc == "pcg" and rolled else None
                if ceiling:
                    rows[-1]["matmul_ceiling"] = ceiling
                    print(f"   {rolled:.2f} pedestrians rolled out per env step x "
                          f"{ceiling['macs_per_forecast']:,} MACs; "
                          f"matrix products at {ceiling['matmul_gmac_per_cpu_s']:.1f} GMAC/CPU-s: at most "
                          f"{ceiling['matmul_ceiling_steps_per_cpu_s']:,.0f} env steps/CPU-s from the products alone",
                          flush=True)
        if predictor is not None and sizes:
            n = max(sizes)
            config = {**paper, "forecaster": {"type": "pcg_cached", "predictor": predictor}}
            res = measure_batched(config, n, args.core_steps, scores=True)
            ratio = res["steps_per_cpu_s"] / single_rate["pcg_cached"]
            rows.append({"setting": f"batched core N={n}, precomputed PCG forecasts, with forecast diagnostics",
                         "env": "core", "num_envs": n, "forecaster": "pcg_cached", "forecast_diagnostics": True, **res,
                         "ratio_to_single_env": round(ratio, 2)})
            _print_rate(f"N={n}, precomputed PCG, with forecast diagnostics", res, f"x{ratio:.1f} single env")
            for kind, label in (("gymnasium", "Gymnasium vector env"), ("sb3", "SB3 VecEnv adapter")):
                res = measure_batched(config, n, args.core_steps, kind=kind)
                ratio = res["steps_per_cpu_s"] / single_rate["pcg_cached"]
                rows.append({"setting": f"{label} N={n}, precomputed PCG forecasts", "env": kind, "num_envs": n,
                             "forecaster": "pcg_cached", **res, "ratio_to_single_env": round(ratio, 2)})
                _print_rate(f"{label} N={n}, precomputed PCG", res, f"x{ratio:.1f} single env")

    _write(args, argv, rows, load_start)
    return 0


def _write(args, argv, rows: list, load_start: list) -> None:
    load_end = [round(x, 2) for x in os.getloadavg()]
    print(f"\nload average at start {load_start}, at end {load_end} (2 cores shared with other jobs)")
    if args.json:
        path = Path(args.json)
        payload = {
            "command": "python benchmarks/bench_env.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "python": sys.version.split()[0],
            "machine": platform.machine(),
            "cpu_model": cpu_model(),
            "cpu_count": os.cpu_count(),
            "packages": package_versions(),
            "load_average_at_start": load_start,
            "load_average_at_end": load_end,  # shared machine: other jobs slow these numbers
            "results": rows,
        }
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(path, json.dumps(payload, indent=2) + "\n")
        print(f"wrote {path}")


def _predictor():
    import torch

    try:
        from predictor.inference import Predictor

        return Predictor.load(name="pv-cg-env-holdout"), "bundled pv-cg-env-holdout checkpoint"  # the env's default
    except Exception as exc:  # noqa: BLE001 - report any reason the checkpoint is unavailable
        print(f"(the trained checkpoint is not available: {exc})")
        try:  # same architecture with untrained weights: the compute cost is the same, the forecasts are not
            from predictor.inference import Predictor
            from predictor.models import ModelConfig, TrajectoryLSTM

            torch.manual_seed(0)
            return Predictor(TrajectoryLSTM(ModelConfig()), name="untrained"), "UNTRAINED weights: timing only"
        except Exception as exc2:  # noqa: BLE001
            print(f"online PCG: skipped ({exc2})")
            return None, ""


def _measure_sb3_vec(config: dict, steps: int, n_envs: int, kind: str) -> float:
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


if __name__ == "__main__":
    sys.exit(main())
