"""``sharedspace jobs run``: tiny training jobs on a local Ray instance; finished jobs are skipped, a stopped
one resumes, the records are the ones the study's runner writes. Ray must start here (no skip)."""

from __future__ import annotations

import json

import pytest

from agents.errors import UserError
from agents.jobs import load_jobs
from agents.jobs import main as jobs_main
from predictor.data.synthetic import random_plaza, write_csv

TINY = ["--n-envs", "4", "--n-steps", "16", "--batch-size", "64", "--n-epochs", "1", "--embed-dim", "8",
        "--n-heads", "2", "--features-dim", "16", "--net-arch", "16", "--train-split", "all", "--val-split", "all",
        "--eval-freq", "64", "--eval-max-scenarios", "1", "--eval-start-offsets", "[5]", "--checkpoint-freq", "64"]


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray instance for the module (its workers are reused by the jobs of every test); a
    machine where Ray cannot start fails here."""
    import ray

    from agents.jobs import local_ray_options

    ray.init(include_dashboard=False, logging_level="warning", **local_ray_options(2))
    yield
    ray.shutdown()


def _job_file(tmp_path, jobs) -> str:
    csv = tmp_path / "plaza.csv"
    if not csv.exists():
        write_csv(random_plaza(40, pedestrians=10, vehicles=4, seed=9), csv)
    env = {"dataset": str(csv), "scenario_protocol": "all", "forecaster": "constant_velocity"}
    spec = {"records": "records", "jobs": [{**j, "env_config": env, "args": TINY + j.get("args", [])} for j in jobs]}
    path = tmp_path / "jobs.json"
    path.write_text(json.dumps(spec))
    return str(path)


def test_jobs_run_on_a_local_ray_instance_skip_finished_and_resume_stopped(tmp_path, capsys, monkeypatch):
    from agents.train import main as train_main

    monkeypatch.chdir(tmp_path)  # relative paths of a job file are the current directory's
    evaluate = {"forecasters": "auto", "split": "all", "start_offsets": [], "out_dir": "results"}
    path = _job_file(tmp_path, [
        {"name": "a", "seed": 0, "args": ["--total-timesteps", "128"], "evaluate": evaluate},
        {"run_dir": "runs/b", "seed": 1, "args": ["--total-timesteps", "128"]},
    ])
    jobs = load_jobs(path)
    assert [j.name for j in jobs] == ["a", "b"] and jobs[0].run_dir == str(tmp_path / "runs" / "a")
    # job b was started by hand and stopped halfway: the runner resumes it
    train_main(jobs[1].train_argv() + ["--stop-at", "64"])
    assert jobs[1].state() == "stopped"
    results = jobs_main(["run", path, "--num-cpus", "2"])
    assert [(r["name"], r["status"], r["num_timesteps"]) for r in results] == [("a", "trained", 128),
                                                                                ("b", "resumed", 128)]
    for name in ("a", "b"):
        record = json.loads((tmp_path / "records" / f"{name}.json").read_text())  # training_record's layout
        assert record["run"] == name and record["finished"] and record["config"]["seed"] == {"a": 0, "b": 1}[name]
        assert record["training_time"]["num_timesteps"] == 128
    assert [s["steps"] for s in json.loads((tmp_path / "runs/b/training_time.json").read_text())["sessions"]] == \
        [64, 64]
    result = json.loads((tmp_path / "results" / "a_eval-constant_velocity_all.json").read_text())
    assert result["paper"]["table"]["episodes"] > 0 if "paper" in result else result
    # run again: everything is finished, nothing is trained
    again = jobs_main(["run", path, "--num-cpus", "2"])
    assert [r["status"] for r in again] == ["skipped", "skipped"]
    jobs_main(["run", path, "--dry-run"])
    assert "a: skip training (finished)" in capsys.readouterr().out
    # a fresh checkout: the records are there, the run directories are not; --skip-recorded leaves such jobs out
    import shutil

    shutil.rmtree(tmp_path / "runs")
    (tmp_path / "records" / "b.json").unlink()
    jobs_main(["run", path, "--dry-run", "--skip-recorded"])
    out = capsys.readouterr().out
    assert f"a: skip (recorded in {tmp_path / 'records' / 'a.json'})" in out
    assert "b: train: python -m agents.train" in out
    (tmp_path / "records" / "b.json").write_text("{}")
    assert [r["status"] for r in jobs_main(["run", path, "--skip-recorded"])] == ["recorded", "recorded"]
    assert not (tmp_path / "runs").exists()  # nothing was trained


def test_a_failing_job_is_reported_and_the_others_finish(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = _job_file(tmp_path, [
        {"name": "good", "args": ["--total-timesteps", "64"]},
        {"name": "bad", "args": ["--total-timesteps", "64", "--n-heads", "3"]},
    ])
    with pytest.raises(SystemExit, match=r"1 of 2 jobs failed: bad \(RuntimeError: python -m agents.train .*"
                                         r"embed_dim must be divisible by n_heads"):
        jobs_main(["run", path, "--num-cpus", "2"])
    assert (tmp_path / "records" / "good.json").is_file()


def test_job_file_mistakes_are_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    for content, message in [
        ("[]", "expected .*jobs"),
        ('{"jobs": [{"name": "x", "recipe": "headlin"}]}', "recipe 'headlin': no such recipe.*did you mean 'headline'"),
        ('{"jobs": [{"name": "x", "sed": 1}]}', "job 0: unknown key 'sed' .*did you mean 'seed'"),
        ('{"jobs": [{"seed": 1}]}', "job 0: give its run_dir"),
        ('{"jobs": [{"name": "x"}, {"name": "x"}]}', "job 1: a second job named 'x'"),
        ('{"jobs": [{"name": "x", "evaluate": {"split": "test", "offsets": [5]}}]}', "unknown key 'offsets'"),
    ]:
        bad.write_text(content)
        with pytest.raises(UserError, match=message):
            load_jobs(bad)
    with pytest.raises(UserError, match="does not exist"):
        load_jobs(tmp_path / "none.json")


def test_the_driving_study_writes_its_runs_as_a_job_file(tmp_path, monkeypatch):
    from studies.driving import recipes

    monkeypatch.chdir(tmp_path)
    spec = recipes.job_file("headline-1.5m", "pcg_cached:0 none:2", steps=300_000, env_extra='"goal_margin": 0.5',
                            train_flags="--ent-coef 0.01")
    (tmp_path / "jobs.json").write_text(json.dumps(spec))
    jobs = load_jobs(tmp_path / "jobs.json")
    assert [j.name for j in jobs] == ["ppo2rs_pcg_cached_s0", "ppo2rs_none_s2"] and jobs[1].seed == 2
    assert jobs[0].env_config == {"forecaster": "pcg_cached", "goal_margin": 0.5}
    assert jobs[0].args == ["--ent-coef", "0.01", "--total-timesteps", "300000"]
    assert jobs[0].evaluate["start_offsets"] == [5, 10, 15]
    assert jobs[0].records == str(tmp_path / "results/agents/training")
    assert jobs[0].train_argv()[:6] == ["--recipe", "headline-1.5m", "--seed", "0", "--run-dir",
                                        str(tmp_path / "runs" / "ppo2rs_pcg_cached_s0")]
    with pytest.raises(UserError, match="JOBS entry 'pcg': expected forecaster:seed"):
        recipes.job_file("headline-1.5m", "pcg")


def test_local_instance_runs_jobs_at_the_drivers_priority_with_one_thread():
    import os

    import ray

    @ray.remote
    def probe():
        return os.nice(0), os.environ.get("OMP_NUM_THREADS")

    assert ray.get(probe.remote()) == (os.nice(0), "1")  # not Ray's default worker niceness of 15
