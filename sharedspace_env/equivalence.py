"""The batched core against the single env: every observation, reward and info value, episode by episode.

    python -m sharedspace_env.equivalence                      # the full check (HBS test split)
    python -m sharedspace_env.equivalence --data dut           # the DUT test scenarios (each on its own scene)
    python -m sharedspace_env.equivalence --forecasters none --rules paper --scenarios 5   # a quick one
    python -m sharedspace_env.equivalence --pedestrians replay,yield,social_force          # reactive crowds too

For each pedestrian model (``config["pedestrians"]``, default ``replay`` only), rule set (``paper`` =
:data:`~sharedspace_env.env.PAPER_CONFIG`, ``bicycle`` = the default config), forecaster and action
sequence, every (test scenario, start frame) episode is run in the
single env (:class:`~sharedspace_env.env.SharedSpaceEnv`, one episode after the other) and in the
batched core (:class:`~sharedspace_env.core.SharedSpaceCore`, all episodes at once, the single env's
actions replayed), and every value is compared: the observation arrays, the reward, ``terminated``
and ``truncated``, and every info entry (numbers within ``--tolerance``, everything else exactly).
Start frames 5 is the published protocol, 5, 10, 15 the larger one. Action sequences: ``random``
(uniform in [-1, 1]^2, a generator per episode) and ``scripted`` (a goal-seeking controller reading
the single env's observation, so that episodes reach the goal too). The human-driver table (the
recorded cars, ``Replay`` action, :data:`~sharedspace_env.env.HUMAN_REPLAY_CONFIG`) must be equal
entry for entry to ``python -m sharedspace_env human``'s, and the scenario draws of seeded resets
(``split`` and ``random_start_frames``) must be the single env's.

Exit status 0 when everything agrees; the report (and ``--json``) gives the largest difference of
every compared quantity.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

FORECASTERS = ("none", "constant_velocity", "ground_truth", "pcg_cached", "pcg")
PEDESTRIANS = ("replay", "yield", "social_force")
RULES = ("paper", "bicycle")
ACTIONS = ("scripted", "random")


def rules_config(rules: str) -> dict:
    """The config of a rule set: ``paper`` (the published benchmark), ``bicycle`` (the env's default
    rules) or ``human`` (the recorded cars)."""
    from .env import HUMAN_REPLAY_CONFIG, PAPER_CONFIG

    return {"paper": dict(PAPER_CONFIG), "bicycle": {}, "human": dict(HUMAN_REPLAY_CONFIG)}[rules]


# ---------------------------------------------------------------------------------------------
# policies (single env side; the core replays the recorded actions)
# ---------------------------------------------------------------------------------------------
def _ego(obs) -> np.ndarray:
    return obs["ego"] if isinstance(obs, dict) else obs[:7]


def random_policy(rng: np.random.Generator, env=None) -> Callable:
    return lambda obs: rng.uniform(-1.0, 1.0, 2)


def scripted_policy(rng: np.random.Generator, env=None) -> Callable:
    """Head for the goal (turn towards its bearing) at 2.5 m/s, 1 m/s within 6 m of it."""
    action_type = getattr(getattr(env, "unwrapped", env), "action_type", None)
    unicycle = hasattr(action_type, "speed_action")

    def act(obs):
        ego = _ego(obs)
        speed, bearing = float(ego[0]), math.atan2(float(ego[4]), float(ego[3]))
        target = 2.5 if float(ego[5]) > 6.0 else 1.0
        if unicycle:  # [speed, heading change]
            turn = bearing / action_type.max_heading_change
            return np.clip([float(action_type.speed_action(target)), turn], -1.0, 1.0)
        return np.clip([(target - speed) / 3.0, 1.5 * bearing], -1.0, 1.0)  # [acceleration, steering]

    return act


def zero_policy(rng, env=None) -> Callable:
    return lambda obs: np.zeros(2)


POLICIES = {"random": random_policy, "scripted": scripted_policy, "zero": zero_policy}


# ---------------------------------------------------------------------------------------------
# running episodes
# ---------------------------------------------------------------------------------------------
@dataclass
class Episode:
    """One episode's outputs: ``obs[0]`` / ``infos[0]`` from the reset, then one entry per step."""

    obs: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    terminated: list = field(default_factory=list)
    truncated: list = field(default_factory=list)
    infos: list = field(default_factory=list)
    actions: list = field(default_factory=list)


def run_single(config: dict, jobs: Sequence[tuple[int, int]], policy: str, progress: bool = False,
               desc: str = "single env") -> list[Episode]:
    """Every job ``(scenario_id, start_frame)`` in the single env, one after the other."""
    from .env import SharedSpaceEnv

    env = SharedSpaceEnv(config=config)
    episodes = []
    it = jobs
    if progress:
        from tqdm import tqdm

        it = tqdm(jobs, desc=desc, unit="episode", leave=False)
    for k, (sid, start) in enumerate(it):
        act = POLICIES[policy](np.random.default_rng([k, 7]), env)
        obs, info = env.reset(seed=0, options={"scenario_id": int(sid), "start_frame": int(start)})
        ep = Episode([obs], [], [], [], [info])
        while True:
            a = np.asarray(act(obs), dtype=np.float32)
            obs, r, term, trunc, info = env.step(a)
            ep.actions.append(a)
            ep.obs.append(obs)
            ep.rewards.append(float(r))
            ep.terminated.append(bool(term))
            ep.truncated.append(bool(trunc))
            ep.infos.append(info)
            if term or trunc:
                break
        episodes.append(ep)
    env.close()
    return episodes


def run_core(config: dict, jobs: Sequence[tuple[int, int]], actions: Sequence[Sequence[np.ndarray]], *,
             forecast_cache_dir=None, progress: bool = False) -> list[Episode]:
    """The same jobs in the batched core, all at once; ``actions[k]`` is replayed in job ``k``."""
    from .core import CoreSpec, SharedSpaceCore, info_dicts

    n = len(jobs)
    spec = CoreSpec.from_env_config(config)
    core = SharedSpaceCore(spec, n, forecast_cache_dir=forecast_cache_dir, progress=progress)
    flat = core.spec.flatten

    def take(obs, j):
        return obs[j].copy() if flat else {k: v[j].copy() for k, v in obs.items()}

    res = core.reset(seeds=[0] * n, scenario_ids=[int(s) for s, _ in jobs], start_frames=[int(f) for _, f in jobs])
    infos = info_dicts(res.info, n)
    episodes = [Episode([take(res.obs, k)], [], [], [], [infos[k]]) for k in range(n)]
    live = np.ones(n, bool)
    T = max(len(a) for a in actions)
    for t in range(T):
        batch = np.zeros((n, 2), np.float32)
        for k in np.nonzero(live)[0]:
            batch[k] = actions[k][t]
        out = core.step(batch, autoreset="next_step")
        infos = info_dicts(out.info, len(out.stepped))
        for j, k in enumerate(out.stepped):
            if not live[k]:
                continue
            ep = episodes[k]
            ep.obs.append(take(out.obs, j))
            ep.rewards.append(float(out.reward[j]))
            ep.terminated.append(bool(out.terminated[j]))
            ep.truncated.append(bool(out.truncated[j]))
            ep.infos.append(infos[j])
            if out.terminated[j] or out.truncated[j]:
                live[k] = False
        if not live.any():
            break
    return episodes


# ---------------------------------------------------------------------------------------------
# comparing
# ---------------------------------------------------------------------------------------------
@dataclass
class Comparison:
    """Largest differences between two sets of episodes, and the mismatches of exact quantities."""

    episodes: int = 0
    steps: int = 0
    max_diff: dict = field(default_factory=dict)  # quantity -> largest |single - core|
    mismatches: list = field(default_factory=list)  # (episode, step, quantity, single, core)
    tolerance: float = 1e-6
    outcomes: dict = field(default_factory=dict)  # how the single env's episodes ended

    @property
    def ok(self) -> bool:
        return not self.mismatches and all(v <= self.tolerance for v in self.max_diff.values())

    def _num(self, name: str, a, b, where) -> None:
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        if a.shape != b.shape:
            self.mismatches.append((*where, name + " (shape)", a.shape, b.shape))
            return
        same = (a == b) | (np.isnan(a) & np.isnan(b))  # equal infinities included
        with np.errstate(invalid="ignore"):
            diff = np.where(same, 0.0, np.abs(a - b))
        d = float(diff.max()) if diff.size else 0.0
        if not math.isfinite(d):
            d = math.inf
        self.max_diff[name] = max(self.max_diff.get(name, 0.0), d)
        if d > self.tolerance and len(self.mismatches) < 50:
            self.mismatches.append((*where, name, float(a.ravel()[diff.argmax()]), float(b.ravel()[diff.argmax()])))

    def _exact(self, name: str, a, b, where) -> None:
        self.max_diff.setdefault(name, 0.0)
        if a != b and len(self.mismatches) < 50:
            self.mismatches.append((*where, name, a, b))

    def add(self, single: Episode, core: Episode, episode: int) -> None:
        self.episodes += 1
        self.steps += len(single.rewards)
        last = single.infos[-1]
        ends = ("collision", "vehicle_collision", "is_success", "out_of_bounds", "timeout")
        outcome = next((k for k in ends if last.get(k)), "other")
        self.outcomes[outcome] = self.outcomes.get(outcome, 0) + 1
        if len(single.obs) != len(core.obs):
            self.mismatches.append((episode, None, "episode length", len(single.obs) - 1, len(core.obs) - 1))
        for t, (oa, ob) in enumerate(zip(single.obs, core.obs, strict=False)):
            where = (episode, t)
            if isinstance(oa, dict):
                if oa.keys() != ob.keys():
                    self.mismatches.append((*where, "observation keys", sorted(oa), sorted(ob)))
                    continue
                for key in oa:
                    if oa[key].dtype != ob[key].dtype:
                        self.mismatches.append((*where, f"obs.{key} (dtype)", str(oa[key].dtype), str(ob[key].dtype)))
                    self._num(f"obs.{key}", oa[key], ob[key], where)
            else:
                self._num("obs", oa, ob, where)
        for t, (ra, rb) in enumerate(zip(single.rewards, core.rewards, strict=False)):
            self._num("reward", ra, rb, (episode, t + 1))
        flags = (("terminated", single.terminated, core.terminated), ("truncated", single.truncated, core.truncated))
        for name, xa, xb in flags:
            for t, (a, b) in enumerate(zip(xa, xb, strict=False)):
                self._exact(name, a, b, (episode, t + 1))
        for t, (ia, ib) in enumerate(zip(single.infos, core.infos, strict=False)):
            where = (episode, t)
            if ia.keys() != ib.keys():
                self.mismatches.append((*where, "info keys", sorted(ia), sorted(ib)))
            for key in ia.keys() & ib.keys():
                a, b = ia[key], ib[key]
                if key == "rewards":
                    if a.keys() != b.keys():
                        self.mismatches.append((*where, "info.rewards keys", sorted(a), sorted(b)))
                    for term in a.keys() & b.keys():
                        self._num(f"info.rewards.{term}", a[term], b[term], where)
                elif isinstance(a, dict) and isinstance(b, dict):  # numbers within the tolerance, the rest exactly
                    self._nested(f"info.{key}", a, b, where)
                elif isinstance(a, float) and not isinstance(b, bool):
                    if type(a) is not type(b):
                        self.mismatches.append((*where, f"info.{key} (type)", type(a).__name__, type(b).__name__))
                    self._num(f"info.{key}", a, b, where)
                else:
                    if type(a) is not type(b):
                        self.mismatches.append((*where, f"info.{key} (type)", type(a).__name__, type(b).__name__))
                    self._exact(f"info.{key}", a, b, where)

    def _nested(self, name: str, a: dict, b: dict, where) -> None:
        if a.keys() != b.keys():
            self.mismatches.append((*where, f"{name} keys", sorted(a), sorted(b)))
        for k in a.keys() & b.keys():
            x, y = a[k], b[k]
            if isinstance(x, dict) and isinstance(y, dict):
                self._nested(f"{name}.{k}", x, y, where)
            elif isinstance(x, float) and isinstance(y, float):
                self._num(f"{name}.{k}", x, y, where)
            else:
                if type(x) is not type(y):
                    self.mismatches.append((*where, f"{name}.{k} (type)", type(x).__name__, type(y).__name__))
                self._exact(f"{name}.{k}", x, y, where)

    def summary(self) -> dict:
        return {"episodes": self.episodes, "steps": self.steps, "ok": self.ok, "tolerance": self.tolerance,
                "outcomes": self.outcomes,
                "max_diff": {k: self.max_diff[k] for k in sorted(self.max_diff)},
                "mismatches": [[str(x) for x in m] for m in self.mismatches[:20]]}


def protocol_jobs(scenarios, split: str, start_frames: Sequence[int], limit: int | None = None) -> tuple[list, int]:
    """(jobs (scenario id, start frame) scenario-major, number left out because the car's track is too
    short for the start frame)."""
    ids = scenarios.split_ids(split)
    if limit:
        ids = ids[:limit]
    jobs, skipped = [], 0
    for sid in ids:
        sc = scenarios[int(sid)]
        for f in start_frames:
            try:
                sc.check_start(int(f))
            except ValueError:
                skipped += 1
                continue
            jobs.append((int(sid), int(f)))
    return jobs, skipped


def check_group(config: dict, jobs, policy: str, *, tolerance: float = 1e-6, forecast_cache_dir=None,
                progress: bool = False, desc: str = "") -> Comparison:
    """Run ``jobs`` with ``policy`` in the single env, replay its actions in the core, compare."""
    single = run_single(config, jobs, policy, progress=progress, desc=desc or "single env")
    core = run_core(config, jobs, [e.actions for e in single], forecast_cache_dir=forecast_cache_dir, progress=progress)
    comp = Comparison(tolerance=tolerance)
    for k, (a, b) in enumerate(zip(single, core, strict=True)):
        comp.add(a, b, k)
    return comp


def check_draws(config: dict, seeds: Sequence[int], resets: int = 5) -> list:
    """Scenario draws of seeded resets: single env ``reset(seed=s)`` then ``resets - 1`` unseeded
    resets, against core env ``i`` seeded with ``seeds[i]``. Returns the mismatches."""
    from .core import CoreSpec, SharedSpaceCore
    from .env import SharedSpaceEnv

    env = SharedSpaceEnv(config=config)
    want = []
    for s in seeds:
        seq = []
        for r in range(resets):
            _, info = env.reset(seed=s if r == 0 else None)
            seq.append((info["scenario_id"], info["start_frame"]))
        want.append(seq)
    core = SharedSpaceCore(CoreSpec.from_env_config(config), len(seeds))
    got = [[] for _ in seeds]
    for r in range(resets):
        out = core.reset(seeds=list(seeds) if r == 0 else None)
        for i in range(len(seeds)):
            got[i].append((int(out.info["scenario_id"][i]), int(out.info["start_frame"][i])))
    return [(s, w, g) for s, w, g in zip(seeds, want, got, strict=True) if w != g]


def human_tables(split: str = "test", progress: bool = False, dataset="hbs",
                 pedestrians: str = "replay") -> tuple[dict, dict]:
    """The human-driver summary of the single env (``evaluate_human_driver``) and of the core."""
    from .human import evaluate_human_driver
    from .metrics import EpisodeRecord, summarize

    single, _ = evaluate_human_driver(split, progress=progress, dataset=dataset,
                                      extra_config={"pedestrians": pedestrians})
    config = {**rules_config("human"), "split": split, "dataset": dataset, "pedestrians": pedestrians}
    from .core import CoreSpec

    scenarios = CoreSpec.from_env_config(config).scenarios
    jobs = [(int(s), 5) for s in scenarios.split_ids(split)]
    horizon = max(scenarios[s].max_steps for s, _ in jobs)
    episodes = run_core(config, jobs, [[np.zeros(2, np.float32)] * horizon for _ in jobs])
    dt = float(scenarios.dataset.dt)
    core = summarize([EpisodeRecord.from_infos(e.infos, dt) for e in episodes])
    return single, core


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------
def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m sharedspace_env.equivalence", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default="hbs", help="the dataset: hbs, dut or a CSV path (default hbs)")
    p.add_argument("--split", default="test", help="scenario split (default test: the 58 HBS test scenarios)")
    p.add_argument("--forecasters", default=",".join(FORECASTERS),
                   help=f"comma-separated (default {','.join(FORECASTERS)})")
    p.add_argument("--rules", default=",".join(RULES), help="comma-separated: paper, bicycle (default both)")
    p.add_argument("--pedestrians", default="replay",
                   help=f"comma-separated pedestrian models: {', '.join(PEDESTRIANS)} (default replay)")
    p.add_argument("--actions", default=",".join(ACTIONS), help="comma-separated: scripted, random (default both)")
    p.add_argument("--start-frames", default="5,10,15",
                   help="take-over frames; 5 = the published protocol (default 5,10,15)")
    p.add_argument("--scenarios", type=int, default=None, help="only the first N scenarios of the split")
    p.add_argument("--tolerance", type=float, default=1e-6,
                   help="largest allowed difference of a number (default 1e-6)")
    p.add_argument("--no-human", action="store_true", help="skip the human-driver table")
    p.add_argument("--forecast-cache-dir", default=None,
                   help="directory of the pcg_cached table (default: the user cache)")
    p.add_argument("--json", default=None, help="also write the report as JSON here (atomic)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from predictor.data.errors import user_errors

    with user_errors():
        return _run(args)


def _run(args) -> int:
    forecasters, rules, actions = _csv(args.forecasters), _csv(args.rules), _csv(args.actions)
    models = _csv(args.pedestrians)
    choices = (("forecaster", forecasters, FORECASTERS), ("rules", rules, RULES), ("actions", actions, ACTIONS),
               ("pedestrians", models, PEDESTRIANS))
    for name, values, valid in choices:
        bad = [v for v in values if v not in valid]
        if bad:
            raise SystemExit(f"unknown {name} {bad[0]!r}; expected some of {', '.join(valid)}")
    starts = [int(s) for s in _csv(args.start_frames)]
    progress = not args.no_progress
    from .core import CoreSpec

    report: dict = {"command": "python -m sharedspace_env.equivalence " + " ".join(sys.argv[1:]), "data": args.data,
                    "split": args.split,
                    "start_frames": starts, "tolerance": args.tolerance, "groups": []}
    ok = True
    t0 = time.process_time()
    print(f"{'pedestrians':<13} {'rules':<8} {'forecaster':<18} {'actions':<9} {'episodes':>8} {'steps':>7}  "
          f"{'largest difference':<22} {'result':<9} single env outcomes")
    for model in models:
        for rule in rules:
            for fc in forecasters:
                config = {**rules_config(rule), "forecaster": fc, "split": args.split, "dataset": args.data,
                          "pedestrians": model}
                scenarios = CoreSpec.from_env_config(config).scenarios
                jobs, skipped = protocol_jobs(scenarios, args.split, starts, args.scenarios)
                for act in actions:
                    comp = check_group(config, jobs, act, tolerance=args.tolerance,
                                       forecast_cache_dir=args.forecast_cache_dir, progress=progress,
                                       desc=f"{model}/{rule}/{fc}/{act}")
                    worst = max(comp.max_diff.items(), key=lambda kv: kv[1]) if comp.max_diff else ("-", 0.0)
                    ok &= comp.ok
                    outcomes = ", ".join(f"{k} {v}" for k, v in sorted(comp.outcomes.items()))
                    print(f"{model:<13} {rule:<8} {fc:<18} {act:<9} {comp.episodes:>8} {comp.steps:>7}  "
                          f"{worst[1]:<8.2g} {worst[0]:<13} {'OK' if comp.ok else 'DIFFERENT':<9} {outcomes}",
                          flush=True)
                    for m in comp.mismatches[:5]:
                        print(f"    episode {m[0]} step {m[1]}: {m[2]}: single {m[3]} core {m[4]}")
                    report["groups"].append({"pedestrians": model, "rules": rule, "forecaster": fc, "actions": act,
                                             "jobs_left_out": skipped, **comp.summary()})
    draw_cfg = {**rules_config("paper"), "forecaster": "none", "split": "train", "random_start_frames": 10,
                "dataset": args.data}
    bad_draws = check_draws(draw_cfg, list(range(8)))
    ok &= not bad_draws
    print(f"seeded scenario draws (train split, random_start_frames 10, 8 seeds x 5 resets): "
          f"{'OK' if not bad_draws else 'DIFFERENT ' + str(bad_draws[:2])}")
    report["draws"] = {"ok": not bad_draws, "mismatches": [str(b) for b in bad_draws]}
    if not args.no_human:
        from .metrics import format_table

        report["human"] = {}
        for model in models:
            single, core = human_tables(args.split, progress=progress, dataset=args.data, pedestrians=model)
            same = _same_summary(single, core)
            ok &= same
            print(f"human-driver table ({args.split}, {model} pedestrians): {'identical' if same else 'DIFFERENT'}")
            if model == models[0]:
                print(format_table(core, "through the core:"))
            report["human"][model] = {"identical": same, "core": _jsonable(core), "single": _jsonable(single)}
    report["ok"] = bool(ok)
    report["cpu_seconds"] = round(time.process_time() - t0, 1)
    print(f"{'all equal' if ok else 'DIFFERENCES FOUND'} ({report['cpu_seconds']} CPU-s)")
    if args.json:
        from predictor.data.atomic import atomic_write_text

        atomic_write_text(Path(args.json), json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0 if ok else 1


def _same_summary(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, dict):
            if not _same_summary(x, y):
                return False
        elif isinstance(x, tuple) or isinstance(x, list):
            if len(x) != len(y) or not all(_same_value(u, v) for u, v in zip(x, y, strict=True)):
                return False
        elif not _same_value(x, y):
            return False
    return True


def _same_value(x, y) -> bool:
    return x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


if __name__ == "__main__":
    sys.exit(main())
