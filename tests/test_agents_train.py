"""Short PPO runs on the stand-in env: save, reload, evaluate; resume continues the step count."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from test_agents_standin_env import ENV_ID

from agents import evaluate as ev
from agents.config import TrainConfig
from agents.machine import cpu_model
from agents.policy import load_trained_policy
from agents.train import main as train_main

TINY = [
    "--env-id",
    ENV_ID,
    "--vec-env",
    "dummy",  # the batched env runs SharedSpace ids only
    "--rules",
    "highway",
    "--env-config",
    '{"n_pedestrians": 8}',
    "--n-envs",
    "2",
    "--n-steps",
    "128",
    "--batch-size",
    "128",
    "--n-epochs",
    "2",
    "--embed-dim",
    "16",
    "--n-heads",
    "2",
    "--features-dim",
    "32",
    "--net-arch",
    "32",
    "--checkpoint-freq",
    "256",
    "--eval-freq",
    "512",
    "--eval-start-offsets",
    "[null]",
    "--seed",
    "1",
]


def test_smoke_run_saves_reloads_and_evaluates(tmp_path):
    run = tmp_path / "run"
    summary = train_main(TINY + ["--run-dir", str(run), "--total-timesteps", "1024"])
    assert summary["num_timesteps"] == 1024
    for d in ("best", "final"):
        assert {p.name for p in (run / d).iterdir()} >= {"model.zip", "normalization.json", "config.json"}
    selection = json.loads((run / "selection.json").read_text())
    assert [h["num_timesteps"] for h in selection["history"]] == [512, 1024]
    assert all(h["split"] == "validation" and h["episodes"] == 4 for h in selection["history"])
    assert TrainConfig.load(run / "config.json").env_id == ENV_ID

    out = tmp_path / "results"
    results = ev.main(
        [
            "--policy",
            str(run / "best"),
            "--split",
            "test",
            "--out-dir",
            str(out),
            "--no-progress",
            "--start-offsets",
            "0",
            "--video",
            "17",
        ]
    )
    table = results["paper"]["table"]
    assert table["episodes"] == 4 and results["paper"]["protocol"]["split"] == "test"
    assert (
        sum(
            table[k]["count"]
            for k in ("success", "collision", "vehicle_collision", "out_of_bounds", "timeout", "other")
        )
        == 4
    )
    assert (out / "run_test.md").exists() and (out / "run_test.csv").exists()  # named after the run
    assert (out / "videos" / "run_test_17.gif").stat().st_size > 0
    # the reloaded policy acts like the policy evaluated during training (same stats, deterministic)
    again = ev.main(["--policy", str(run / "best"), "--split", "test", "--out-dir", str(out), "--no-progress"])
    assert again["paper"]["episodes"] == results["paper"]["episodes"]


def test_resume_continues_the_step_count(tmp_path):
    run = tmp_path / "run"
    train_main(TINY + ["--run-dir", str(run), "--total-timesteps", "512", "--vec-env", "dummy", "--eval-freq", "0"])
    latest = json.loads((run / "checkpoints" / "latest.json").read_text())
    assert latest["num_timesteps"] == 512
    summary = train_main(["--resume", str(run), "--total-timesteps", "1024"])
    assert summary["num_timesteps"] == 1024 and summary["steps_this_session"] == 512
    latest = json.loads((run / "checkpoints" / "latest.json").read_text())
    assert latest["num_timesteps"] == 1024
    assert sorted(p.name for p in (run / "checkpoints").glob("step_*")) == ["step_1024", "step_768"]
    timing = json.loads((run / "training_time.json").read_text())
    assert [s["steps"] for s in timing["sessions"]] == [512, 512] and timing["num_timesteps"] == 1024
    assert timing["total_wall_time_s"] == pytest.approx(sum(s["wall_time_s"] for s in timing["sessions"]))
    assert all(s["cpu_model"] == cpu_model() and s["cpu_model"] for s in timing["sessions"])
    assert all(s["packages"]["torch"] == torch.__version__ and s["packages"]["numpy"] for s in timing["sessions"])
    with pytest.raises(SystemExit, match="already holds a run"):
        train_main(TINY + ["--run-dir", str(run), "--total-timesteps", "512", "--vec-env", "dummy"])
    with pytest.raises(SystemExit, match="cannot change"):
        train_main(["--resume", str(run), "--learning-rate", "0.1"])


def test_a_killed_session_is_recorded_up_to_its_last_checkpoint(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.train import train

    class Killed(Exception):
        pass

    class KillAfter(BaseCallback):  # stands in for the process being killed between checkpoints
        def _on_step(self) -> bool:
            if self.num_timesteps > 512:
                raise Killed
            return True

    cfg = TrainConfig(
        env_id=ENV_ID,
        vec_env="dummy",
        rules="highway",
        env_config={"n_pedestrians": 8},
        n_envs=2,
        n_steps=128,
        batch_size=128,
        n_epochs=2,
        embed_dim=16,
        n_heads=2,
        features_dim=32,
        net_arch=[32],
        checkpoint_freq=256,
        eval_freq=0,
        seed=1,
        total_timesteps=1024,
        run_dir=str(tmp_path / "run"),
    )
    run = tmp_path / "run"
    with pytest.raises(Killed):
        train(cfg, callbacks=[KillAfter()])
    assert not (run / "training_time.json").exists()  # the killed session never reached its own record
    assert json.loads((run / "checkpoints" / "latest.json").read_text())["num_timesteps"] == 512
    summary = train_main(["--resume", str(run)])
    assert summary["num_timesteps"] == 1024 and summary["steps_this_session"] == 512
    timing = json.loads((run / "training_time.json").read_text())
    killed, resumed = timing["sessions"]
    assert killed["interrupted"] is True and killed["steps"] == 512 and killed["until_timesteps"] == 512
    assert (
        killed["wall_time_s"] > 0
        and killed["cpu_model"] == cpu_model()
        and killed["packages"]["torch"] == torch.__version__
    )
    assert "interrupted" not in resumed and resumed["until_timesteps"] == 1024
    assert timing["num_timesteps"] == 1024 and timing["total_wall_time_s"] == pytest.approx(
        killed["wall_time_s"] + resumed["wall_time_s"]
    )
    # a finished run resumed for more steps adds no interrupted session: its record reaches the checkpoint
    train_main(["--resume", str(run), "--total-timesteps", "1280"])
    timing = json.loads((run / "training_time.json").read_text())
    assert [s.get("interrupted", False) for s in timing["sessions"]] == [True, False, False]
    assert [s["until_timesteps"] for s in timing["sessions"]] == [512, 1024, 1280]


def test_extra_callbacks_run_after_the_runs_own(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.train import train

    seen = []

    class RolloutEnds(BaseCallback):
        def _on_rollout_end(self) -> None:
            seen.append(self.num_timesteps)

        def _on_step(self) -> bool:
            return True

    cfg = TrainConfig(
        env_id=ENV_ID,
        vec_env="dummy",
        rules="highway",
        env_config={"n_pedestrians": 8},
        n_envs=2,
        n_steps=128,
        batch_size=128,
        n_epochs=2,
        embed_dim=16,
        n_heads=2,
        features_dim=32,
        net_arch=[32],
        checkpoint_freq=256,
        eval_freq=0,
        seed=1,
        total_timesteps=512,
        run_dir=str(tmp_path / "run"),
    )
    summary = train(cfg, callbacks=[RolloutEnds()])
    assert seen == [256, 512] and summary["num_timesteps"] == 512
    assert (tmp_path / "run" / "checkpoints" / "step_512").is_dir()  # the run's own callbacks still ran


def test_unknown_config_keys_are_rejected_with_the_valid_list(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"learnin_rate": 0.1}')
    with pytest.raises(
        SystemExit, match=r"unknown keys \['learnin_rate'\] \(did you mean 'learning_rate'\?\); valid keys: \['env_id'"
    ):
        train_main(["--config", str(bad)])


def test_help_works_without_an_env():
    out = subprocess.run(
        [sys.executable, "-m", "agents.train", "--help"],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
        check=True,
    ).stdout
    assert "--resume" in out and "--total-timesteps" in out


def test_a_crash_while_saving_leaves_the_previous_policy_intact(tmp_path):
    from agents.train import save_policy_dir

    class Model:
        def __init__(self, payload):
            self.payload = payload

        def save(self, buffer):
            if self.payload is None:
                raise RuntimeError("disk full")
            buffer.write(self.payload)

    class Stats:
        def stats_dict(self):
            return {"format": "x"}

    cfg = TrainConfig(env_id=ENV_ID)
    save_policy_dir(tmp_path / "best", Model(b"old weights"), Stats(), cfg)
    with pytest.raises(RuntimeError, match="disk full"):
        save_policy_dir(tmp_path / "best", Model(None), Stats(), cfg)
    assert (tmp_path / "best" / "model.zip").read_bytes() == b"old weights"
    save_policy_dir(tmp_path / "best", Model(b"new weights"), Stats(), cfg)
    assert (tmp_path / "best" / "model.zip").read_bytes() == b"new weights"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best"]


def test_policy_only_bundle_acts_like_the_full_model(tmp_path):
    import numpy as np
    from test_agents_standin_env import StandInEnv

    run = tmp_path / "run"
    train_main(TINY + ["--run-dir", str(run), "--total-timesteps", "256", "--vec-env", "dummy", "--eval-freq", "0"])
    from agents.bundle import main as bundle_main

    full = load_trained_policy(str(run / "final"))
    bundle = tmp_path / "policies" / "tiny"
    assert bundle_main([str(run / "final"), "--name", "tiny", "--out-root", str(tmp_path / "policies")]) == 0
    assert sorted(p.name for p in bundle.iterdir()) == [
        "config.json",
        "normalization.json",
        "policy.zip",
    ]  # no validation ran
    with pytest.raises(SystemExit, match="exists"):
        bundle_main([str(run / "final"), "--name", "tiny", "--out-root", str(tmp_path / "policies")])
    small = load_trained_policy(str(bundle))
    assert (bundle / "policy.zip").stat().st_size < (run / "final" / "model.zip").stat().st_size
    env = StandInEnv({"split": "test"})
    obs, _ = env.reset(options={"scenario_id": 17})
    for _ in range(5):
        a, b = full.act(obs), small.act(obs)
        np.testing.assert_allclose(a, b, rtol=1e-6)
        obs, *_ = env.step(a)


def test_selection_prefers_success_then_fewer_collisions_and_keeps_the_earlier_on_ties():
    from agents.train import _selection_key

    a = {"success_rate": 0.5, "collision_rate": 0.10}
    b = {"success_rate": 0.5, "collision_rate": 0.05}
    c = {"success_rate": 0.6, "collision_rate": 0.30}
    assert _selection_key(b) > _selection_key(a) and _selection_key(c) > _selection_key(b)
    assert not _selection_key(dict(b)) > _selection_key(b)  # a tie does not replace the earlier best
    assert _selection_key({**b, "mean_return": 2.0}) > _selection_key({**b, "mean_return": 1.0})  # then the return


def test_resolve_env_config_merges_option_dicts_onto_the_rules():
    from agents.config import resolve_env_config

    cfg = resolve_env_config("paper", {"action": {"allow_reverse": False}, "forecaster": "none"}, "train")
    assert cfg["action"] == {
        "type": "Unicycle",
        "max_speed": 15 / 3.6,
        "max_heading_change": 0.1,
        "allow_reverse": False,
    }
    assert cfg["forecaster"] == "none" and cfg["split"] == "train" and cfg["ego_shape"] == "circle"
    # another action type replaces the rules' options instead of inheriting the unicycle's
    other = resolve_env_config("paper", {"action": {"type": "ContinuousAction"}}, "test")
    assert other["action"] == {"type": "ContinuousAction"}
    # the rules' own dict is not mutated
    assert resolve_env_config("paper", {}, "train")["action"]["allow_reverse"] is True


def test_evaluation_envs_start_at_the_published_frame_even_if_training_draws_start_frames():
    from agents.config import evaluation_env_config
    from predictor.data import AgentClass
    from predictor.data.synthetic import SceneBuilder

    assert evaluation_env_config({"forecaster": "none"}) == {"forecaster": "none"}  # nothing added
    assert evaluation_env_config({"random_start_frames": 15, "split": "test"}) == {
        "random_start_frames": 0,
        "split": "test",
    }
    assert evaluation_env_config({"goal_margin": 0.5}) == {"goal_margin": 0.0}  # the published 2 m goal
    b = SceneBuilder(21)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -3.0), (0.0, 0.0))
    b.add((30.0, 3.0), (0.0, 0.0))
    env = ev.make_eval_env(
        "sharedspace_env:SharedSpace-v0",
        {
            "recording": b.build(),
            "scenario_protocol": "all",
            "split": "all",
            "forecaster": "none",
            "random_start_frames": 10,
        },
    )
    assert {env.reset(seed=s)[1]["start_frame"] for s in range(20)} == {5}


def test_cpu_model_falls_back_to_platform_without_proc_cpuinfo(monkeypatch):
    import builtins
    import platform

    from agents import machine

    real_open = builtins.open

    def no_cpuinfo(path, *args, **kwargs):
        if str(path) == "/proc/cpuinfo":
            raise FileNotFoundError(path)
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", no_cpuinfo)
    monkeypatch.setattr(platform, "processor", lambda: "")
    monkeypatch.setattr(platform, "machine", lambda: "testarch")
    assert machine.cpu_model() == "testarch"


def test_package_versions_name_missing_packages():
    from agents.machine import package_versions

    versions = package_versions(("numpy", "no-such-distribution-xyz"))
    assert versions["numpy"] == __import__("numpy").__version__ and versions["no-such-distribution-xyz"] is None


def test_stop_at_ends_the_session_resumably_with_the_whole_runs_schedule(tmp_path):
    from stable_baselines3 import PPO

    run = tmp_path / "run"
    with pytest.raises(SystemExit, match="--stop-at 1024: expected"):
        train_main(TINY + ["--run-dir", str(run), "--total-timesteps", "1024", "--stop-at", "1024"])
    summary = train_main(
        TINY + ["--run-dir", str(run), "--total-timesteps", "1024", "--eval-freq", "256", "--stop-at", "512"]
    )
    assert summary["num_timesteps"] == 512 and summary["stopped"] is True
    assert not (run / "final").exists()  # not finished: driving_study.sh and training_record.py see it as unfinished
    assert json.loads((run / "checkpoints" / "latest.json").read_text())["num_timesteps"] == 512
    assert [h["num_timesteps"] for h in json.loads((run / "selection.json").read_text())["history"]] == [256, 512]
    # the schedule is the 1024-step run's (linear from the initial rate), not one that ends at the stop
    model = PPO.load(run / "checkpoints" / "step_512" / "model.zip", device="cpu")
    assert model._total_timesteps == 1024
    lr = TrainConfig().learning_rate
    assert model.lr_schedule(model._current_progress_remaining) == pytest.approx(lr * (1 - 256 / 1024))
    timing = json.loads((run / "training_time.json").read_text())
    assert timing["sessions"][0]["stopped"] is True and timing["num_timesteps"] == 512
    summary = train_main(["--resume", str(run)])
    assert summary["num_timesteps"] == 1024 and summary["stopped"] is False and (run / "final").is_dir()
    timing = json.loads((run / "training_time.json").read_text())
    assert [s.get("stopped", False) for s in timing["sessions"]] == [True, False]
    assert not any(s.get("interrupted") for s in timing["sessions"])  # a stop is not a kill
    assert [h["num_timesteps"] for h in json.loads((run / "selection.json").read_text())["history"]] == [
        256,
        512,
        768,
        1024,
    ]


def test_resume_from_a_corrupt_latest_checkpoint_falls_back_to_the_previous_one(tmp_path, capsys):
    run = tmp_path / "run"
    train_main(TINY + ["--run-dir", str(run), "--total-timesteps", "512", "--vec-env", "dummy", "--eval-freq", "0"])
    assert sorted(p.name for p in (run / "checkpoints").glob("step_*")) == ["step_256", "step_512"]
    (run / "checkpoints" / "step_512" / "model.zip").write_bytes(b"not a zip")
    capsys.readouterr()
    summary = train_main(["--resume", str(run), "--total-timesteps", "768"])
    err = capsys.readouterr().err
    assert (
        "note: --resume" in err
        and "step_512: " in err
        and "resuming from the previous checkpoint step_256 (256 steps)" in err
    )
    assert summary["num_timesteps"] == 768 and summary["steps_this_session"] == 512
    assert (run / "checkpoints" / "corrupt_step_512").is_dir()  # kept for inspection, out of the way
    assert json.loads((run / "checkpoints" / "latest.json").read_text())["num_timesteps"] == 768
    # nothing readable left: one line naming every checkpoint tried
    for step in (run / "checkpoints").glob("step_*"):
        (step / "normalization.json").write_text("{")
    with pytest.raises(
        SystemExit, match=r"--resume .*: no readable checkpoint \(step_768: JSONDecodeError.*; step_512: "
    ):
        train_main(["--resume", str(run), "--total-timesteps", "1024"])


def test_the_device_is_recorded_in_the_runs_config_and_training_record(tmp_path):
    run = tmp_path / "run"
    train_main(TINY + ["--run-dir", str(run), "--total-timesteps", "256", "--eval-freq", "0", "--device", "auto"])
    assert TrainConfig.load(run / "config.json").device == "auto"
    timing = json.loads((run / "training_time.json").read_text())
    assert timing["sessions"][0]["device"] == ("cuda" if torch.cuda.is_available() else "cpu")
    assert TrainConfig().device == "cpu"


def test_the_same_seed_gives_the_same_run_on_one_machine(tmp_path):
    # bit-identical on one machine and build; other CPUs may differ in the last bits and diverge
    def run(name: str, seed: str) -> tuple[list, dict]:
        train_main(TINY + ["--run-dir", str(tmp_path / name), "--total-timesteps", "512", "--seed", seed])
        history = json.loads((tmp_path / name / "selection.json").read_text())["history"]
        model = load_trained_policy(str(tmp_path / name / "final")).model
        params = getattr(model, "policy", model).state_dict()
        return [{k: v for k, v in h.items() if "time" not in k} for h in history], params

    (history_a, params_a), (history_b, params_b) = run("a", "1"), run("b", "1")
    assert history_a and history_a == history_b
    assert params_a.keys() == params_b.keys() and all(torch.equal(params_a[k], params_b[k]) for k in params_a)
    _, params_c = run("c", "2")
    assert not all(torch.equal(params_a[k], params_c[k]) for k in params_a)
