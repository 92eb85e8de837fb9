"""PPO training throughput end to end: the headline recipe on the batched env against the earlier
single-env path, in one run, with the process's memory over each run.

    SHAREDSPACE_DATA=/dir/with/hbs.csv python benchmarks/bench_train.py [--steps 262144] [--baseline-steps 40960]
        [--variants '[{"n_envs": 64}, {"update_threads": 2}]'] [--json results/agents/bench_train.json]

Each row trains a fresh policy from a named recipe (``agents.recipes``) with ``agents.train.train``
in a temporary run directory, validation off and one checkpoint at the end, forecaster
``pcg_cached`` (the recipes' own), and records env steps per wall-second and per CPU-second of this
process (all its threads) over the first half of the run (building the envs, the forecast table
look-ups and the model included) and over the second half (the steady rate a long run sees), and
the resident memory at every rollout end:

1. ``headline-1.5m``: today's path (8 single envs in a ``DummyVecEnv``, 256 steps each per update,
   minibatches of 256, 5 epochs); the first pass over the train scenarios fills the single env's
   forecast memo, so its second half is the warm rate;
2. ``headline``: the headline recipe (the batched core, its PPO settings), and any ``--variants``
   (TrainConfig overrides on top of it, e.g. another ``n_envs`` or ``update_threads``).

Ratios are to row 1's second-half wall rate, measured in the same run. The machine's load average
is recorded: other jobs on the 2 cores slow wall rates (CPU rates much less). Target: >= 6,000 env
steps per wall-second, so that 40 M steps fit in 2 hours. ``--validation`` also times one
validation evaluation of the headline recipe (48 scenarios x start frames 5, 10, 15 in the single
env), the cost a run pays every ``eval_freq`` steps.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

TARGET_STEPS_PER_S = 6_000
BASELINE = "headline-1.5m"


def rss_mb() -> float:
    """Resident memory of this process in MB (``/proc/self/statm``; 0 where unavailable)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return 0.0
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def measure(cfg, label: str) -> dict:
    """Train ``cfg`` (validation off) and return its rates and memory trace."""
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.train import train

    marks: list[tuple[int, float, float, float]] = []  # (env steps, wall s, CPU s, RSS MB) at rollout ends

    class Marks(BaseCallback):
        def _on_rollout_end(self) -> None:
            marks.append((self.num_timesteps, time.perf_counter(), time.process_time(), rss_mb()))

        def _on_step(self) -> bool:
            return True

    marks.append((0, time.perf_counter(), time.process_time(), rss_mb()))
    train(cfg, callbacks=[Marks()])
    if len(marks) < 3:
        raise SystemExit(f"{label}: {cfg.total_timesteps} steps give fewer than 2 updates; raise the step count")
    half = len(marks) // 2
    rates = {}
    for name, (a, b) in {"first half": (marks[0], marks[half]), "second half": (marks[half], marks[-1])}.items():
        steps = b[0] - a[0]
        rates[name] = {"steps": steps, "steps_per_wall_s": round(steps / max(b[1] - a[1], 1e-9), 1),
                       "steps_per_cpu_s": round(steps / max(b[2] - a[2], 1e-9), 1)}
    memory = [round(m[3], 1) for m in marks]
    return {"label": label, "recipe": cfg.recipe, "n_envs": cfg.n_envs, "vec_env": cfg.vec_env,
            "n_steps": cfg.n_steps, "batch_size": cfg.batch_size, "n_epochs": cfg.n_epochs,
            "update_threads": cfg.update_threads, "total_timesteps": cfg.total_timesteps, "rates": rates,
            "rss_mb": {"start": memory[0], "after_first_update": memory[1], "middle": memory[half], "end": memory[-1],
                       "max": max(memory), "growth_second_half": round(memory[-1] - memory[half], 1)},
            "rss_trace_mb": memory}


def time_validation(cfg) -> dict:
    """CPU and wall seconds of one validation evaluation (an untrained policy, the run's protocol) in
    the single env (``dummy`` / ``subproc`` runs) and on the batched core (``batched`` runs)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents import evaluate as ev
    from agents.normalize import MaskedVecNormalize, ObservationNormalizer
    from agents.policy import TrainedPolicy
    from agents.train import make_env, make_model

    venv = MaskedVecNormalize(DummyVecEnv([make_env(cfg.env_id, cfg.env_kwargs_config(cfg.train_split))]))
    model = make_model(cfg.replace(n_envs=1, vec_env="dummy", batch_size=min(cfg.batch_size, cfg.n_steps)), venv)
    env = ev.make_eval_env(cfg.env_id, cfg.env_kwargs_config(cfg.val_split))
    ids = ev.split_scenario_ids(env, cfg.val_split)
    policy = TrainedPolicy.from_model(model, ObservationNormalizer(venv.stats_dict(), env.observation_space))
    ev.run_protocol(env, policy, ids[:2], start_offsets=cfg.eval_start_offsets, progress=False)  # warm-up
    w, c = time.perf_counter(), time.process_time()
    episodes = ev.run_protocol(env, policy, ids, start_offsets=cfg.eval_start_offsets, progress=False)
    out = {"episodes": len(episodes), "decisions": sum(e.steps for e in episodes),
           "single_env": {"wall_s": round(time.perf_counter() - w, 2), "cpu_s": round(time.process_time() - c, 2)}}
    protocol = ev.BatchedProtocol(cfg.env_id, cfg.env_kwargs_config(cfg.val_split))
    protocol.run(policy, ids[:2], start_offsets=cfg.eval_start_offsets)  # warm-up: the core and its tables
    w, c = time.perf_counter(), time.process_time()
    batched = protocol.run(policy, ids, start_offsets=cfg.eval_start_offsets)
    out["batched"] = {"wall_s": round(time.perf_counter() - w, 2), "cpu_s": round(time.process_time() - c, 2)}
    out["same_outcomes"] = [e.outcome for e in batched] == [e.outcome for e in episodes]
    env.close()
    venv.close()
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=262_144, help="env steps of each headline row (default 262144)")
    ap.add_argument("--baseline-steps", type=int, default=40_960,
                    help=f"env steps of the {BASELINE} row (default 40960 = 20 of its updates)")
    ap.add_argument("--variants", default="[]",
                    help="JSON list of TrainConfig overrides on the headline recipe, one row each")
    ap.add_argument("--no-baseline", action="store_true", help=f"skip the {BASELINE} row")
    ap.add_argument("--validation", action="store_true", help="also time one validation evaluation")
    ap.add_argument("--json", help="also write the numbers here (atomically)")
    args = ap.parse_args(argv)
    try:
        variants = json.loads(args.variants)
        if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
            raise ValueError("expected a list of objects")
    except ValueError as exc:
        raise SystemExit(f"--variants {args.variants!r}: {exc}") from None

    import torch

    from agents.machine import cpu_model, package_versions
    from agents.recipes import HEADLINE, load_recipe

    torch.set_num_threads(1)
    load_start = [round(x, 2) for x in os.getloadavg()]
    print(f"PPO end to end ({cpu_model()}, {os.cpu_count()} cores, load average {load_start[0]:.1f} at start)")
    print(f"{'row':<44}{'envs':>6}{'steps':>10}{'1st half /wall-s':>18}{'2nd half /wall-s':>18}{'/CPU-s':>9}"
          f"{'x today':>9}{'RSS MB start-end':>19}")
    rows, base_rate = [], None
    jobs = [] if args.no_baseline else [(f"today: {BASELINE}", load_recipe(BASELINE), {}, args.baseline_steps)]
    jobs.append((f"{HEADLINE} recipe", load_recipe(HEADLINE), {}, args.steps))
    jobs += [(f"{HEADLINE} + {json.dumps(v)}", load_recipe(HEADLINE), v, args.steps) for v in variants]
    with tempfile.TemporaryDirectory() as tmp:
        for k, (label, recipe, overrides, steps) in enumerate(jobs):
            cfg = recipe.train_config(run_dir=str(Path(tmp) / f"run{k}"), total_timesteps=steps, seed=0, eval_freq=0,
                                      checkpoint_freq=steps, **overrides)
            res = measure(cfg, label)
            rate = res["rates"]["second half"]["steps_per_wall_s"]
            if recipe.name == BASELINE and not overrides:
                base_rate = rate
            res["ratio_to_today"] = round(rate / base_rate, 2) if base_rate else None
            rows.append(res)
            ratio = f"x{res['ratio_to_today']:.1f}" if base_rate else "-"
            mem = res["rss_mb"]
            print(f"{label[:43]:<44}{cfg.n_envs:>6}{steps:>10}{res['rates']['first half']['steps_per_wall_s']:>18.0f}"
                  f"{rate:>18.0f}{res['rates']['second half']['steps_per_cpu_s']:>9.0f}{ratio:>9}"
                  f"{mem['start']:>9.0f}-{mem['end']:.0f}", flush=True)
    out = {"command": "python benchmarks/bench_train.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "cpu_model": cpu_model(), "cpu_count": os.cpu_count(), "packages": package_versions(),
           "load_average_at_start": load_start, "target_steps_per_wall_s": TARGET_STEPS_PER_S, "rows": rows}
    headline = next(r for r in rows if r["recipe"] == HEADLINE)
    rate = headline["rates"]["second half"]["steps_per_wall_s"]
    out["hours_for_40m_steps"] = round(40e6 / rate / 3600, 2)
    print(f"headline recipe: {rate:.0f} env steps per wall-s (target >= {TARGET_STEPS_PER_S:,}); 40 M steps in "
          f"{out['hours_for_40m_steps']:.1f} h without validation")
    if args.validation:
        val = time_validation(load_recipe(HEADLINE).train_config(run_dir=str(Path(tempfile.gettempdir()) / "v")))
        out["validation"] = val
        print(f"one validation evaluation ({val['episodes']} episodes, {val['decisions']} decisions): single env "
              f"{val['single_env']['wall_s']:.1f} wall-s ({val['single_env']['cpu_s']:.1f} CPU-s), batched core "
              f"{val['batched']['wall_s']:.1f} wall-s ({val['batched']['cpu_s']:.1f} CPU-s); same outcomes: "
              f"{val['same_outcomes']}")
    out["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    print(f"load average at end {out['load_average_at_end']} (2 cores shared with other jobs)")
    if args.json:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(Path(args.json), json.dumps(out, indent=1) + "\n")
        print(f"wrote {args.json}")
    return out


if __name__ == "__main__":
    main()
