"""Run a list of training jobs on Ray: a local Ray instance by default, an existing cluster given its address.

    sharedspace jobs run JOBS.json                        # a local Ray instance with this machine's cores
    sharedspace jobs run JOBS.json --address ray://head:10001   # an existing cluster (ray.init(address=...))
    sharedspace jobs run JOBS.json --dry-run              # what would run, skip or resume, without Ray
    sharedspace jobs run JOBS.json --skip-recorded        # leave out the jobs whose training record exists

Needs the optional ``cluster`` extra (``pip install "sharedspace[cluster]"``, which installs Ray). A job file is
JSON::

    {"records": "results/agents/training",
     "jobs": [{"recipe": "headline", "seed": 0, "run_dir": "runs/ppo2rs_pcg_cached_s0",
               "env_config": {"forecaster": "pcg_cached"}, "args": ["--total-timesteps", "10000000"],
               "evaluate": {"forecasters": "auto", "start_offsets": [5, 10, 15], "out_dir": "results/agents"}}]}

Each job is one ``agents.train`` run (one Ray task with ``--cpus-per-job`` CPUs, one torch thread; on a
local instance at the priority of the command, not at Ray's default worker niceness of 15):
``recipe`` (default the headline recipe), ``seed`` (default 0), ``run_dir`` (default ``runs/<name>``),
``name`` (default the run directory's name), ``env_config`` (merged onto the recipe's, as
``--env-config``) and ``args`` (more ``agents.train`` flags). Jobs resume: a finished run (``final/``)
is not trained again, a stopped one continues from its last checkpoint (``--resume``; ``args`` then
may change only ``--total-timesteps``, ``--device`` and ``--update-threads``). After training, a job
writes what the study's shell runner wrote: the run's training record (``records/<name>.json``,
:mod:`agents.analysis.training_record`) and, with ``evaluate``, the test-split results of
``agents.evaluate`` (``--start-offsets``, one result file per test forecaster; ``"auto"``: the forecaster
the training one stands for, e.g. ``pcg`` for ``pcg_cached``, and the training one). Relative paths are
resolved against the current directory (as ``agents.train --run-dir`` does); on a cluster they must be
on a file system every node sees, and every node needs the project installed. The command waits for
every job, prints one line per job and exits non-zero when one failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

from agents.errors import ArgumentParser, UserError, command, did_you_mean

JOB_KEYS = ("name", "recipe", "seed", "run_dir", "env_config", "args", "evaluate")
EVALUATE_KEYS = ("forecasters", "split", "start_offsets", "out_dir")
FILE_KEYS = ("jobs", "records")


@dataclass
class Job:
    """One training run of a job file (paths absolute)."""

    name: str
    recipe: str
    seed: int
    run_dir: str
    env_config: dict[str, Any] = field(default_factory=dict)
    args: list[str] = field(default_factory=list)
    evaluate: dict[str, Any] | None = None
    records: str = "results/agents/training"

    def state(self) -> str:
        """``"finished"`` (final/ exists), ``"stopped"`` (a checkpoint, no final/) or ``"new"``."""
        run = Path(self.run_dir)
        if (run / "final").is_dir():
            return "finished"
        return "stopped" if (run / "checkpoints" / "latest.json").is_file() else "new"

    def record_path(self) -> Path:
        """Where the job writes its training record: ``records/<name>.json``."""
        return Path(self.records) / f"{self.name}.json"

    def train_argv(self) -> list[str]:
        """The ``agents.train`` command line of this job in its current state."""
        if self.state() == "stopped":
            return ["--resume", self.run_dir, *self.args]
        argv = ["--recipe", self.recipe, "--seed", str(self.seed), "--run-dir", self.run_dir]
        if self.env_config:
            argv += ["--env-config", json.dumps(self.env_config)]
        return argv + list(self.args)


def _check_keys(where: str, data: dict, valid: Sequence[str]) -> None:
    unknown = sorted(set(data) - set(valid))
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r}{did_you_mean(unknown[0], valid)}; "
                        f"valid keys: {', '.join(valid)}")


def load_jobs(path: str | os.PathLike) -> list[Job]:
    """The jobs of a job file (see the module docstring), checked; relative paths resolved against the
    current directory. Each mistake is one :class:`UserError` naming the file, the job and the key."""
    from agents.recipes import HEADLINE, recipe_names

    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"job file {path} does not exist") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"job file {path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("jobs"), list) or not data["jobs"]:
        raise UserError(f'job file {path}: expected {{"jobs": [{{"recipe": ..., "seed": ...}}, ...]}} with at '
                        "least one job")
    _check_keys(f"job file {path}", data, FILE_KEYS)
    base = Path.cwd()
    absolute = lambda p: str(p if Path(p).is_absolute() else (base / p).resolve())  # noqa: E731
    records = absolute(data.get("records", "results/agents/training"))
    jobs, names = [], set()
    for i, spec in enumerate(data["jobs"]):
        where = f"job file {path}, job {i}"
        if not isinstance(spec, dict):
            raise UserError(f"{where}: expected an object, got {spec!r}")
        _check_keys(where, spec, JOB_KEYS)
        recipe = spec.get("recipe", HEADLINE)
        if recipe not in recipe_names():
            raise UserError(f"{where}: recipe {recipe!r}: no such recipe{did_you_mean(recipe, recipe_names())}")
        seed = spec.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise UserError(f"{where}: seed {seed!r}: expected a non-negative integer")
        if "run_dir" not in spec and "name" not in spec:
            raise UserError(f"{where}: give its run_dir (or a name: the run goes to runs/<name>)")
        run_dir = absolute(spec.get("run_dir", f"runs/{spec.get('name')}"))
        name = spec.get("name", Path(run_dir).name)
        if name in names:
            raise UserError(f"{where}: a second job named {name!r} (each job needs its own run)")
        names.add(name)
        env_config = spec.get("env_config", {})
        args = spec.get("args", [])
        if not isinstance(env_config, dict):
            raise UserError(f"{where}: env_config {env_config!r}: expected an object")
        if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
            raise UserError(f"{where}: args {args!r}: expected a list of agents.train flags (strings)")
        evaluate = spec.get("evaluate")
        if evaluate is not None:
            if not isinstance(evaluate, dict):
                raise UserError(f"{where}: evaluate {evaluate!r}: expected an object")
            _check_keys(f"{where}, evaluate", evaluate, EVALUATE_KEYS)
            evaluate = {"forecasters": "auto", "split": "test", "start_offsets": [5, 10, 15],
                        "out_dir": "results/agents", **evaluate}
            evaluate["out_dir"] = absolute(evaluate["out_dir"])
        jobs.append(Job(name, recipe, seed, run_dir, env_config, list(args), evaluate, records))
    return jobs


def evaluation_forecasters(job: Job) -> list[str]:
    """The forecasters a finished job is tested with: its ``evaluate`` list, or for ``"auto"`` the one its
    training forecaster stands for and (when different) the training one."""
    forecasters = job.evaluate["forecasters"]
    if forecasters != "auto":
        return list(forecasters)
    from agents.config import TrainConfig
    from sharedspace_env.forecasters import evaluation_forecaster, forecaster_name

    trained = forecaster_name(TrainConfig.load(Path(job.run_dir) / "config.json").env_config.get("forecaster", "pcg"))
    tested = evaluation_forecaster(trained)
    return [tested] if tested == trained else [tested, trained]


def _call(name: str, main, argv: list[str]) -> None:
    """``main(argv)`` of a command; its one-line user error (a ``SystemExit``) as an exception Ray reports."""
    try:
        main(argv)
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise RuntimeError(f"python -m {name} {' '.join(argv)}: {exc}") from None


def run_job(job: Job | dict) -> dict[str, Any]:
    """Train (or resume) one job, then write its record and evaluations; in a Ray worker or in-process.
    Returns ``{"name", "status": "trained" | "resumed" | "skipped", "num_timesteps", "seconds"}``."""
    import torch

    from agents.analysis.training_record import training_record
    from agents.evaluate import main as evaluate
    from agents.train import main as train
    from predictor.data.atomic import atomic_write_text

    job = Job(**job) if isinstance(job, dict) else job
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)
    start, state = time.time(), job.state()
    if state != "finished":
        _call("agents.train", train, job.train_argv())
    record = training_record(Path(job.run_dir))
    job.record_path().parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(job.record_path(), json.dumps(record, indent=1) + "\n")
    if job.evaluate is not None:
        offsets = ",".join(str(o) for o in job.evaluate["start_offsets"])
        for fc in evaluation_forecasters(job):
            argv = ["--policy", job.run_dir, "--name", f"{job.name}_eval-{fc}", "--split", job.evaluate["split"],
                    "--env-config", json.dumps({"forecaster": fc}), "--no-progress", "--out-dir",
                    job.evaluate["out_dir"]]
            _call("agents.evaluate", evaluate, argv + (["--start-offsets", offsets] if offsets else []))
    status = {"finished": "skipped", "stopped": "resumed", "new": "trained"}[state]
    return {"name": job.name, "status": status, "num_timesteps": record["training_time"].get("num_timesteps"),
            "seconds": round(time.time() - start, 1)}


def local_ray_options(num_cpus: int | None = None) -> dict[str, Any]:
    """``ray.init`` arguments of the local instance: ``num_cpus`` CPUs (default this machine's), one
    thread per job, and the jobs at the driver's priority. (Ray runs its workers at niceness 15, below
    every other process: on a machine shared with other work a training job would get what the rest
    leaves. On a local instance the jobs are the work.)"""
    return {"num_cpus": num_cpus or os.cpu_count(), "runtime_env": {"env_vars": {"OMP_NUM_THREADS": "1"}},
            "_system_config": {"worker_niceness": 0}}


def run_jobs(jobs: Sequence[Job], address: str | None = None, cpus_per_job: float = 1.0,
             num_cpus: int | None = None) -> list[dict[str, Any]]:
    """Every job as one Ray task (``cpus_per_job`` CPUs each), on a local Ray instance (``num_cpus``:
    its CPUs, default this machine's) or on the cluster at ``address``; waits for all. One entry per
    job, in the jobs' order, with ``"status": "failed"`` and the error for a job that raised."""
    try:
        import ray
    except ImportError:
        raise UserError('sharedspace jobs needs Ray: pip install "sharedspace[cluster]"') from None

    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"include_dashboard": False, "logging_level": "warning",
                                   "log_to_driver": True, "configure_logging": True}
        if address is not None:
            ray.init(address=address, **options)
        else:
            ray.init(**local_ray_options(num_cpus), **options)
    try:
        task = ray.remote(num_cpus=cpus_per_job, max_retries=0)(run_job)
        pending = {task.remote(asdict(job)): k for k, job in enumerate(jobs)}
        out: list[dict[str, Any] | None] = [None] * len(jobs)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(done[0])
            try:
                out[k] = ray.get(done[0])
            except Exception as exc:  # noqa: BLE001 - a failed job is reported, the others go on
                cause = getattr(exc, "cause", None) or exc
                out[k] = {"name": jobs[k].name, "status": "failed", "error": f"{type(cause).__name__}: {cause}"}
            entry = out[k]
            print(f"{entry['name']}: {entry['status']}" + (f" ({entry['error']})" if "error" in entry else
                                                           f" at {entry['num_timesteps']} steps"), flush=True)
        return [o for o in out if o is not None]
    finally:
        if started_here:
            ray.shutdown()


def _recorded_entry(job: Job) -> dict[str, Any]:
    return {"name": job.name, "status": "recorded", "num_timesteps": None, "seconds": 0.0}


def _dry_run(jobs: Sequence[Job], recorded: frozenset[str] = frozenset()) -> None:
    for job in jobs:
        if job.name in recorded:
            print(f"{job.name}: skip (recorded in {job.record_path()})")
            continue
        state = job.state()
        action = {"finished": "skip training (finished)", "stopped": "resume", "new": "train"}[state]
        print(f"{job.name}: {action}: python -m agents.train {' '.join(job.train_argv())}")


@command
def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    parser = ArgumentParser(prog="sharedspace jobs", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run the jobs of a job file on Ray (resumable)")
    p.add_argument("jobs", help="the job file (JSON)")
    p.add_argument("--address", default=None,
                   help="an existing Ray cluster (ray.init(address=...), e.g. ray://head:10001 or auto); "
                        "default: start a local Ray instance")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local instance (default: this machine's)")
    p.add_argument("--cpus-per-job", type=float, default=1.0, help="CPUs Ray reserves per job (default 1)")
    p.add_argument("--dry-run", action="store_true", help="print what each job would do, start nothing")
    p.add_argument("--skip-recorded", action="store_true",
                   help="skip every job whose training record (records/<name>.json) exists, run directory or "
                        "not: for a fresh checkout of committed records whose runs/ are elsewhere")
    args = parser.parse_args(argv)
    jobs = load_jobs(args.jobs)
    recorded = frozenset(j.name for j in jobs if args.skip_recorded and j.record_path().is_file())
    if args.dry_run:
        _dry_run(jobs, recorded)
        return []
    if args.cpus_per_job <= 0:
        raise UserError(f"--cpus-per-job {args.cpus_per_job}: expected a positive number")
    for name in sorted(recorded):
        print(f"{name}: recorded, skipped", flush=True)
    todo = [j for j in jobs if j.name not in recorded]
    ran = iter(run_jobs(todo, address=args.address, cpus_per_job=args.cpus_per_job, num_cpus=args.num_cpus)
               if todo else [])
    results = [_recorded_entry(j) if j.name in recorded else next(ran) for j in jobs]
    failed = [r for r in results if r["status"] == "failed"]
    if failed:
        raise UserError(f"{len(failed)} of {len(results)} jobs failed: " + "; ".join(
            f"{r['name']} ({r['error']})" for r in failed))
    return results


def cli() -> int:
    from agents.errors import cli_errors

    with cli_errors():
        main()
    return 0


if __name__ == "__main__":
    sys.exit(cli())
