"""studies/driving/large_batch: the fixed candidates, their run configs and the selection rule."""

from __future__ import annotations

import json

import pytest

from agents.errors import UserError
from studies.driving import large_batch as lb


def test_every_candidate_is_a_valid_headline_run_on_the_batched_env(tmp_path):
    study = lb.load_study()
    assert study["seed"] == 0 and len(study["candidates"]) >= 4
    for name in study["candidates"]:
        cfg = lb.train_config(study, name, tmp_path)
        assert cfg.vec_env == "batched" and cfg.val_split == "validation" and cfg.recipe == "headline"
        assert cfg.env_config["forecaster"] == "pcg_cached" and cfg.total_timesteps == study["common"]["total_timesteps"]
        assert cfg.n_steps * cfg.n_envs % cfg.batch_size == 0  # whole minibatches
    with pytest.raises(UserError, match="did you mean 'e2-b4096-lr5e-4'"):
        lb.train_config(study, "e2-b4096-lr5e4", tmp_path)


def _record(path, candidate, successes, epochs, batch, envs=256):
    history = [{"num_timesteps": 250_000 * (i + 1), "success_rate": s, "collision_rate": 1 - s, "timeout_rate": 0.0}
               for i, s in enumerate(successes)]
    record = {"run": lb.run_name(candidate, 0), "finished": True, "selection": {"history": history},
              "config": {"n_envs": envs, "n_steps": 32, "batch_size": batch, "n_epochs": epochs,
                         "learning_rate": 3e-4},
              "training_time": {"total_wall_time_s": 100.0, "env_steps_per_s": 5000.0}}
    (path / f"{lb.run_name(candidate, 0)}.json").write_text(json.dumps(record))


def test_the_rule_adopts_the_cheapest_candidate_within_the_margin_of_the_best(tmp_path):
    study = {**lb.load_study(), "candidates": {"a": {}, "b": {}, "c": {}, "d": {}},
             "descriptions": {"a": "A", "b": "B", "c": "C", "d": "D"}}
    _record(tmp_path, "a", [0.1, 0.95, 0.95, 0.95, 0.95, 0.95], epochs=5, batch=2048)  # the best, expensive
    _record(tmp_path, "b", [0.99, 0.94, 0.94, 0.94, 0.94, 0.94], epochs=2, batch=2048)  # within 0.02: tied
    _record(tmp_path, "c", [0.9] * 6, epochs=2, batch=4096)  # cheaper still, but 0.05 below
    rows, adopted = lb.rank(study, lb.read_records(study, tmp_path))
    assert [r["candidate"] for r in rows] == ["a", "b", "c"] and adopted == "b"
    assert rows[0]["evaluations"] == [500_000, 750_000, 1_000_000, 1_250_000, 1_500_000]  # the last 5 only
    text = lb.table(study, tmp_path)
    assert "| 2 | `b` | B | 0.940 |" in text and "Adopted: `b`" in text and "Not finished (not ranked): d" in text


def test_large_batch_help_and_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        lb.main(["--help"])
    assert exit_info.value.code == 0 and "large_batch.json" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no finished run of the study"):
        lb.main(["table", "--records", str(tmp_path)])
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(SystemExit, match="missing keys"):
        lb.main(["table", "--study", str(tmp_path / "bad.json")])
