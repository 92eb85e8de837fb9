"""PPO on the batched env: agents.train's default path trains, saves, reloads and evaluates; its rollouts
are the single-env path's; SharedSpacePPO's batched timeout bootstrap is SB3's."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from agents import evaluate as ev
from agents.config import TrainConfig
from agents.train import main as train_main
from agents.train import make_model, make_vec_env
from predictor.data.synthetic import random_plaza, write_csv

SMALL_MODEL = ["--embed-dim", "16", "--n-heads", "2", "--features-dim", "32", "--net-arch", "32"]


@pytest.fixture(scope="module")
def plaza_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("plaza") / "plaza.csv"
    write_csv(random_plaza(60, pedestrians=16, vehicles=6, cyclists=1, seed=4), path)
    return path


def _config(plaza_csv, run_dir, **changes) -> TrainConfig:
    base = dict(env_config={"forecaster": "constant_velocity", "dataset": str(plaza_csv), "scenario_protocol": "all",
                            "random_start_frames": 4, "observation": {"closest_approach": True},
                            "timeout_margin": 2.0},
                train_split="all", val_split="all", n_envs=6, n_steps=40, batch_size=48, n_epochs=1, embed_dim=16,
                n_heads=2, features_dim=32, net_arch=[32], eval_freq=0, run_dir=str(run_dir), seed=3)
    return TrainConfig(**{**base, **changes})


def _first_rollout(cfg: TrainConfig, model_class=None):
    """The rollout buffer of the first update of a fresh model on ``cfg``'s envs."""
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    venv = make_vec_env(cfg)
    model = make_model(cfg, venv)
    if model_class is not None:  # the same model under another class (same weights and seeds)
        model.__class__ = model_class
    model._setup_learn(cfg.n_steps * cfg.n_envs, None)

    class Nothing(BaseCallback):
        def _on_step(self) -> bool:
            return True

    callback = Nothing()
    callback.init_callback(model)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, cfg.n_steps)
    buffer = model.rollout_buffer
    out = {"rewards": buffer.rewards.copy(), "returns": buffer.returns.copy(), "actions": buffer.actions.copy(),
           "starts": buffer.episode_starts.copy(), "values": buffer.values.copy(),
           **{f"obs.{k}": v.copy() for k, v in buffer.observations.items()}}
    venv.close()
    return out


def test_the_batched_env_gives_the_single_env_paths_rollout(plaza_csv, tmp_path):
    batched = _first_rollout(_config(plaza_csv, tmp_path / "b", vec_env="batched"))
    dummy = _first_rollout(_config(plaza_csv, tmp_path / "d", vec_env="dummy"))
    assert batched["starts"][1:].any(), "no episode ended: the comparison would not cover resets"
    for key in dummy:
        np.testing.assert_allclose(batched[key], dummy[key], rtol=0, atol=1e-4, err_msg=key)


def test_batched_timeout_bootstrap_equals_sb3s_one_call_per_episode(plaza_csv, tmp_path):
    from stable_baselines3 import PPO

    # short episodes: many time out inside one rollout
    cfg = _config(plaza_csv, tmp_path / "t", n_envs=8, n_steps=40, batch_size=64,
                  env_config={"forecaster": "none", "dataset": str(plaza_csv), "scenario_protocol": "all",
                              "timeout_margin": 0.0, "action": {"type": "Unicycle", "max_speed": 0.5}})
    ours = _first_rollout(cfg)
    sb3 = _first_rollout(cfg, model_class=PPO)
    np.testing.assert_array_equal(ours["starts"], sb3["starts"])
    assert ours["starts"][1:].sum() >= 8  # timeouts happened
    for key in sb3:
        np.testing.assert_allclose(ours[key], sb3[key], rtol=0, atol=1e-5, err_msg=key)


def test_ppo_on_the_batched_env_through_agents_train_saves_reloads_and_evaluates(hbs, tmp_path):
    run = tmp_path / "run"
    argv = ["--run-dir", str(run), "--total-timesteps", "768", "--n-envs", "16", "--n-steps", "16", "--batch-size",
            "128", "--n-epochs", "1", "--eval-freq", "512", "--eval-max-scenarios", "2", "--eval-start-offsets",
            "[5]", "--checkpoint-freq", "512", *SMALL_MODEL]
    summary = train_main(argv)
    assert summary["num_timesteps"] == 768
    cfg = TrainConfig.load(run / "config.json")
    assert cfg.vec_env == "batched" and cfg.recipe == "headline"  # the default path
    selection = json.loads((run / "selection.json").read_text())
    assert [h["num_timesteps"] for h in selection["history"]] == [512] and selection["history"][0]["episodes"] == 2
    for d in ("best", "final"):
        assert {p.name for p in (run / d).iterdir()} >= {"model.zip", "normalization.json", "config.json"}
    resumed = train_main(["--resume", str(run), "--total-timesteps", "1024"])
    assert resumed["num_timesteps"] == 1024 and resumed["steps_this_session"] == 256
    results = ev.main(["--policy", str(run / "final"), "--split", "test", "--scenarios", "260,271", "--out-dir",
                       str(tmp_path / "results"), "--no-progress", "--forecaster", "constant_velocity"])
    table = results["paper"]["table"]
    assert table["episodes"] == 2
    assert sum(table[k]["count"] for k in ("success", "collision", "out_of_bounds", "timeout", "other")) == 2


def test_the_batched_env_refuses_an_env_it_does_not_run(tmp_path):
    from test_agents_standin_env import ENV_ID

    with pytest.raises(SystemExit, match="--vec-env batched runs SharedSpace-v0 and SharedSpacePaper-v0 only, "
                                         f"not --env-id {ENV_ID}; use --vec-env dummy"):
        train_main(["--env-id", ENV_ID, "--run-dir", str(tmp_path / "r"), "--total-timesteps", "64"])


def test_batched_validation_runs_the_single_env_protocol(plaza_csv, tmp_path):
    from agents.normalize import ObservationNormalizer
    from agents.policy import TrainedPolicy

    cfg = _config(plaza_csv, tmp_path / "v", vec_env="dummy")
    venv = make_vec_env(cfg)
    model = make_model(cfg, venv)  # untrained weights: a policy that acts on the observation
    config = cfg.env_kwargs_config("all")
    env = ev.make_eval_env(cfg.env_id, config)
    policy = TrainedPolicy.from_model(model, ObservationNormalizer(venv.stats_dict(), env.observation_space))
    ids = ev.split_scenario_ids(env, "all")
    single = ev.run_protocol(env, policy, ids, start_offsets=[5, 7, None], progress=False)
    protocol = ev.BatchedProtocol(cfg.env_id, config, max_envs=4)  # 9 episodes: batches of 4, 4 and 1
    for _ in range(2):  # the cores are reused
        batched = protocol.run(policy, ids, start_offsets=[5, 7, None])
        assert [(e.scenario_id, e.start_offset, e.outcome, e.steps) for e in batched] == \
            [(e.scenario_id, e.start_offset, e.outcome, e.steps) for e in single]
        for a, b in zip(single, batched, strict=True):
            assert b.episode_return == pytest.approx(a.episode_return, abs=1e-4)
            assert b.record.path_length == pytest.approx(a.record.path_length, abs=1e-6)
            assert b.record.intrusion_ratio == pytest.approx(a.record.intrusion_ratio, abs=1e-9)
        assert ev.benchmark_table(batched)["success"] == ev.benchmark_table(single)["success"]
    assert len({e.outcome for e in single}) >= 2  # the episodes end in different ways
    venv.close()
