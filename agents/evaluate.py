"""Evaluate a driving policy on every scenario of a SharedSpace-v0 split and print the benchmark table.

    python -m agents.evaluate --policy ppo_paper_pcg                 # the bundled policy, as it was trained
    python -m agents.evaluate --policy runs/my_run --split test      # agents.train's run (its best/)
    python -m agents.evaluate --policy ppo_sharedspace.zip           # an SB3 save (+ _vecnormalize.pkl, _env.json)
    python -m agents.evaluate --policy human --split test
    python -m agents.evaluate --policy constant-speed --start-offsets 5,10,15
    python -m agents.evaluate --policy stopped --pedestrians yield          # pedestrians that react to the car

A trained policy runs on the env it was trained on (env id, rules, env config: its ``config.json`` or
``<stem>_env.json``) with its observation normalisation; a policy trained with ``pcg_cached`` (the
memoised ego-independent PCG forecasts, for training speed) is tested with the online ``pcg`` it
stands in for. ``--rules``, ``--env-config`` and ``--forecaster`` change that; the header printed
before the episodes says what ran. A policy that does not say which env it was trained on, or whose
normalisation statistics are missing, is refused (the error names the flags that say it).

Protocol: one deterministic episode per scenario of the split (the paper's protocol, 58 test
scenarios), in scenario-id order; with ``--start-offsets`` also the larger protocol, one episode per
scenario and start offset. Trained policies act deterministically (the mean action).
Results go to ``<out-dir>/<name>_<split>[_offsets].{json,csv,md}`` (default ``outputs/agents/``, outside
the committed ``results/``; ``<name>``: the policy's, ``_peds-<model>`` appended under a reactive
pedestrian model); a result file of another policy is never overwritten.

Beside the benchmark table, every evaluation prints (and writes into its ``.md``) the diagnostics of
:data:`DIAGNOSTIC_COLUMNS`: the collisions split into unavoidable ones (the pedestrian appeared in the
recording already overlapping the car; it walked into a standing car) and avoidable ones beside the
published total, the collisions that followed a forecast that missed the colliding pedestrian, how far
the pedestrians were off their recording, and the in-loop scores of the forecasts the policy saw
(definitions: :mod:`sharedspace_env.metrics`, :mod:`sharedspace_env.scoring`).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from agents.config import (
    DEFAULT_ENV_ID,
    RULES,
    SPLITS,
    evaluation_env_config,
    forecaster_name,
    merge_env_config,
    resolve_env_config,
    with_forecaster,
)
from agents.errors import ArgumentParser, UserError, check_choice, cli_errors, command, exception_message
from agents.machine import resolve_device
from agents.policy import (  # noqa: F401
    BASELINES,
    ConstantActionPolicy,
    ConstantSpeedPolicy,
    HumanPolicy,
    Policy,
    StoppedPolicy,
    TrainedPolicy,
    bundled_policies,
    human_env_config,
    load_policy,
    resolve_policy_path,
)
from agents.published import PUBLISHED, published_cells  # noqa: F401 - re-exported
from predictor.data.atomic import atomic_write_text

#: the default --out-dir: outside the committed results/ (the studies pass --out-dir results/agents)
OUTPUT_DIR = Path("outputs/agents")


# ---------------------------------------------------------------------------------------------
# Episode records
# ---------------------------------------------------------------------------------------------
@dataclass
class Episode:
    """One evaluated episode: the benchmark's record (``sharedspace_env.metrics.EpisodeRecord``,
    built from the reset info and every step's info) plus what the table does not show."""

    record: Any  # sharedspace_env.metrics.EpisodeRecord
    start_offset: int | None
    outcome: str  # "success", "collision", "vehicle_collision", "out_of_bounds", "timeout" or "other"
    episode_return: float
    interventions: int = 0  # steps whose action a safety filter changed (sharedspace_env.safety)

    @property
    def scenario_id(self) -> int:
        return int(self.record.scenario_id)

    @property
    def steps(self) -> int:
        return int(self.record.steps)

    def to_dict(self) -> dict[str, Any]:
        r = self.record
        return {
            "scenario_id": self.scenario_id,
            "start_offset": self.start_offset,
            "outcome": self.outcome,
            "steps": self.steps,
            "episode_return": self.episode_return,
            "nav_time_s": r.nav_time,
            "path_length_m": r.path_length,
            "intrusion_ratio_pct": r.intrusion_ratio,
            "intrusion_distances_m": np.asarray(r.intrusion_distances).tolist(),
            "intrusion_speeds_mps": np.asarray(r.intrusion_speeds).tolist(),
            "final_speed_mps": r.final_speed,
            "collision_appeared": bool(r.collision and r.collision_appeared),
            "collision_standing": bool(r.collision and r.collision_standing),
            "collision_unavoidable": bool(r.collision and r.collision_unavoidable),
            "collision_forecast_missed": bool(r.collision and r.collision_forecast_missed),
            "pedestrian_mean_deviation_m": r.mean_deviation,
            "pedestrian_max_deviation_m": r.max_deviation,
            "pedestrians_deviated_share": r.deviated_share,
            "forecast_scores": r.forecast_scores,
            "safety_interventions": self.interventions,
        }


def _outcome(info: dict[str, Any]) -> str:
    for key, name in (
        ("is_success", "success"),
        ("vehicle_collision", "vehicle_collision"),
        ("collision", "collision"),
        ("out_of_bounds", "out_of_bounds"),
        ("timeout", "timeout"),
    ):
        if info.get(key):
            return name
    return "other"


# ---------------------------------------------------------------------------------------------
# Running episodes
# ---------------------------------------------------------------------------------------------
def policy_frequency(env) -> float:
    """Decisions per second (2 Hz in SharedSpace-v0)."""
    config = getattr(env.unwrapped, "config", {}) or {}
    return float(config.get("policy_frequency", 2))


def run_episode(
    env,
    policy: Policy,
    scenario_id: int,
    start_offset: int | None = None,
    frames: list | None = None,
    on_step: Callable[[Any, dict[str, Any]], None] | None = None,
) -> Episode:
    """One episode of ``policy`` on ``scenario_id``; appends rendered frames to ``frames`` if given and
    calls ``on_step(env, info)`` after every step (e.g. to record the ego's state) if given."""
    from sharedspace_env.episodes import run_episode as run
    from sharedspace_env.metrics import EpisodeRecord

    try:
        infos, ret = run(env, policy.act, scenario_id, start_frame=start_offset, frames=frames,
                         on_reset=policy.reset, on_step=on_step)
    except KeyError as exc:
        if start_offset is None or "start_frame" not in str(exc):
            raise
        raise RuntimeError(
            f"the env does not accept a start offset (reset option 'start_frame'), which the larger "
            f"protocol needs: {exc}"
        ) from None
    info = infos[-1]
    dt = float(getattr(env.unwrapped, "data_dt", 1.0 / policy_frequency(env)))  # s per decision
    record = EpisodeRecord.from_infos(infos, dt)
    interventions = sum(i.get("safety_filter", {}).get("mode", "pass") != "pass" for i in infos[1:])
    return Episode(
        record=record,
        start_offset=start_offset,
        outcome=_outcome(info),
        episode_return=ret,
        interventions=interventions,
    )


def split_scenario_ids(env, split: str) -> list[int]:
    """Every scenario id of ``split``, sorted, from the env's ``scenarios.split_ids(split)``."""
    base = env.unwrapped
    if not hasattr(base, "scenarios"):
        env.reset(seed=0)  # an env may load its scenarios on first reset
    return sorted(int(i) for i in base.scenarios.split_ids(split))


def make_eval_env(
    env_id: str, env_config: dict[str, Any], render: bool = False, safety_filter: dict[str, Any] | None = None
):
    """``env_config`` complete, split included (see ``agents.config.resolve_env_config``); training-only
    augmentations are switched off (``agents.config.evaluation_env_config``). ``safety_filter``: options
    of a :class:`sharedspace_env.safety.ForecastSafetyFilter` wrapped around the env (None: no filter)."""
    import gymnasium as gym

    env = gym.make(env_id, config=evaluation_env_config(env_config), render_mode="rgb_array" if render else None)
    if safety_filter is not None:
        from sharedspace_env.safety import ForecastSafetyFilter

        env = ForecastSafetyFilter(env, **safety_filter)
    return env


def run_protocol(
    env,
    policy: Policy,
    scenario_ids: Sequence[int],
    start_offsets: Sequence[int | None] = (None,),
    progress: bool = True,
) -> list[Episode]:
    """One episode per (scenario, start offset), scenario-major."""
    from tqdm import tqdm

    jobs = [(sid, off) for sid in scenario_ids for off in start_offsets]
    return [
        run_episode(env, policy, sid, off)
        for sid, off in tqdm(jobs, desc=f"eval {policy.name}", disable=not progress, leave=False)
    ]


class BatchedProtocol:
    """:func:`run_protocol` on the batched core (:mod:`sharedspace_env.core`): the episodes of up to
    ``max_envs`` (scenario, start offset) jobs run together, the policy acting on all their
    observations in one call per step. The core and its tables are built once and reused.

    The core reproduces the single env (``python -m sharedspace_env.equivalence``), so for a policy
    whose action depends only on the observation (``TrainedPolicy``) the episodes are
    :func:`run_protocol`'s on ``make_eval_env(env_id, env_config)``, up to the last float bits of the
    batched policy call. ``env_id``: one the core runs (``SharedSpace-v0``, ``SharedSpacePaper-v0``,
    with or without the ``sharedspace_env:`` prefix).
    """

    def __init__(self, env_id: str, env_config: dict[str, Any], max_envs: int = 256) -> None:
        from sharedspace_env.core import CoreSpec

        name = env_id.split(":", 1)[1] if env_id.startswith("sharedspace_env:") else env_id
        self.spec = CoreSpec.from_env_config(evaluation_env_config(env_config), env=name)
        self.max_envs = int(max_envs)
        self._cores: dict[int, Any] = {}

    def run(self, policy: Policy, scenario_ids: Sequence[int],
            start_offsets: Sequence[int | None] = (None,)) -> list[Episode]:
        """One episode per (scenario, start offset), scenario-major, as :func:`run_protocol`."""
        jobs = [(int(sid), off) for sid in scenario_ids for off in start_offsets]
        episodes: list[Episode] = []
        for first in range(0, len(jobs), self.max_envs):
            episodes += self._run(policy, jobs[first : first + self.max_envs])
        return episodes

    def _run(self, policy: Policy, batch: list[tuple[int, int | None]]) -> list[Episode]:
        from sharedspace_env.core import SharedSpaceCore, info_dicts
        from sharedspace_env.metrics import EpisodeRecord

        n = len(batch)
        if n not in self._cores:
            self._cores[n] = SharedSpaceCore(self.spec, n)
        core = self._cores[n]
        out = core.reset(seeds=[0] * n, scenario_ids=[sid for sid, _ in batch], start_frames=[off for _, off in batch])
        obs = out.obs
        infos = [[info] for info in info_dicts(out.info, n)]
        returns = np.zeros(n)
        live = np.ones(n, bool)
        while live.any():
            actions = np.asarray(policy.act(obs), dtype=np.float64).reshape(n, -1)
            actions[~live] = 0.0  # an ended episode's env is reset by the core; its steps are not recorded
            res = core.step(actions, autoreset="next_step")
            step_infos = info_dicts(res.info, len(res.stepped))
            rows = np.nonzero(live[res.stepped])[0]  # the live episodes' rows of this step
            for j in rows:
                infos[res.stepped[j]].append(step_infos[j])
                returns[res.stepped[j]] += float(res.reward[j])
            live[res.stepped[rows[res.terminated[rows] | res.truncated[rows]]]] = False
            if isinstance(obs, dict):
                obs = {k: v.copy() for k, v in obs.items()}
                for k in obs:
                    obs[k][res.stepped] = res.obs[k]
            else:  # a flat observation
                obs = obs.copy()
                obs[res.stepped] = res.obs
        return [Episode(record=EpisodeRecord.from_infos(infos[e], self.spec.data_dt), start_offset=off,
                        outcome=_outcome(infos[e][-1]), episode_return=float(returns[e]))
                for e, (_, off) in enumerate(batch)]


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------
def _finite_or_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def benchmark_table(episodes: Sequence[Episode]) -> dict[str, Any]:
    """The benchmark's metrics over ``episodes``, as computed by ``sharedspace_env.metrics.summarize``
    (its docstring defines them), made JSON-friendly (mean/std dicts, None when undefined)."""
    from sharedspace_env.metrics import summarize

    summary = summarize([e.record for e in episodes])
    table: dict[str, Any] = {"episodes": summary["episodes"]}
    for name in ("success", "collision", "vehicle_collision", "out_of_bounds", "timeout"):
        entry = summary[name]
        table[name] = {
            "count": int(entry["count"]),
            "rate": float(entry["rate"]),
            "ci95": [float(v) for v in entry["ci95"]],
        }
    table["other"] = {"count": sum(e.outcome == "other" for e in episodes)}
    for key in ("nav_time", "path_length", "intrusion_ratio", "intrusion_min_distance", "intrusion_speed"):
        mean, std = summary[key]
        table[key] = {"mean": _finite_or_none(mean), "std": _finite_or_none(std)}
    table["intrusion_states"] = int(summary["intrusion_states"])
    mean, std = summary["collision_speed"]
    table["collision_speed"] = {"mean": _finite_or_none(mean), "std": _finite_or_none(std)}
    table["collisions_standing"] = int(summary["collisions_standing"])
    table["collisions_reversing"] = int(summary["collisions_reversing"])
    table["collisions_appeared"] = int(summary["collisions_appeared"])
    table["collisions_unavoidable"] = int(summary["collisions_unavoidable"])
    table["collisions_avoidable"] = int(summary["collisions_avoidable"])
    table["collisions_missed_forecast"] = int(summary["collisions_missed_forecast"])
    table["pedestrian_deviation"] = dict(summary["pedestrian_deviation"])
    table["forecast_scores"] = summary["forecast_scores"]
    table["safety_interventions"] = {
        "count": sum(e.interventions for e in episodes),
        "decisions": sum(e.steps for e in episodes),
    }
    returns = np.array([e.episode_return for e in episodes])
    table["mean_return"] = {"mean": float(returns.mean()), "std": float(returns.std())}
    return table


TABLE_COLUMNS = [
    "policy",
    "episodes",
    "success",
    "collision",
    "vehicle collision",
    "out of bounds",
    "timeout",
    "nav time s",
    "path m",
    "intrusion %",
    "min dist in intrusion m",
    "speed at min dist m/s",
]


def _rate_cell(entry: dict[str, Any]) -> str:
    if entry["rate"] is None:
        return "-"
    return f"{entry['rate']:.2f} [{entry['ci95'][0]:.2f}, {entry['ci95'][1]:.2f}]"


def _ms_cell(entry: dict[str, Any]) -> str:
    return "-" if entry["mean"] is None else f"{entry['mean']:.2f} ± {entry['std']:.2f}"


def table_row(name: str, table: dict[str, Any]) -> list[str]:
    return [
        name,
        str(table["episodes"]),
        _rate_cell(table["success"]),
        _rate_cell(table["collision"]),
        _rate_cell(table["vehicle_collision"]),
        _rate_cell(table["out_of_bounds"]),
        _rate_cell(table["timeout"]),
        _ms_cell(table["nav_time"]),
        _ms_cell(table["path_length"]),
        _ms_cell(table["intrusion_ratio"]),
        _ms_cell(table["intrusion_min_distance"]),
        _ms_cell(table["intrusion_speed"]),
    ]


def collision_note(table: dict[str, Any]) -> str:
    """One line on how the pedestrian collisions happened (empty without collisions)."""
    from sharedspace_env.metrics import STANDING_SPEED

    n = table["collision"]["count"]
    if not n:
        return ""
    appeared = table.get("collisions_appeared")
    appeared = (
        ""
        if appeared is None
        else (
            f", {appeared} of {n} with pedestrians who were not in the recording at "
            "the step's decision (they appear within reach of the car)"
        )
    )
    unavoidable = table.get("collisions_unavoidable")
    split = "" if unavoidable is None else f"; unavoidable {unavoidable} of {n}, avoidable {n - unavoidable}"
    return (
        f"\nPedestrian collisions: {table['collisions_standing']} of {n} with the ego below {STANDING_SPEED} m/s "
        f"through the contact step (a pedestrian walked into a standing car), {table['collisions_reversing']} of {n} "
        f"while reversing{appeared}{split}; |ego speed| at collision {_ms_cell(table['collision_speed'])} m/s.\n"
    )


def markdown_table(rows: Sequence[list[str]], columns: Sequence[str] = TABLE_COLUMNS) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


#: the diagnostics table beside the benchmark table (definitions: sharedspace_env.metrics)
DIAGNOSTIC_COLUMNS = [
    "policy",
    "pedestrians",
    "collisions (published total)",
    "unavoidable: appeared on the car",
    "unavoidable: walked into a standing car",
    "avoidable",
    "after a missed forecast",
    "pedestrian deviation mean / max m",
    "pedestrians deviated > 0.1 m",
    "forecast ADE / FDE m",
    "forecast NLL",
    "forecast 1/2/3-sigma coverage %",
]


def diagnostics_row(name: str, table: dict[str, Any], pedestrians: str = "replay") -> list[str]:
    """A row of :data:`DIAGNOSTIC_COLUMNS` for a :func:`benchmark_table` (``"-"`` where a file predates a figure)."""
    n = table["collision"]["count"]

    def count(key: str) -> str:
        return "-" if table.get(key) is None else str(table[key])

    dev = table.get("pedestrian_deviation")
    fs = table.get("forecast_scores")
    missed = count("collisions_missed_forecast") if fs is not None else "-"
    cells = [
        name,
        pedestrians,
        str(n),
        count("collisions_appeared"),
        count("collisions_standing"),
        count("collisions_avoidable"),
        missed,
        "-" if dev is None else f"{dev['mean']:.3f} / {dev['max']:.2f}",
        "-" if dev is None else f"{100 * dev['deviated_share']:.1f} %",
    ]
    if fs is None:
        cells += ["-", "-", "-"]
    else:
        fde = "-" if fs["fde"] is None else f"{fs['fde']:.2f}"
        cells.append(f"{fs['ade']:.2f} / {fde}")
        cells.append("-" if fs["nll"] is None else f"{fs['nll']:.2f}")
        cells.append("-" if fs["coverage"] is None else " / ".join(f"{100 * v:.0f}" for v in fs["coverage"].values()))
    return cells


def episodes_csv(episodes: Sequence[Episode]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(
        [
            "scenario_id",
            "start_offset",
            "outcome",
            "steps",
            "nav_time_s",
            "path_length_m",
            "episode_return",
            "intrusion_ratio_pct",
            "min_intrusion_distance_m",
            "final_speed_mps",
        ]
    )
    for e in episodes:
        r = e.record
        writer.writerow(
            [
                e.scenario_id,
                "" if e.start_offset is None else e.start_offset,
                e.outcome,
                e.steps,
                f"{r.nav_time:.3f}",
                f"{r.path_length:.3f}",
                f"{e.episode_return:.4f}",
                f"{r.intrusion_ratio:.3f}",
                f"{np.min(r.intrusion_distances):.3f}" if len(r.intrusion_distances) else "",
                f"{r.final_speed:.3f}",
            ]
        )
    return buf.getvalue()


def result_owner(path: Path) -> str | None:
    """The ``--policy`` that wrote the result file ``path`` (None: no such file, or it does not say)."""
    try:
        return json.loads(path.read_text())["protocol"]["policy"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def check_result_stem(out_stem: Path, policy: str | None) -> None:
    """A :class:`UserError` when ``<stem>.json`` holds the results of a policy other than ``policy``
    (result files are never overwritten by another policy's)."""
    path = out_stem.with_name(out_stem.name + ".json")
    owner = result_owner(path)
    if policy is not None and owner is not None and _same_policy(owner, policy) is False:
        raise UserError(
            f"{path} holds the results of policy {owner!r}; not overwriting them with {policy!r}'s "
            "(pass --name NAME or --out-dir DIR)"
        )


def _same_policy(a: str, b: str) -> bool:
    return a.rstrip("/") == b.rstrip("/")


def write_results(out_stem: Path, name: str, protocol: dict[str, Any], episodes: Sequence[Episode]) -> dict[str, Any]:
    """Write ``<stem>.json``, ``<stem>.csv`` and ``<stem>.md`` atomically; return the JSON payload.
    The suffixes are appended, so a stem with dots (``margin0.3_test``) keeps its whole name. Files that
    hold another policy's results (``protocol["policy"]``) are not overwritten (:func:`check_result_stem`)."""
    check_result_stem(out_stem, protocol.get("policy"))
    table = benchmark_table(episodes)
    payload = {
        "policy": name,
        "protocol": protocol,
        "metrics": "sharedspace_env.metrics.summarize",
        "table": table,
        "episodes": [e.to_dict() for e in episodes],
    }
    out_stem.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_stem.with_name(out_stem.name + ".json"), json.dumps(payload, indent=1) + "\n")
    atomic_write_text(out_stem.with_name(out_stem.name + ".csv"), episodes_csv(episodes))
    md = (f"Protocol: {json.dumps(protocol)}\n\n" + markdown_table([table_row(name, table)]) + collision_note(table)
          + "\n" + markdown_table([diagnostics_row(name, table, protocol.get("pedestrians", "replay"))],
                                  DIAGNOSTIC_COLUMNS))
    atomic_write_text(out_stem.with_name(out_stem.name + ".md"), md)
    return payload


def headline_cells(table: dict[str, Any]) -> list[str]:
    """The same six cells of a measured benchmark table (rates with their 95 % intervals)."""
    return [
        _rate_cell(table["success"]),
        _rate_cell(table["collision"]),
        _rate_cell(table["timeout"]),
        _ms_cell(table["nav_time"]),
        _ms_cell(table["path_length"]),
        _ms_cell(table["intrusion_ratio"]),
    ]


def load_result(path_: str | Path) -> dict[str, Any]:
    """A result JSON written by :func:`main` (``{"policy", "protocol", "table", "episodes", ...}``); a file that
    is unreadable, not JSON or lacks ``table`` / ``protocol`` is a :class:`UserError` naming it."""
    try:
        payload = json.loads(Path(path_).read_text())
        payload["table"], payload["protocol"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise UserError(f"{path_}: not a result file of agents.evaluate ({exc})") from None
    return payload


# ---------------------------------------------------------------------------------------------
# What an evaluation runs: the env a policy was trained on, unless told otherwise
# ---------------------------------------------------------------------------------------------
@dataclass
class EvaluationSetup:
    """The env an evaluation runs: ``gymnasium.make(env_id, config=env_config)`` (split included, training-only
    augmentations off). ``forecaster``: the forecaster's name (None: the env's default); ``notes``: how the
    setup differs from what the policy was trained with."""

    env_id: str
    rules: str
    env_config: dict[str, Any]
    forecaster: str | None
    trained_forecaster: str | None = None
    notes: list[str] = field(default_factory=list)


def check_forecaster(name: str, option: str = "--forecaster") -> str:
    """``name`` if SharedSpace-v0 has a forecaster of that name; else a :class:`UserError` listing them."""
    from sharedspace_env.forecasters import FORECASTERS

    return check_choice(option, name, sorted(FORECASTERS))


def evaluation_setup(
    policy: Policy,
    split: str,
    *,
    env_id: str | None = None,
    rules: str | None = None,
    env_config: dict[str, Any] | None = None,
    forecaster: str | None = None,
) -> EvaluationSetup:
    """The env to evaluate ``policy`` on.

    A trained policy runs on the env it was trained on (``policy.trained_on``) with its training env
    config, except that a training-only forecaster is replaced by the one it stands in for
    (``sharedspace_env.forecasters.evaluation_forecaster``: ``pcg_cached`` -> ``pcg``). ``rules`` /
    ``env_id`` replace the policy's, ``env_config`` is merged on top (option dicts merged), then
    ``forecaster``. A trained policy that does not say which env it was trained on needs ``rules``
    (:class:`UserError` otherwise). ``human`` runs under the human-replay rules; the other baselines under
    ``rules`` (default ``"paper"``)."""
    from sharedspace_env.forecasters import evaluation_forecaster

    user = dict(env_config or {})
    notes: list[str] = []
    trained_fc = None
    if isinstance(policy, HumanPolicy):
        env_id, rules, extra = env_id or DEFAULT_ENV_ID, "human-replay", merge_env_config(human_env_config(), user)
    elif isinstance(policy, TrainedPolicy):
        trained_on = policy.trained_on
        if trained_on is None and rules is None:
            raise UserError(
                f"policy {policy.name} ({policy.model_path}) does not say which env it was trained on (no "
                "config.json beside it, no <stem>_env.json); pass the rules and env config it was trained "
                "with: --rules paper|highway [--env-config JSON] [--env-id ID]"
            )
        base = dict(trained_on.env_config) if trained_on else {}
        trained_fc = forecaster_name(base.get("forecaster"))
        if trained_fc is not None:
            tested_fc = evaluation_forecaster(trained_fc)
            if tested_fc != trained_fc:
                base = with_forecaster(base, tested_fc, keep_options=True)
                notes.append(f"trained with {trained_fc}, tested with {tested_fc} (the model it stands in for)")
        if trained_on is not None and rules is not None and rules != trained_on.rules:
            notes.append(f"rules {rules}, the policy was trained under {trained_on.rules}")
        env_id = env_id or (trained_on.env_id if trained_on else DEFAULT_ENV_ID)
        rules = rules or trained_on.rules  # type: ignore[union-attr]
        extra = merge_env_config(base, user)
    else:
        env_id, rules, extra = env_id or DEFAULT_ENV_ID, rules or "paper", user
    if forecaster is not None:
        extra = with_forecaster(extra, check_forecaster(forecaster))
    if rules == "human-replay":
        full = {**extra, "split": split}
    else:
        full = resolve_env_config(rules, extra, split)
    fc = forecaster_name(full.get("forecaster"))
    if trained_fc is not None and fc != evaluation_forecaster(trained_fc) and fc != trained_fc:
        notes.append(f"forecaster {fc}, the policy was trained with {trained_fc}")
    return EvaluationSetup(env_id, rules, evaluation_env_config(full), fc, trained_fc, notes)


def make_setup_env(
    setup: EvaluationSetup,
    render: bool = False,
    safety_filter: dict[str, Any] | None = None,
    render_mode: str | None = None,
):
    """:func:`make_eval_env` for ``setup``; an env config the env refuses is a :class:`UserError`."""
    from predictor.data.errors import USER_ERRORS

    try:
        return make_eval_env(setup.env_id, setup.env_config, render=render, safety_filter=safety_filter)
    except USER_ERRORS:
        raise
    except (KeyError, ValueError, TypeError) as exc:
        raise UserError(f"env config (the policy's, --rules, --env-config): {exception_message(exc)}") from None
    except Exception as exc:  # gymnasium.error.Error: an unknown env id and its kin
        if type(exc).__module__.startswith("gymnasium"):
            raise UserError(f"--env-id {setup.env_id}: {exc}") from None
        raise


def check_scenarios(
    requested: Sequence[int] | None, available: Sequence[int], split: str, option: str = "--scenarios"
) -> list[int]:
    """``requested`` (default: every scenario of the split) if every id is in the split's ``available``."""
    if not requested:
        return list(available)
    missing = [s for s in requested if s not in set(available)]
    if missing:
        span = f"{min(available)}-{max(available)}" if available else "none"
        raise UserError(
            f"{option}: scenario {', '.join(map(str, missing))} not in the {split} split "
            f"({len(available)} scenarios, ids {span})"
        )
    return list(requested)


def forecaster_description(config: dict[str, Any]) -> str:
    """``"pcg (bundled checkpoint pv-cg-env-holdout)"``, ``"constant_velocity"``, ... from an env config
    (the env's defaults filled in and deprecated flat keys mapped, as the env itself resolves them)."""
    import warnings

    from sharedspace_env.config import apply_config, default_config
    from sharedspace_env.forecasters import forecaster_options

    if config.get("forecaster") is None and not any(k.startswith("pcg_") for k in config):
        return "the env's default"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        keep = {k: v for k, v in config.items() if k in ("forecaster", "dataset") or k.startswith("pcg_")}
        options = forecaster_options(apply_config(default_config(), keep, warn=False))
    name = options["type"]
    if name not in ("pcg", "pcg_cached"):
        return name
    if options.get("predictor") is not None:
        return f"{name} (a predictor object passed in the config)"
    ck = str(options.get("checkpoint"))
    from predictor.inference import BUNDLED

    return f"{name} (bundled checkpoint {ck})" if ck in BUNDLED else f"{name} (checkpoint {ck})"


def display_path(path: str | Path) -> str:
    """``path`` relative to the working directory when it lies below it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def action_type_name(env) -> str:
    """The env's action type (``config["action"]["type"]``), ``"?"`` when it does not say."""
    action = (getattr(env.unwrapped, "config", {}) or {}).get("action")
    return str(action.get("type", "?")) if isinstance(action, dict) else "?"


def evaluation_header(
    policy: Policy, setup: EvaluationSetup, env, n_scenarios: int, split: str, device: str | None = None
) -> str:
    """What an evaluation runs, printed before its episodes."""
    config = getattr(env.unwrapped, "config", {}) or {}
    action = action_type_name(env)
    if isinstance(policy, TrainedPolicy):
        source = f" ({display_path(policy.model_path)})"
        trained = display_path(policy.trained_on.source) if policy.trained_on else "not recorded: --rules given"
        stats = display_path(policy.normalization_path) if policy.normalization_path else "none (raw observations)"
    else:
        source, trained, stats = " (baseline)", "-", "-"
    lines = [
        f"policy         {policy.name}{source}",
        f"trained on     {trained}",
        f"env            {setup.env_id}, rules {setup.rules}, action {action}",
        f"forecaster     {forecaster_description(config)}",
        f"pedestrians    {pedestrians_description(config)}",
        f"normalization  {stats}",
        f"split          {split}, {n_scenarios} scenario{'s' if n_scenarios != 1 else ''}, deterministic policy",
    ]
    if device is not None:
        lines.append(f"device         {device}")
    lines += [f"note           {n}" for n in setup.notes]
    return "\n".join(lines)


def default_result_name(policy: Policy, setup: EvaluationSetup, safety: dict[str, Any] | None) -> str:
    """The policy's name, ``_eval-<forecaster>`` when the forecaster is not the one it is tested with by
    default, ``-filtered`` behind the safety filter."""
    from sharedspace_env.forecasters import evaluation_forecaster

    name = policy.name
    if isinstance(policy, TrainedPolicy) and setup.trained_forecaster and setup.forecaster:
        if setup.forecaster != evaluation_forecaster(setup.trained_forecaster):
            name += f"_eval-{setup.forecaster}"
    data = dataset_tag(setup.env_config)
    if data != "hbs":  # the same policy on another dataset gets files of its own
        name += f"_on-{data}"
    model = pedestrians_name(setup.env_config)
    if model != "replay":
        name += f"_peds-{model}"
    return name + ("-filtered" if safety is not None else "")


def dataset_tag(env_config: dict[str, Any]) -> str:
    """A short file-name-safe name of an env config's dataset: ``hbs`` (the default), ``dut``, a CSV's stem,
    a dataset's name with its scene when only one scene is kept."""
    import re

    value = env_config.get("dataset", env_config.get("recording"))
    if value is None:
        return "hbs"
    if isinstance(value, str):
        text = Path(value).stem if ("/" in value or value.endswith(".csv")) else value
    else:
        text = str(getattr(value, "name", None) or getattr(value, "source", "data"))
        scenes = getattr(value, "scenes", None)
        if scenes is not None and len(scenes) == 1 and text != "hbs":
            text += f"-{scenes[0].scene_id}"
    return re.sub(r"[^A-Za-z0-9_.+-]+", "-", Path(text).stem if "/" in text else text).strip("-") or "data"


def pedestrian_options(config: dict[str, Any]) -> dict[str, Any]:
    """The complete pedestrian model options (``{"type": name, **options}``) of an env config."""
    from sharedspace_env.config import ENV_SCHEMA, PEDESTRIANS

    value = config.get("pedestrians", ENV_SCHEMA["pedestrians"].default)
    return PEDESTRIANS.options(value if isinstance(value, str) else {"type": "replay", **value})


def pedestrians_name(config: dict[str, Any]) -> str:
    """``"replay"``, ``"yield"`` or ``"social_force"``: the pedestrian model of an env config."""
    try:
        return str(pedestrian_options(config)["type"])
    except (KeyError, ValueError, TypeError):  # a bad value: the env names it when it is made
        return str(config.get("pedestrians"))


def pedestrians_description(config: dict[str, Any]) -> str:
    """``"replay (the recording)"`` or the model with its options."""
    options = pedestrian_options(config)
    if options["type"] == "replay":
        return "replay (the recording: pedestrians do not react)"
    return f"{options['type']} (" + ", ".join(f"{k} {v}" for k, v in options.items() if k != "type") + ")"


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
def _jsonable(value: Any) -> Any:
    """Config values as JSON (tuples -> lists, other objects -> their repr)."""
    return json.loads(json.dumps(value, default=repr))


def int_list(text: str) -> list[int]:
    """argparse type: ``"5,10,15"`` -> ``[5, 10, 15]``."""
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def json_dict(text: str, flag: str) -> dict[str, Any]:
    """``text`` as a JSON object; a :class:`UserError` naming ``flag`` otherwise."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{flag}: not valid JSON ({exc.msg} at column {exc.colno}): {text!r}") from None
    if not isinstance(value, dict):
        raise UserError(f"{flag}: expected a JSON object, got {text!r}")
    return value


def add_policy_arguments(p) -> None:
    """The options that say how to load a trained policy (``agents.evaluate`` and ``sharedspace demo``)."""
    p.add_argument(
        "--normalization",
        default=None,
        metavar="FILE",
        help="observation statistics to use (normalization.json or a VecNormalize .pkl) instead of the ones "
        "beside the model",
    )
    p.add_argument(
        "--no-normalization",
        action="store_true",
        help="run a policy that has no statistics on raw observations (only if it was trained on them)",
    )
    p.add_argument(
        "--device",
        default="cpu",
        help="torch device for the policy: cpu (default, one thread), cuda, or auto (cuda when available)",
    )


def build_parser():
    from agents.datasets import add_data_arguments

    p = ArgumentParser(
        prog="python -m agents.evaluate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--summarize",
        nargs="+",
        metavar="RESULT_JSON",
        default=None,
        help="instead of evaluating: print (and with --out write) one markdown table of these result files "
        "beside the published T-IV 2024 table",
    )
    p.add_argument(
        "--seeds",
        nargs="+",
        metavar="LABEL=JSON,JSON,...",
        default=None,
        help="instead of evaluating: mean ± std over training seeds of result files (one per seed), "
        "one row per LABEL; with --out write the markdown (and a .json beside it)",
    )
    p.add_argument("--out", default=None, help="with --summarize or --seeds: markdown file to write")
    p.add_argument(
        "--policy",
        default=None,
        help="a trained policy: a bundled policy's name, agents.train's run "
        "directory (uses best/) or policy directory, or an SB3 model .zip; or 'human' (recorded driver), "
        "'constant-speed' (keeps its speed, steers at the goal, ignores everyone) or 'stopped' (stands "
        "still from the first decision: how often the non-reacting replayed pedestrians walk into a car)",
    )
    p.add_argument("--split", default="test", help=f"scenario split: {', '.join(SPLITS)} (default test)")
    p.add_argument("--env-id", default=None, help=f"Gymnasium id (default: the policy's, else {DEFAULT_ENV_ID})")
    p.add_argument(
        "--rules",
        default=None,
        help="'paper' (published benchmark rules: unicycle ego, 1 m circle, "
        "other vehicles ignored) or 'highway' (env defaults); default: the policy's, else paper. "
        "--policy human always uses the human-replay rules",
    )
    p.add_argument(
        "--env-config",
        default=None,
        help="JSON dict of env config entries merged onto the policy's "
        'training env config (option dicts merged), e.g. \'{"forecaster": "ground_truth"}\'',
    )
    p.add_argument(
        "--forecaster",
        default=None,
        help="the forecaster to test with (default: the policy's; pcg for a policy trained with pcg_cached)",
    )
    add_data_arguments(p)
    p.add_argument(
        "--pedestrians",
        default=None,
        metavar="MODEL",
        help="how pedestrians move: replay (the recording, default), yield or social_force (react to the car), "
        "or a JSON dict {\"type\": ..., options}; the same as --env-config '{\"pedestrians\": ...}'",
    )
    add_policy_arguments(p)
    p.add_argument(
        "--scenarios", type=int_list, default=None, help="only these scenario ids (default: all of the split)"
    )
    p.add_argument(
        "--start-offsets",
        type=int_list,
        default=None,
        help="also run the larger protocol: every scenario from each of these start frames, e.g. 5,10,15",
    )
    p.add_argument("--video", type=int_list, default=[], help="record these scenario ids (GIF/MP4, see --video-format)")
    p.add_argument("--video-format", default="gif", choices=["gif", "mp4"])
    p.add_argument(
        "--safety-filter",
        default=None,
        metavar="JSON",
        help="run the policy behind sharedspace_env.safety.ForecastSafetyFilter (Unicycle ego only): a JSON "
        "dict of its options, '{}' for the defaults, e.g. '{\"margin\": 0.3, \"horizon\": 1.0}'",
    )
    p.add_argument(
        "--out-dir",
        default=str(OUTPUT_DIR),
        help=f"where the result files go (default {OUTPUT_DIR}; the committed results are in results/agents)",
    )
    p.add_argument("--name", default=None, help="name of the result files (default: the policy's name)")
    p.add_argument(
        "--batched",
        action="store_true",
        help="run the episodes on the batched core, up to 256 at once with one policy call per step (trained "
        "policies on SharedSpace-v0 / SharedSpacePaper-v0, no --safety-filter); the core reproduces the single "
        "env, so the episodes are the same up to the last float bits of the batched policy call",
    )
    p.add_argument("--no-progress", action="store_true")
    return p


@command
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the command; returns the results (raises :class:`UserError` on bad input, see :func:`cli`)."""
    import torch

    torch.set_num_threads(1)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.summarize:
        from agents.analysis.seeds import summary_markdown

        text = summary_markdown([Path(p) for p in args.summarize])
        if args.out:
            atomic_write_text(args.out, text)
        print(text)
        return {"summary": text}
    if args.seeds:
        groups: dict[str, list[Path]] = {}
        for spec in args.seeds:
            label, sep, files = spec.partition("=")
            if not sep or not label or not files:
                parser.error(f"--seeds: expected LABEL=JSON,JSON,..., got {spec!r}")
            groups[label] = [Path(f) for f in files.split(",") if f]
        from agents.analysis.seeds import seeds_markdown, seeds_table

        stats = seeds_table(groups)
        text = seeds_markdown(stats)
        if args.out:
            atomic_write_text(args.out, text)
            atomic_write_text(Path(args.out).with_suffix(".json"), json.dumps(stats, indent=1) + "\n")
        print(text)
        return {"seeds": stats, "markdown": text}
    if not args.policy:
        parser.error("--policy is required (or --summarize RESULT_JSON ... or --seeds LABEL=JSON,...)")

    from agents.datasets import data_env_config

    check_choice("--split", args.split, SPLITS)
    if args.rules is not None:
        check_choice("--rules", args.rules, RULES)
    device = resolve_device(args.device)
    user_config = {**data_env_config(args), **(json_dict(args.env_config, "--env-config") if args.env_config else {})}
    if args.pedestrians is not None:
        text = args.pedestrians.strip()
        user_config["pedestrians"] = json_dict(text, "--pedestrians") if text.startswith("{") else text
    safety = None
    if args.safety_filter is not None:
        from sharedspace_env.safety import safety_options

        try:
            safety = safety_options(json_dict(args.safety_filter, "--safety-filter"))
        except (KeyError, ValueError) as exc:
            raise UserError(f"--safety-filter: {exception_message(exc)}") from None
    if args.video and args.video_format == "mp4":
        from agents.video import require_writer

        require_writer("x.mp4", option="--video-format mp4")
    policy = load_policy(
        args.policy, normalization=args.normalization, no_normalization=args.no_normalization, device=device
    )
    setup = evaluation_setup(
        policy, args.split, env_id=args.env_id, rules=args.rules, env_config=user_config, forecaster=args.forecaster
    )
    env = make_setup_env(setup, safety_filter=safety)
    if isinstance(policy, TrainedPolicy):
        policy.check_observation_space(env.observation_space)
    scenario_ids = check_scenarios(args.scenarios, split_scenario_ids(env, args.split), args.split)
    video_ids = (
        check_scenarios(args.video, split_scenario_ids(env, args.split), args.split, "--video") if args.video else []
    )
    name = args.name or default_result_name(policy, setup, safety)
    out_dir = Path(args.out_dir)
    stems = [out_dir / f"{name}_{args.split}"] + (
        [out_dir / f"{name}_{args.split}_offsets"] if args.start_offsets else []
    )
    for stem in stems:  # before any episode: a refusal costs nothing
        check_result_stem(stem, args.policy)
    print(evaluation_header(policy, setup, env, len(scenario_ids), args.split, device), flush=True)

    protocol = {
        "env_id": setup.env_id,
        "rules": setup.rules,
        "action": action_type_name(env),
        "forecaster": setup.forecaster,
        "env_config": _jsonable(setup.env_config),
        "split": args.split,
        "scenarios": len(scenario_ids),
        "start_offsets": None,
        "deterministic": True,
        "policy": args.policy,
        "safety_filter": None if safety is None else _jsonable(safety),
        "pedestrians": pedestrians_name(setup.env_config),
    }
    if isinstance(policy, TrainedPolicy):
        protocol["normalization"] = None if policy.normalization_path is None else str(policy.normalization_path)
        protocol["trained_forecaster"] = setup.trained_forecaster
    run = _protocol_runner(args, policy, setup, env, safety)
    protocol["engine"] = "batched core" if args.batched else "single env"
    episodes = run(scenario_ids, (None,))
    results = {"paper": write_results(stems[0], name, protocol, episodes)}
    label = f"{name}, forecaster {setup.forecaster or '-'}"
    rows = [table_row(f"{label} ({len(episodes)} episodes)", results["paper"]["table"])]

    if args.start_offsets:
        protocol_l = {**protocol, "start_offsets": args.start_offsets}
        episodes_l = run(scenario_ids, args.start_offsets)
        results["offsets"] = write_results(stems[1], name, protocol_l, episodes_l)
        rows.append(
            table_row(
                f"{label}, offsets {args.start_offsets} ({len(episodes_l)} episodes)", results["offsets"]["table"]
            )
        )
    env.close()

    if video_ids:
        from agents.video import check_frames, write_video

        venv = make_setup_env(setup, render=True, safety_filter=safety)
        for sid in video_ids:
            frames: list[np.ndarray] = []
            record = run_episode(venv, policy, sid, frames=frames)
            check_frames(frames)
            path = out_dir / "videos" / f"{name}_{args.split}_{sid}.{args.video_format}"
            written = write_video(frames, path, fps=int(policy_frequency(venv)))
            print(f"video of scenario {sid} ({record.outcome}, {record.steps} steps): {path} ({written} frames)")
        venv.close()

    print(
        f"\nSplit {args.split!r}, deterministic policy, one episode per scenario"
        + (f"; larger protocol: start offsets {args.start_offsets}" if args.start_offsets else "")
        + "."
    )
    print(markdown_table(rows))
    diagnostics = [diagnostics_row(row[0], result["table"], protocol["pedestrians"])
                   for row, result in zip(rows, results.values(), strict=True)]
    print(markdown_table(diagnostics, DIAGNOSTIC_COLUMNS))
    for note in (collision_note(result["table"]) for result in results.values()):
        if note:
            print(note.strip())
    print(f"results written to {stems[0]}.{{json,csv,md}}" + (f" and {stems[1].name}.*" if len(stems) > 1 else ""))
    return results


def _protocol_runner(args, policy: Policy, setup: EvaluationSetup, env, safety: dict[str, Any] | None):
    """``run(scenario_ids, start_offsets) -> episodes``: :func:`run_protocol` on ``env``, or with ``--batched``
    :class:`BatchedProtocol` (refused, naming the flag, where the core cannot run the evaluation)."""
    if not args.batched:
        return lambda ids, offsets: run_protocol(env, policy, ids, offsets, progress=not args.no_progress)
    from agents.train import BATCHED_ENV_IDS, batched_env_name

    if not isinstance(policy, TrainedPolicy):
        raise UserError(f"--batched runs trained policies (one policy call for every episode); "
                        f"{policy.name} is not one")
    if safety is not None:
        raise UserError("--batched: the safety filter wraps the single env; drop --safety-filter or --batched")
    if batched_env_name(setup.env_id) is None:
        raise UserError(f"--batched: the batched core runs {', '.join(BATCHED_ENV_IDS)}, not {setup.env_id}")
    batched = BatchedProtocol(setup.env_id, setup.env_config)
    return lambda ids, offsets: batched.run(policy, ids, offsets)


def cli() -> int:
    """Console-script entry point (``main`` returns results for programmatic use; this returns 0)."""
    with cli_errors():
        main()
    return 0


if __name__ == "__main__":
    cli()
