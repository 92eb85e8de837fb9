"""PPO training throughput with the driving study's settings, and what it means for a 1.5 M-step run.

    SHAREDSPACE_DATA=/dir/with/hbs.csv python benchmarks/bench_train.py [--steps 40960] [--forecaster pcg_cached]
        [--json results/agents/bench_train.json]

Trains a fresh policy for ``--steps`` env steps exactly as ``scripts/driving_study.sh`` does (one
process, 8 in-process envs, 1 torch thread, the current recipe's env config, the study's PPO
settings) in a temporary run directory, without validation, and prints env steps per wall-second
and per CPU-second over the first half of the run (building the envs and the model included) and
the second half. With ``pcg_cached`` the first
pass over the train scenarios fills the forecast memo (``benchmarks/bench_env.py``: cold about 10x
slower per step than warm), so the second half is the closer estimate of a long run's rate; the
projected 1.5 M-step time uses it and leaves out the validation evaluations. Target (issue 5): a run
within 2 hours on the 2-core machine. Run it alone: another job on the other core slows it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

#: the driving study's current recipe (scripts/driving_study.sh with docs/driving_study.md's RS)
RECIPE_ENV = {"observation": {"closest_approach": True}, "reward": {"forecast_collision": 0.0}, "random_start_frames": 15}
#: the study's PPO settings, from the file scripts/driving_study.sh trains with (validation and
#: checkpoints off here)
STUDY_PPO = {k: v for k, v in json.loads((Path(__file__).resolve().parents[1] / "scripts" / "driving_study_ppo.json").read_text()).items()
             if k not in ("eval_freq", "eval_start_offsets", "checkpoint_freq")}
RUN_STEPS = 1_500_000


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=40_960, help="env steps to train (default 40960 = 20 updates)")
    ap.add_argument("--forecaster", default="pcg_cached", help="training forecaster (default pcg_cached, the study's)")
    ap.add_argument("--json", help="also write the numbers here (atomically)")
    args = ap.parse_args(argv)
    if args.steps < 2 * STUDY_PPO["n_steps"] * STUDY_PPO["n_envs"]:
        raise SystemExit(f"--steps {args.steps}: need at least two updates ({2 * STUDY_PPO['n_steps'] * STUDY_PPO['n_envs']} steps)")

    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.config import TrainConfig
    from agents.train import train
    from agents.machine import cpu_model, package_versions

    torch.set_num_threads(1)
    marks: list[tuple[int, float, float]] = []  # (env steps, wall s, CPU s) at every rollout end

    class Marks(BaseCallback):
        def _on_rollout_end(self) -> None:
            marks.append((self.num_timesteps, time.perf_counter(), time.process_time()))

        def _on_step(self) -> bool:
            return True

    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(env_config={"forecaster": args.forecaster, **RECIPE_ENV}, total_timesteps=args.steps, seed=0,
                          run_dir=str(Path(tmp) / "run"), eval_freq=0, checkpoint_freq=args.steps, **STUDY_PPO)
        marks.append((0, time.perf_counter(), time.process_time()))
        train(cfg, callbacks=[Marks()])

    half = len(marks) // 2
    phases = {"first half": (marks[0], marks[half]), "second half": (marks[half], marks[-1])}
    rates = {}
    for name, ((s0, w0, c0), (s1, w1, c1)) in phases.items():
        rates[name] = {"steps": s1 - s0, "steps_per_wall_s": round((s1 - s0) / max(w1 - w0, 1e-9), 1),
                       "steps_per_cpu_s": round((s1 - s0) / max(c1 - c0, 1e-9), 1)}
    projected_min = RUN_STEPS / rates["second half"]["steps_per_wall_s"] / 60
    cpu = cpu_model()
    print(f"PPO training throughput ({cpu}, {os.cpu_count()} cores, 1 torch thread, load average {os.getloadavg()[0]:.1f}); "
          f"forecaster {args.forecaster}, {args.steps} env steps")
    for name, r in rates.items():
        print(f"  {name:<12} {r['steps']:>7} steps  {r['steps_per_wall_s']:>7.0f} /wall-s  {r['steps_per_cpu_s']:>7.0f} /CPU-s")
    print(f"  a {RUN_STEPS / 1e6:.1f} M-step run at the second half's rate: {projected_min:.0f} min "
          "(without validation evaluations; target: within 2 h)")
    out = {"command": "python benchmarks/bench_train.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "cpu_model": cpu, "cpu_count": os.cpu_count(), "packages": package_versions(), "load_average_at_end": [round(x, 2) for x in os.getloadavg()],
           "forecaster": args.forecaster, "env_config": cfg.env_config, "ppo": STUDY_PPO, "rates": rates,
           "projected_run_minutes": round(projected_min, 1), "run_steps": RUN_STEPS}
    if args.json:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(Path(args.json), json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
