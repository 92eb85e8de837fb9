"""Train a PPO driver on SharedSpace-v0 (stable-baselines3), selecting on the validation split.

    python -m agents.train --run-dir runs/headline_s0                     # the headline recipe (the defaults)
    python -m agents.train --recipe off-path --run-dir runs/off_path_s0   # a named recipe (--list-recipes)
    python -m agents.train --recipe headline --env-config '{"forecaster": "none"}' --seed 1   # flags override it
    python -m agents.train --resume runs/headline_s0        # continue where the last checkpoint stopped
    python -m agents.train --run-dir runs/short --stop-at 500000          # a resumable prefix of a 1.5 M-step run

Settings, lowest precedence first: the recipe (``--recipe NAME``, default the headline recipe,
``agents/recipes/``), a ``--config`` file of TrainConfig fields, the flags. ``--env-config`` is merged
onto the recipe's env config (option dicts merged); with another ``--env-id`` it starts from nothing.

Reading order: config -> vectorised envs (by default the batched core, ``--vec-env batched``: all
envs in this process, stepped together; ``dummy`` / ``subproc`` run single envs; MaskedVecNormalize
around them) -> PPO with the set extractor (agents.ppo.SharedSpacePPO) -> callbacks (progress bar,
atomic checkpoints, validation-based model selection; a batched run validates on the batched core, all
episodes at once) -> learn. Everything the run writes lives in ``--run-dir``:

    config.json                      all settings (agents.config.TrainConfig)
    tb/                              TensorBoard logs
    checkpoints/latest.json          -> checkpoints/step_<N>/{model.zip,normalization.json,state.json}
    best/                            the selected policy: highest validation success rate, ties
                                     broken by fewer collisions (pedestrian + vehicle); never the test split
    final/                           the policy at the end of training
    selection.json                   every validation evaluation
    training_time.json               env steps and wall time of every training session (resumes add one; a killed
                                     session is recorded up to its last checkpoint when the run resumes)
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
import shutil
import sys
import time
import typing
from pathlib import Path
from typing import Any, Sequence

from agents.config import TrainConfig
from agents.errors import ArgumentParser, UserError, cli_errors, command, exception_message
from agents.machine import cpu_model, package_versions, resolve_device
from predictor.data.atomic import atomic_directory, atomic_write_bytes, atomic_write_text


# ---------------------------------------------------------------------------------------------
# 1. Environments
# ---------------------------------------------------------------------------------------------
def make_env(env_id: str, env_config: dict[str, Any]):
    """A picklable thunk for SubprocVecEnv: each worker makes its own env by id (``env_config`` complete)."""

    def thunk():
        import gymnasium as gym
        import torch
        from stable_baselines3.common.monitor import Monitor

        torch.set_num_threads(1)  # in every worker: 2 threads made PPO 15x slower on 2 cores
        env = gym.make(env_id, config=env_config)
        return Monitor(env, info_keywords=("is_success",))

    return thunk


def check_env_config(cfg: TrainConfig) -> None:
    """Make one env of the run here, in this process, so that a missing dataset, a malformed file or an
    env config the env refuses is reported in one line before any worker process starts (in-process envs
    then reuse the loaded recording)."""
    import gymnasium as gym

    from predictor.data.errors import USER_ERRORS

    try:
        gym.make(cfg.env_id, config=cfg.env_kwargs_config(cfg.train_split)).close()
    except USER_ERRORS:
        raise
    except (KeyError, ValueError, TypeError) as exc:
        raise UserError(
            f"env config of the run (rules {cfg.rules!r}, env_config {json.dumps(cfg.env_config, default=str)}): "
            f"{exception_message(exc)}"
        ) from None
    except gym.error.Error as exc:
        raise UserError(f"--env-id {cfg.env_id}: {exc}") from None


#: env ids the batched core runs (``vec_env="batched"``), with or without the module prefix
BATCHED_ENV_IDS = ("SharedSpace-v0", "SharedSpacePaper-v0")


def batched_env_name(env_id: str) -> str | None:
    """The single env the batched core mirrors for ``env_id`` (``"sharedspace_env:SharedSpace-v0"`` ->
    ``"SharedSpace-v0"``), or None when the core does not run it."""
    name = env_id.split(":", 1)[1] if env_id.startswith("sharedspace_env:") else env_id
    return name if name in BATCHED_ENV_IDS else None


def check_vec_env(cfg: TrainConfig) -> str | None:
    """The single env the batched core runs for the run (``vec_env="batched"``), or None for the other
    vec envs; a :class:`UserError` when the core does not run ``cfg.env_id``."""
    if cfg.vec_env != "batched":
        return None
    name = batched_env_name(cfg.env_id)
    if name is None:
        raise UserError(f"--vec-env batched runs {' and '.join(BATCHED_ENV_IDS)} only, not --env-id "
                        f"{cfg.env_id}; use --vec-env dummy or subproc for other envs")
    return name


def make_vec_env(cfg: TrainConfig, step_infos: bool = False):
    """The run's training envs behind :class:`agents.normalize.MaskedVecNormalize`: ``"batched"`` (the
    batched core, :class:`sharedspace_env.vector.SharedSpaceVecEnv`, all envs stepped together in this
    process, with SB3's ``VecMonitor``), ``"dummy"`` (one single env after the other in this process) or
    ``"subproc"`` (one worker process per env). All three give the same episodes for the same seed.

    ``step_infos``: the batched envs build the info dicts of the envs whose episode ended at a step only
    (all that PPO, the monitor and the normalisation read; the others' are empty) unless True. The
    batched training envs skip the in-loop forecast diagnostics (``forecast_diagnostics=False``: nothing in
    training reads them, and they are nearly half of the core's step with precomputed forecasts)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from agents.normalize import MaskedVecNormalize

    config = cfg.env_kwargs_config(cfg.train_split)
    if cfg.vec_env == "batched":
        from sharedspace_env.vector import SharedSpaceVecEnv

        venv = VecMonitor(SharedSpaceVecEnv(config, cfg.n_envs, env=check_vec_env(cfg), progress=True,
                                            step_infos=step_infos, forecast_diagnostics=False),
                           info_keywords=("is_success",))
    elif cfg.vec_env == "subproc":
        venv = SubprocVecEnv([make_env(cfg.env_id, config) for _ in range(cfg.n_envs)], start_method="forkserver")
    else:
        venv = DummyVecEnv([make_env(cfg.env_id, config) for _ in range(cfg.n_envs)])
    return MaskedVecNormalize(
        venv,
        norm_obs=cfg.norm_obs,
        norm_reward=cfg.norm_reward,
        clip_obs=cfg.clip_obs,
        clip_reward=cfg.clip_reward,
        gamma=cfg.gamma,
    )


# ---------------------------------------------------------------------------------------------
# 2. The PPO model
# ---------------------------------------------------------------------------------------------
def make_model(cfg: TrainConfig, venv, device: str = "cpu"):
    from agents.extractor import SharedSpaceExtractor
    from agents.ppo import SharedSpacePPO

    lr = cfg.learning_rate
    learning_rate = (lambda progress_remaining: lr * progress_remaining) if cfg.lr_schedule == "linear" else lr
    policy_kwargs = dict(
        features_extractor_class=SharedSpaceExtractor,
        features_extractor_kwargs=dict(embed_dim=cfg.embed_dim, n_heads=cfg.n_heads, features_dim=cfg.features_dim),
        net_arch=dict(pi=list(cfg.net_arch), vf=list(cfg.net_arch)),
        log_std_init=cfg.log_std_init,
    )
    model = SharedSpacePPO(
        "MultiInputPolicy",
        venv,
        learning_rate=learning_rate,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        n_epochs=cfg.n_epochs,
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_range,
        ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef,
        target_kl=cfg.target_kl,
        max_grad_norm=cfg.max_grad_norm,
        policy_kwargs=policy_kwargs,
        tensorboard_log=str(Path(cfg.run_dir) / "tb"),
        seed=cfg.seed,
        device=device,
        verbose=0,
    )
    model.update_threads = cfg.update_threads
    return model


# ---------------------------------------------------------------------------------------------
# 3. Saving a policy directory atomically
# ---------------------------------------------------------------------------------------------
def save_policy_dir(directory: Path, model, venv, cfg: TrainConfig, extra: dict[str, Any] | None = None) -> None:
    """Write model.zip, normalization.json, config.json (+ state.json) into ``directory``.

    The files are written into a fresh sibling directory which then replaces ``directory``, so
    a crash leaves either the old policy or the new one, never a mix.
    """
    with atomic_directory(directory) as tmp:
        buffer = io.BytesIO()
        model.save(buffer)
        atomic_write_bytes(tmp / "model.zip", buffer.getvalue())
        atomic_write_text(tmp / "normalization.json", json.dumps(venv.stats_dict()) + "\n")
        cfg.save(tmp / "config.json")
        if extra is not None:
            atomic_write_text(tmp / "state.json", json.dumps(extra, indent=1) + "\n")


def _selection_key(entry: dict[str, Any]) -> tuple[float, float, float]:
    """Model selection: higher validation success rate, then fewer collisions, then higher mean
    return; equal keys keep the earlier."""
    return (entry["success_rate"], -entry["collision_rate"], entry.get("mean_return", -math.inf))


# ---------------------------------------------------------------------------------------------
# 4. Callbacks
# ---------------------------------------------------------------------------------------------
def make_callbacks(cfg: TrainConfig, state: dict[str, Any], stop_at: int | None = None):
    """Progress bar (to ``stop_at`` if given), validation-based selection and checkpoints, sharing the
    resumable ``state``."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    from agents import evaluate as ev
    from agents.normalize import ObservationNormalizer
    from agents.policy import TrainedPolicy

    run_dir = Path(cfg.run_dir)

    class TqdmCallback(BaseCallback):
        def _on_training_start(self) -> None:
            interactive = sys.stderr.isatty()  # in a log file: one line every 30 s, not every refresh
            self.pbar = tqdm(
                total=stop_at or cfg.total_timesteps,
                initial=self.model.num_timesteps,
                unit="step",
                desc="PPO",
                dynamic_ncols=True,
                smoothing=0.05,
                mininterval=0.5 if interactive else 30.0,
            )

        def _on_step(self) -> bool:
            if self.n_calls % 64 == 0:
                self.pbar.update(self.model.num_timesteps - self.pbar.n)
            return True

        def _on_training_end(self) -> None:
            self.pbar.n = self.model.num_timesteps
            self.pbar.close()

    class ValidationCallback(BaseCallback):
        """Every ``eval_freq`` env steps: deterministic episodes on the validation split."""

        def _init_callback(self) -> None:
            self.env = ev.make_eval_env(cfg.env_id, cfg.env_kwargs_config(cfg.val_split))
            ids = ev.split_scenario_ids(self.env, cfg.val_split)
            self.scenario_ids = ids[: cfg.eval_max_scenarios] if cfg.eval_max_scenarios else ids
            # a run on the batched core validates on it too: every episode of the protocol at once
            self.batched = None
            if cfg.vec_env == "batched" and cfg.eval_freq:
                self.batched = ev.BatchedProtocol(cfg.env_id, cfg.env_kwargs_config(cfg.val_split))

        def _on_step(self) -> bool:
            if cfg.eval_freq and self.model.num_timesteps >= state["next_eval"]:
                state["next_eval"] += cfg.eval_freq * (
                    1 + (self.model.num_timesteps - state["next_eval"]) // cfg.eval_freq
                )
                self.validate()
            return True

        def validate(self) -> dict[str, Any]:
            normalizer = ObservationNormalizer(self.training_env.stats_dict(), self.env.observation_space)
            policy = TrainedPolicy.from_model(self.model, normalizer, name="validation")  # frozen statistics snapshot
            if self.batched is not None:
                episodes = self.batched.run(policy, self.scenario_ids, start_offsets=cfg.eval_start_offsets)
            else:
                episodes = ev.run_protocol(
                    self.env, policy, self.scenario_ids, start_offsets=cfg.eval_start_offsets, progress=False
                )
            table = ev.benchmark_table(episodes)
            collisions = table["collision"]["count"] + table["vehicle_collision"]["count"]
            entry = {
                "num_timesteps": int(self.model.num_timesteps),
                "wall_time": time.time(),
                "success_rate": table["success"]["rate"],
                "collision_rate": collisions / table["episodes"],
                "timeout_rate": table["timeout"]["rate"],
                "mean_return": table["mean_return"]["mean"],
                "episodes": table["episodes"],
                "split": cfg.val_split,
            }
            for key in ("success_rate", "collision_rate", "timeout_rate", "mean_return"):
                self.logger.record(f"val/{key}", entry[key])
            best = state.get("best")
            if best is None or _selection_key(entry) > _selection_key(best):
                state["best"] = entry
                save_policy_dir(run_dir / "best", self.model, self.training_env, cfg, extra={"selection": entry})
                entry["selected"] = True
            state["history"].append(entry)
            atomic_write_text(
                run_dir / "selection.json",
                json.dumps(
                    {
                        "rule": "max validation success rate, ties: fewer collisions (pedestrian + vehicle), "
                        "then higher mean return; first wins",
                        "start_offsets": cfg.eval_start_offsets,
                        "best": state["best"],
                        "history": state["history"],
                    },
                    indent=1,
                )
                + "\n",
            )
            tqdm.write(
                f"[val @ {entry['num_timesteps']}] success {entry['success_rate']:.3f} collision "
                f"{entry['collision_rate']:.3f} timeout {entry['timeout_rate']:.3f}"
                + (" (new best)" if entry.get("selected") else "")
            )
            return entry

        def _on_training_end(self) -> None:
            self.env.close()

    class CheckpointCallback(BaseCallback):
        """Every ``checkpoint_freq`` env steps and at the end: checkpoints/step_<N>, then latest.json."""

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= state["next_checkpoint"]:
                self.save()
            return True

        def save(self) -> None:
            n = int(self.model.num_timesteps)
            state["last_saved"] = n
            # this session's work so far: a resume after a kill records it (see train)
            session = state["session"]
            session["steps"], session["wall_time_s"] = n - session["start_steps"], time.time() - session["started"]
            state["next_checkpoint"] = (n // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
            ckpt_root = run_dir / "checkpoints"
            save_policy_dir(
                ckpt_root / f"step_{n}", self.model, self.training_env, cfg, extra={**state, "num_timesteps": n}
            )
            atomic_write_text(
                ckpt_root / "latest.json", json.dumps({"step_dir": f"step_{n}", "num_timesteps": n}) + "\n"
            )
            for old in sorted(ckpt_root.glob("step_*"), key=lambda p: int(p.name.split("_")[1]))[:-2]:
                shutil.rmtree(old)  # keep the last two

        def _on_training_end(self) -> None:
            if state.get("last_saved") != self.model.num_timesteps:
                self.save()

    return TqdmCallback(), ValidationCallback(), CheckpointCallback()


# ---------------------------------------------------------------------------------------------
# 5. Train (fresh or resumed)
# ---------------------------------------------------------------------------------------------
def _append_session(path: Path, session: dict[str, Any]) -> dict[str, Any]:
    """Append one session entry to ``path`` (``training_time.json``), update the totals, write atomically."""
    record = json.loads(path.read_text()) if path.exists() else {"sessions": []}
    record["sessions"].append(session)
    record["num_timesteps"] = session["until_timesteps"]
    record["total_wall_time_s"] = round(sum(s["wall_time_s"] for s in record["sessions"]), 1)
    record["env_steps_per_s"] = round(
        sum(s["steps"] for s in record["sessions"]) / max(record["total_wall_time_s"], 1e-9), 1
    )
    atomic_write_text(path, json.dumps(record, indent=1) + "\n")
    return record


def record_training_time(path: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """Append one training session (env steps, wall seconds) to ``path`` and update the run's totals.

    A resumed run adds a session, so ``total_wall_time_s`` is the whole run's training time (without
    the time between sessions). Each session names its CPU and package versions (:mod:`agents.machine`): a
    seeded run is bit-identical on one machine, not always across machines. Written atomically; returns the
    file's content."""
    return _append_session(
        path,
        {
            "steps": summary["steps_this_session"],
            "wall_time_s": round(summary["wall_time_s"], 1),
            "until_timesteps": summary["num_timesteps"],
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "cpu_model": cpu_model(),
            "packages": package_versions(),
            **({"device": summary["device"]} if "device" in summary else {}),
            **({"stopped": True} if summary.get("stopped") else {}),
        },
    )


def record_interrupted_session(path: Path, session: dict[str, Any]) -> dict[str, Any]:
    """Append a session that was killed, as its last checkpoint saw it, with ``"interrupted": true``.

    ``session``: the ``"session"`` entry of that checkpoint's ``state.json`` (start step, steps and wall
    seconds until the checkpoint, CPU and packages; written by the checkpoint callback). The steps it
    trained after the checkpoint are lost (the resumed session trains them again) and are not counted."""
    return _append_session(
        path,
        {
            "steps": session["steps"],
            "wall_time_s": round(session["wall_time_s"], 1),
            "until_timesteps": session["start_steps"] + session["steps"],
            "interrupted": True,
            "cpu_model": session["cpu_model"],
            "packages": session["packages"],
        },
    )


def _checkpoint_step(path: Path) -> int:
    try:
        return int(path.name.split("_", 1)[1])
    except (IndexError, ValueError):
        return -1


def checkpoint_candidates(run_dir: Path) -> list[Path]:
    """The run's checkpoint directories, the one ``checkpoints/latest.json`` names first, then the others
    newest first (``latest.json`` unreadable: newest first)."""
    root = run_dir / "checkpoints"
    steps = sorted(
        (p for p in root.glob("step_*") if p.is_dir() and _checkpoint_step(p) >= 0), key=_checkpoint_step, reverse=True
    )
    try:
        latest = root / json.loads((root / "latest.json").read_text())["step_dir"]
    except (OSError, ValueError, KeyError, TypeError):
        return steps
    return [latest] + [p for p in steps if p != latest]


def load_checkpoint(run_dir: Path, venv, device: str = "cpu") -> tuple[Any, dict[str, Any]]:
    """The PPO model (on ``venv``, whose normalisation statistics are restored) and the resumable state of
    the run's latest readable checkpoint. A checkpoint that cannot be read is moved aside to
    ``checkpoints/corrupt_<name>`` and the previous one is used, with a note saying so; none readable is a
    :class:`UserError`."""
    from agents.ppo import SharedSpacePPO

    failures: list[str] = []
    for step_dir in checkpoint_candidates(run_dir):
        try:
            model = SharedSpacePPO.load(
                step_dir / "model.zip", env=venv, device=device, custom_objects={"tensorboard_log": str(run_dir / "tb")}
            )
            stats = json.loads((step_dir / "normalization.json").read_text())
            state = json.loads((step_dir / "state.json").read_text())
            venv.load_stats_dict(stats, source=str(step_dir / "normalization.json"))
        except Exception as exc:  # noqa: BLE001 - a truncated zip, bad JSON, a torch error: try the one before
            failures.append(f"{step_dir.name}: {type(exc).__name__}: {exc}")
            if step_dir.is_dir():
                aside = step_dir.with_name(f"corrupt_{step_dir.name}")
                shutil.rmtree(aside, ignore_errors=True)
                step_dir.rename(aside)
            continue
        if failures:
            print(
                f"note: --resume {run_dir}: {'; '.join(failures)}; moved aside to checkpoints/corrupt_*, resuming "
                f"from the previous checkpoint {step_dir.name} ({model.num_timesteps} steps)",
                file=sys.stderr,
            )
            atomic_write_text(
                run_dir / "checkpoints" / "latest.json",
                json.dumps({"step_dir": step_dir.name, "num_timesteps": int(model.num_timesteps)}) + "\n",
            )
        return model, state
    detail = "; ".join(failures) if failures else "no checkpoints/step_* directory"
    raise UserError(f"--resume {run_dir}: no readable checkpoint ({detail})")


def train(
    cfg: TrainConfig, resume: bool = False, callbacks: Sequence[Any] = (), stop_at: int | None = None,
    step_infos: bool = False,
) -> dict[str, Any]:
    """Train according to ``cfg``; with ``resume`` continue from ``cfg.run_dir``'s latest checkpoint.

    ``callbacks``: more SB3 callbacks, run after the run's own (progress, validation, checkpoints). With
    the batched envs their ``locals["infos"]`` hold the info dicts of the envs whose episode ended at the
    step only (the others are empty; see :func:`make_vec_env`), unless ``step_infos``.
    ``stop_at``: end this session once the run reaches this many env steps, with a checkpoint and no
    ``final/``; the learning-rate schedule still runs to ``cfg.total_timesteps``, so a later ``resume``
    continues the same run (a short-budget sweep whose runs can be finished later). The rollout in
    progress at the stop (fewer than ``n_steps * n_envs`` env steps) is counted but not trained on."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    if stop_at is not None and not 0 < stop_at < cfg.total_timesteps:
        raise ValueError(f"stop_at must be in (0, total_timesteps={cfg.total_timesteps}), got {stop_at}")

    torch.set_num_threads(1)
    device = resolve_device(cfg.device)
    run_dir = Path(cfg.run_dir)
    check_vec_env(cfg)
    check_env_config(cfg)
    venv = make_vec_env(cfg, step_infos=step_infos)
    try:
        if resume:
            model, state = load_checkpoint(run_dir, venv, device)
            model.update_threads = cfg.update_threads
            state.pop("num_timesteps", None)
            # the session that wrote this checkpoint was killed if training_time.json does not reach it:
            # record its work up to the checkpoint (the steps after it are lost and trained again)
            killed, timing = state.pop("session", None), run_dir / "training_time.json"
            recorded = json.loads(timing.read_text())["num_timesteps"] if timing.exists() else 0
            if killed and "steps" in killed and killed["start_steps"] + killed["steps"] > recorded:
                record_interrupted_session(timing, killed)
            # best/ may have been replaced after the last checkpoint: keep whichever wins the rule
            on_disk = run_dir / "best" / "state.json"
            if on_disk.exists():
                disk_best = json.loads(on_disk.read_text())["selection"]
                if state.get("best") is None or _selection_key(disk_best) > _selection_key(state["best"]):
                    state["best"] = disk_best
            if model.num_timesteps >= (stop_at or cfg.total_timesteps):
                print(
                    f"{run_dir}: already at {model.num_timesteps} >= {stop_at or cfg.total_timesteps} steps; "
                    "nothing to do"
                )
                return {"num_timesteps": model.num_timesteps, "best": state.get("best")}
        else:
            if (run_dir / "checkpoints" / "latest.json").exists():
                raise UserError(f"{run_dir} already holds a run; use --resume {run_dir} or another --run-dir")
            run_dir.mkdir(parents=True, exist_ok=True)
            model = make_model(cfg, venv, device)
            state = {"next_eval": cfg.eval_freq, "next_checkpoint": cfg.checkpoint_freq, "best": None, "history": []}
        cfg.save(run_dir / "config.json")

        remaining = cfg.total_timesteps - model.num_timesteps
        start, start_steps = time.time(), model.num_timesteps
        state["session"] = {
            "start_steps": int(start_steps),
            "started": start,
            "cpu_model": cpu_model(),
            "packages": package_versions(),
        }

        class StopAt(BaseCallback):  # SB3 ends learn() when a callback returns False (then saves the checkpoint)
            def _on_step(self) -> bool:
                return stop_at is None or self.num_timesteps < stop_at

        # total_timesteps stays the whole run's, so SB3's progress (the lr schedule) is the same with or without stop_at
        model.learn(
            total_timesteps=remaining,
            callback=CallbackList([*make_callbacks(cfg, state, stop_at), StopAt(), *callbacks]),
            reset_num_timesteps=not resume,
            tb_log_name="PPO",
        )
        wall = time.time() - start
        stopped = model.num_timesteps < cfg.total_timesteps
        if not stopped:
            save_policy_dir(run_dir / "final", model, venv, cfg, extra={"num_timesteps": int(model.num_timesteps)})
        summary = {
            "num_timesteps": int(model.num_timesteps),
            "steps_this_session": int(model.num_timesteps - start_steps),
            "wall_time_s": wall,
            "env_steps_per_s": (model.num_timesteps - start_steps) / max(wall, 1e-9),
            "best": state.get("best"),
            "stopped": stopped,
            "device": device,
        }
        record_training_time(run_dir / "training_time.json", summary)
        if stopped:
            print(
                f"{run_dir}: stopped at {model.num_timesteps} of {cfg.total_timesteps} steps; continue with "
                f"`python -m agents.train --resume {run_dir}`"
            )
        print(json.dumps(summary, indent=1))
        return summary
    finally:
        venv.close()


# ---------------------------------------------------------------------------------------------
# 6. Command line: every TrainConfig field is a flag; --config FILE gives the defaults
# ---------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from agents.recipes import HEADLINE

    p = ArgumentParser(
        prog="python -m agents.train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--recipe",
        default=None,
        help=f"a named recipe (agents/recipes/<name>.json; default {HEADLINE}); --list-recipes lists them",
    )
    p.add_argument("--list-recipes", action="store_true", help="print the recipes and what each changes, then exit")
    p.add_argument("--config", help="JSON file of TrainConfig fields over the recipe's (flags override it)")
    from agents.datasets import add_data_arguments

    add_data_arguments(p)
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR from its latest checkpoint "
        "(uses RUN_DIR/config.json; only --total-timesteps, --device and --update-threads may be changed; an "
        "unreadable latest "
        "checkpoint is moved aside and the previous one used)",
    )
    p.add_argument(
        "--stop-at",
        type=int,
        metavar="STEPS",
        help="end this session at STEPS env steps (checkpoint, "
        "no final/); the lr schedule still runs to --total-timesteps and --resume finishes the run",
    )
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        if f.name == "recipe":  # --recipe names the recipe the settings start from
            continue
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        kind = hints[f.name]
        if kind is bool:
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=f"(default {default})")
        elif kind in (int, float, str):
            p.add_argument(flag, type=kind, default=None, help=f"(default {default!r})")
        elif f.name == "net_arch":
            p.add_argument(
                flag,
                type=lambda s: [int(x) for x in s.split(",")],
                default=None,
                help=f"comma-separated hidden sizes (default {','.join(map(str, default))})",
            )
        else:
            p.add_argument(flag, type=_json_value, default=None, help=f"JSON (default {json.dumps(default)})")
    return p


def _json_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc.msg} at column {exc.colno}): {text!r}") from None


def _config_file(path: str) -> dict[str, Any]:
    """The TrainConfig fields a ``--config`` file sets (only those; validated)."""
    data = TrainConfig.load(path).to_dict()  # refuses unknown keys and bad values, naming the file
    given = json.loads(Path(path).read_text())
    return {k: data[k] for k in given}


#: the settings a resumed run may change (the step budget and the hardware)
RESUME_CHANGES = ("total_timesteps", "device", "update_threads")


def config_from_args(args: argparse.Namespace) -> tuple[TrainConfig, bool]:
    """The run's TrainConfig: the recipe, then ``--config``, then the flags; or the run's own for ``--resume``."""
    from agents.config import merge_env_config
    from agents.datasets import data_env_config
    from agents.recipes import HEADLINE, load_recipe

    names = [f.name for f in dataclasses.fields(TrainConfig) if f.name != "recipe"]
    overrides = {name: getattr(args, name) for name in names if getattr(args, name) is not None}
    data = data_env_config(args)  # the recording the run trains on (--data), merged into its env config
    if args.resume:
        if not (Path(args.resume) / "config.json").is_file():
            raise UserError(f"--resume {args.resume}: no run there (no config.json); start one with --run-dir")
        if args.recipe or args.config or data:
            raise UserError(f"--resume {args.resume}: the run's settings are in its config.json; drop --recipe, "
                            "--config and --data")
        cfg = TrainConfig.load(Path(args.resume) / "config.json")
        changed = {k for k, v in overrides.items() if getattr(cfg, k) != v} - set(RESUME_CHANGES)
        if changed:
            raise UserError(
                f"--resume {args.resume}: cannot change {sorted(changed)} of a run; only "
                + ", ".join("--" + k.replace("_", "-") for k in RESUME_CHANGES)
            )
        return cfg.replace(**overrides, run_dir=str(args.resume)), True
    recipe = load_recipe(args.recipe or HEADLINE)
    base: dict[str, Any] = {**recipe.config, "recipe": recipe.name}
    if args.config:
        given = _config_file(args.config)
        if not args.recipe and "recipe" not in given:
            given["recipe"] = None  # the file's settings, not a named recipe (its missing fields: the defaults)
        base.update(given)
    if "env_config" in overrides:
        if not isinstance(overrides["env_config"], dict):
            raise UserError(f"--env-config: expected a JSON object, got {overrides['env_config']!r}")
        same_env = overrides.get("env_id", base["env_id"]) == base["env_id"]
        overrides["env_config"] = merge_env_config(base["env_config"] if same_env else {}, overrides["env_config"])
    elif overrides.get("env_id", base["env_id"]) != base["env_id"]:
        overrides["env_config"] = {}  # the recipe's env options are its env's
    if data:
        overrides["env_config"] = {**overrides.get("env_config", base["env_config"]), **data}
    return TrainConfig.from_dict({**base, **overrides}, source="settings"), False


@command
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    args = build_parser().parse_args(argv)
    if args.list_recipes:
        from agents.recipes import recipe_table

        print(recipe_table(), end="")
        return {}
    try:
        cfg, resume = config_from_args(args)
    except UserError:
        raise
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.stop_at is not None and not 0 < args.stop_at < cfg.total_timesteps:
        raise UserError(
            f"--stop-at {args.stop_at}: expected a step count between 0 and --total-timesteps ({cfg.total_timesteps})"
        )
    return train(cfg, resume=resume, stop_at=args.stop_at)


def cli() -> int:
    """Console-script entry point (``main`` returns results for programmatic use; this returns 0)."""
    with cli_errors():
        main()
    return 0


if __name__ == "__main__":
    cli()
