"""The agents' commands on the real SharedSpace-v0 (HBS data; the ``hbs`` fixture fails if it is missing)."""

import json

import numpy as np

from agents import evaluate as ev
from agents.config import TrainConfig
from agents.train import main as train_main


def test_human_replay_through_agents_evaluate_gives_the_published_table(hbs, tmp_path):
    results = ev.main(["--policy", "human", "--split", "test", "--out-dir", str(tmp_path), "--no-progress"])
    t = results["paper"]["table"]
    assert t["episodes"] == 58 and t["success"]["count"] == 58
    got = [round(t[k][s], 2) for k in ("nav_time", "path_length", "intrusion_ratio", "intrusion_min_distance",
                                         "intrusion_speed") for s in ("mean", "std")]
    assert got == [16.10, 5.57, 45.83, 6.59, 2.54, 3.93, 0.62, 0.29, 2.07, 1.66]
    assert results["paper"]["protocol"]["rules"] == "human-replay"


def test_smoke_training_on_the_real_env_saves_reloads_and_evaluates(hbs, tmp_path):
    run = tmp_path / "run"
    summary = train_main(
        [
            "--run-dir",
            str(run),
            "--total-timesteps",
            "512",
            "--n-envs",
            "2",
            "--n-steps",
            "128",
            "--batch-size",
            "128",
            "--n-epochs",
            "1",
            "--eval-freq",
            "512",
            "--eval-max-scenarios",
            "2",
            "--checkpoint-freq",
            "512",
            "--embed-dim",
            "16",
            "--n-heads",
            "2",
            "--features-dim",
            "32",
            "--net-arch",
            "32",
            "--eval-start-offsets",
            "[null]",
            "--env-config",
            '{"forecaster": "constant_velocity"}',
        ]
    )
    assert summary["num_timesteps"] == 512
    cfg = TrainConfig.load(run / "best" / "config.json")
    assert cfg.rules == "paper" and cfg.env_kwargs_config("train")["action"]["type"] == "Unicycle"
    selection = json.loads((run / "selection.json").read_text())
    assert selection["best"]["split"] == "validation" and selection["best"]["episodes"] == 2

    results = ev.main(
        [
            "--policy",
            str(run / "best"),
            "--split",
            "test",
            "--scenarios",
            "248,249",
            "--out-dir",
            str(tmp_path / "res"),
            "--no-progress",
            "--video",
            "248",
        ]
    )
    episodes = results["paper"]["episodes"]
    assert [e["scenario_id"] for e in episodes] == [248, 249]
    assert results["paper"]["protocol"]["env_config"]["split"] == "test"
    gif = tmp_path / "res" / "videos" / "run_test_248.gif"  # named after the run
    import imageio.v2 as imageio

    frames = np.asarray(imageio.mimread(gif))
    assert frames.shape[0] == episodes[0]["steps"] + 1 and frames.std() > 5  # not blank


def test_bundled_policy_reproduces_its_recorded_test_outcomes(hbs, tmp_path):
    from pathlib import Path

    assert "ppo_paper_cv" in ev.bundled_policies()
    results = ev.main(["--policy", "ppo_paper_cv", "--split", "test", "--out-dir", str(tmp_path), "--no-progress"])
    recorded = json.loads((Path(__file__).resolve().parents[1] / "results/agents/ppo_paper_cv_test.json").read_text())
    got = [(e["scenario_id"], e["outcome"], e["steps"]) for e in results["paper"]["episodes"]]
    assert got == [(e["scenario_id"], e["outcome"], e["steps"]) for e in recorded["episodes"]]
    assert results["paper"]["protocol"]["forecaster"] == "constant_velocity"


def test_bundled_pcg_policy_evaluated_by_default_reproduces_its_readme_row(hbs, tmp_path, capsys):
    # no flags: the policy's own env config, with the online pcg it was trained to stand in for
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    assert "ppo_paper_pcg" in ev.bundled_policies()
    results = ev.main(["--policy", "ppo_paper_pcg", "--out-dir", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    assert "forecaster     pcg (bundled checkpoint pv-cg-env-holdout)" in out
    assert (
        "trained with pcg_cached, tested with pcg" in out and "| ppo_paper_pcg, forecaster pcg (58 episodes) |" in out
    )
    recorded = json.loads((root / "results/agents/ppo_paper_pcg_test.json").read_text())
    got = [(e["scenario_id"], e["outcome"], e["steps"]) for e in results["paper"]["episodes"]]
    assert got == [(e["scenario_id"], e["outcome"], e["steps"]) for e in recorded["episodes"]]
    assert results["paper"]["protocol"]["forecaster"] == "pcg"
    table = results["paper"]["table"]
    readme_row = next(
        line
        for line in (root / "README.md").read_text().splitlines()
        if line.startswith("| ") and "`ppo_paper_pcg` (bundled, the demo's" in line
    )
    cells = [c.strip() for c in readme_row.strip("| ").split(" | ")][1:7]
    assert cells == ev.headline_cells(table)  # success, collision, timeout, nav time, path, intrusion
    assert (tmp_path / "ppo_paper_pcg_test.json").is_file()


def test_a_test_using_the_hbs_fixture_carries_the_hbs_marker(hbs, request):
    # tests/conftest.py marks them at collection, so `-m "not hbs"` runs the rest without the data
    assert request.node.get_closest_marker("hbs") is not None
