"""Evaluation on a fixed tiny policy reproduces a table worked out by hand.

Stand-in test split (see HAND_SCENES), policy: always action (0, 0) = 2 m/s straight ahead,
1 m per 0.5 s step. Ego radius 1 m + pedestrian 0.3 m; intrusion when the surface distance < 1 m.
Metric conventions are sharedspace_env.metrics': the decision states of an e-step episode are the
state at reset and after steps 1 .. e-1 (ego at x = 0 .. e-1); nav time = 0.5 s * (e - 1).
- 14: no one around, goal 10 m ahead: within 2 m after 8 steps -> success, 3.5 s, 8.0 m.
- 15: pedestrian standing 5 m ahead: at x = 3, d = 2 - 1.3 = 0.7 (intrusion), step 4 collides
  -> collision; decision states x = 0..3: intrusion ratio 1/4 = 25 %.
- 16: goal behind, driving away: timeout after 10 steps, no intrusion.
- 17: pedestrian 5 m ahead, 2 m to the side: d = sqrt(5) - 1.3 = 0.936 at x = 4 and 6, 0.7 at x = 5
  -> 3 intrusion states of 8 (37.5 %), success at 8 steps.
Rates: success 2/4, collision 1/4, timeout 1/4; Clopper-Pearson 95 %: 2/4 -> [0.0676, 0.9324],
1/4 -> [0.0063, 0.8059], 0/4 -> [0, 0.6024].
Intrusion ratio per episode [0, 25, 0, 37.5]: mean 15.625, population std
sqrt((15.625^2 * 2 + 9.375^2 + 21.875^2) / 4) = 16.238.
Distances pooled over intrusion states [0.7, 0.936, 0.7, 0.936]: mean 0.818, std 0.118; speed 2 +- 0.
"""

import json
import math

import numpy as np
import pytest
from test_agents_standin_env import ENV_ID, StandInEnv

from agents import evaluate as ev

D = math.sqrt(5) - 1.3


@pytest.fixture
def episodes():
    env = StandInEnv({"split": "test"})
    policy = ev.ConstantActionPolicy([0.0, 0.0])
    return ev.run_protocol(env, policy, ev.split_scenario_ids(env, "test"), progress=False)


def test_episode_records_match_the_hand_worked_scenes(episodes):
    got = [(e.scenario_id, e.outcome, e.steps, e.record.path_length, e.record.intrusion_ratio) for e in episodes]
    assert got == [(14, "success", 8, 8.0, 0.0), (15, "collision", 4, 4.0, 25.0), (16, "timeout", 10, 10.0, 0.0),
                   (17, "success", 8, 8.0, 37.5)]
    np.testing.assert_allclose(episodes[3].record.intrusion_distances, [D, 0.7, D])


def test_run_episode_calls_on_step_after_every_step():
    env = StandInEnv({"split": "test"})
    seen = []
    episode = ev.run_episode(env, ev.ConstantActionPolicy([0.0, 0.0]), 15,
                             on_step=lambda e, info: seen.append((e, info["distance_travelled"], info["collision"])))
    # the collision scene: 1 m per step, contact at step 4
    assert seen == [(env, 1.0, False), (env, 2.0, False), (env, 3.0, False), (env, 4.0, True)] and episode.steps == 4


def test_benchmark_table_matches_the_hand_checked_values(episodes):
    t = ev.benchmark_table(episodes)
    assert (t["episodes"], t["success"]["count"], t["collision"]["count"], t["timeout"]["count"]) == (4, 2, 1, 1)
    assert t["vehicle_collision"]["count"] == 0 and t["out_of_bounds"]["count"] == 0
    np.testing.assert_allclose(t["success"]["ci95"], [0.0676, 0.9324], atol=1e-4)
    np.testing.assert_allclose(t["collision"]["ci95"], [0.0063, 0.8059], atol=1e-4)
    np.testing.assert_allclose(t["vehicle_collision"]["ci95"], [0.0, 0.6024], atol=1e-4)
    assert t["nav_time"] == {"mean": 3.5, "std": 0.0}
    assert t["path_length"] == {"mean": 8.0, "std": 0.0}
    assert t["intrusion_ratio"]["mean"] == pytest.approx(15.625)
    assert t["intrusion_ratio"]["std"] == pytest.approx(16.2380, abs=1e-4)
    assert t["intrusion_min_distance"]["mean"] == pytest.approx((0.7 + D) / 2)
    assert t["intrusion_min_distance"]["std"] == pytest.approx((D - 0.7) / 2)
    assert t["intrusion_speed"] == {"mean": 2.0, "std": 0.0} and t["intrusion_states"] == 4
    # the one collision (scene 15) happens at full speed: not a pedestrian walking into a standing car
    assert (
        t["collision_speed"] == {"mean": 2.0, "std": 0.0} and t["collisions_standing"] == t["collisions_reversing"] == 0
    )


def test_written_files_hold_the_same_table(episodes, tmp_path):
    payload = ev.write_results(tmp_path / "fixed_test", "fixed", {"split": "test"}, episodes)
    on_disk = json.loads((tmp_path / "fixed_test.json").read_text())
    assert on_disk["table"] == json.loads(json.dumps(payload["table"]))
    md = (tmp_path / "fixed_test.md").read_text()
    assert (
        "| fixed | 4 | 0.50 [0.07, 0.93] | 0.25 [0.01, 0.81] | 0.00 [0.00, 0.60] | 0.00 [0.00, 0.60] | "
        "0.25 [0.01, 0.81] | 3.50 ± 0.00 | 8.00 ± 0.00 | 15.62 ± 16.24 | 0.82 ± 0.12 | 2.00 ± 0.00 |" in md
    )
    assert "Pedestrian collisions: 0 of 1 with the ego below 0.5 m/s" in md
    rows = (tmp_path / "fixed_test.csv").read_text().splitlines()
    assert rows[2].endswith(",2.000")  # final speed of the collision episode
    assert rows[0].startswith("scenario_id,") and len(rows) == 5 and rows[2].startswith("15,,collision,4,")


def test_result_names_with_dots_keep_their_whole_name(episodes, tmp_path):
    ev.write_results(tmp_path / "margin0.3_test", "margin0.3", {"split": "test"}, episodes)
    ev.write_results(tmp_path / "margin0.3_test_offsets", "margin0.3", {"split": "test"}, episodes[:2])
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f"margin0.3_test{s}.{e}" for s in ("", "_offsets") for e in ("csv", "json", "md")
    ]
    assert json.loads((tmp_path / "margin0.3_test_offsets.json").read_text())["table"]["episodes"] == 2


def test_a_table_with_no_success_has_empty_cells_not_nan(tmp_path):
    env = StandInEnv({"split": "test"})
    eps = ev.run_protocol(env, ev.ConstantActionPolicy([0.0, 0.0]), [16], progress=False)
    table = ev.benchmark_table(eps)
    assert table["nav_time"] == {"mean": None, "std": None}
    assert "NaN" not in json.dumps(ev.write_results(tmp_path / "t", "t", {}, eps))


def test_larger_protocol_runs_every_scenario_from_every_start_offset(tmp_path):
    from test_agents_standin_env import ENV_ID

    results = ev.main(
        [
            "--policy",
            "constant-speed",
            "--env-id",
            ENV_ID,
            "--rules",
            "highway",
            "--split",
            "test",
            "--start-offsets",
            "5,7",
            "--out-dir",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert results["paper"]["table"]["episodes"] == 4
    larger = results["offsets"]
    assert larger["protocol"]["start_offsets"] == [5, 7] and larger["table"]["episodes"] == 8
    got = [(e["scenario_id"], e["start_offset"], e["steps"]) for e in larger["episodes"]][:2]
    assert got == [(14, 5, 8), (14, 7, 6)]  # starting 2 m further along, the goal is 2 steps nearer
    assert (tmp_path / "constant-speed_test_offsets.md").exists()


def test_stopped_policy_stands_still_from_the_first_decision(tmp_path):
    results = ev.main(
        [
            "--policy",
            "stopped",
            "--env-id",
            ENV_ID,
            "--rules",
            "highway",
            "--split",
            "test",
            "--out-dir",
            str(tmp_path),
            "--no-progress",
        ]
    )
    eps = results["paper"]["episodes"]
    assert results["paper"]["policy"] == "stopped" and len(eps) == 4
    assert all(e["path_length_m"] == 0.0 and e["outcome"] in ("collision", "timeout") for e in eps)


def test_summary_puts_measured_rows_beside_the_published_table(episodes, tmp_path):
    ev.write_results(
        tmp_path / "fixed_test",
        "fixed",
        {"split": "test", "rules": "highway", "env_config": {"forecaster": "none"}},
        episodes,
    )
    text = ev.main(["--summarize", str(tmp_path / "fixed_test.json"), "--out", str(tmp_path / "summary.md")])["summary"]
    assert "| published (T-IV 2024) | Human driver (replay) | 58 | 1.00 | 0.00 | 0.00 | - | 16.10 ± 5.57 |" in text
    assert "fixed (highway, forecaster none, split test) | 4 | 0.50 [0.07, 0.93] | 0.25 [0.01, 0.81] |" in text
    assert (tmp_path / "summary.md").read_text() == text
    with pytest.raises(SystemExit, match="not a result file"):
        ev.main(["--summarize", str(tmp_path / "summary.md")])


def test_seeds_summary_gives_mean_std_min_max_over_seed_files(episodes, tmp_path):
    a = ev.write_results(tmp_path / "s0", "s0", {"split": "test", "start_offsets": None}, episodes)
    b = ev.write_results(tmp_path / "s1", "s1", {"split": "test", "start_offsets": None}, episodes[:2] + episodes[:2])
    out = ev.main(
        ["--seeds", f"ppo={tmp_path / 's0.json'},{tmp_path / 's1.json'}", "--out", str(tmp_path / "seeds.md")]
    )
    e = out["seeds"]["ppo"]
    rates = [a["table"]["success"]["rate"], b["table"]["success"]["rate"]]
    assert e["seeds"] == 2 and e["success"]["values"] == rates
    assert e["success"]["mean"] == pytest.approx(sum(rates) / 2)
    assert e["success"]["std"] == pytest.approx(abs(rates[0] - rates[1]) / 2)
    assert (tmp_path / "seeds.md").read_text() == out["markdown"] and (tmp_path / "seeds.json").exists()
    assert "| ppo | 2 | 4 |" in out["markdown"]
    # pooled: counts summed over the two files (8 episodes), interval from the pooled count
    from sharedspace_env.metrics import clopper_pearson

    k = a["table"]["success"]["count"] + b["table"]["success"]["count"]
    assert e["pooled"]["episodes"] == 8 and e["pooled"]["success"]["count"] == k
    assert e["pooled"]["success"]["ci95"] == pytest.approx(list(clopper_pearson(k, 8)))
    assert f"| ppo | 8 | {k} ({k / 8:.3f} [" in out["markdown"]
    assert out["markdown"].count("| 0 / 3 | 0 / 3 |") == 1  # 3 pooled collisions, none reversing or standing
    ev.write_results(tmp_path / "odd", "odd", {"split": "validation", "start_offsets": None}, episodes)
    with pytest.raises(SystemExit, match="split"):
        ev.main(["--seeds", f"ppo={tmp_path / 's0.json'},{tmp_path / 'odd.json'}"])
    with pytest.raises(SystemExit):
        ev.main(["--seeds", "no-equals-sign"])


# ---------------------------------------------------------------------------------------------
# An evaluation that cannot silently mismatch: what a trained policy carries, and every refusal
# ---------------------------------------------------------------------------------------------
TINY_TRAIN = [
    "--env-id",
    ENV_ID,
    "--vec-env",
    "dummy",
    "--rules",
    "highway",
    "--env-config",
    '{"n_pedestrians": 8}',
    "--n-envs",
    "1",
    "--n-steps",
    "128",
    "--batch-size",
    "128",
    "--n-epochs",
    "1",
    "--embed-dim",
    "16",
    "--n-heads",
    "2",
    "--features-dim",
    "32",
    "--net-arch",
    "32",
    "--eval-freq",
    "0",
    "--checkpoint-freq",
    "128",
    "--total-timesteps",
    "128",
]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A 128-step agents.train run on the stand-in env (final/ holds the policy)."""
    from agents.train import main as train_main

    run = tmp_path_factory.mktemp("tiny") / "tiny_run"
    train_main(TINY_TRAIN + ["--run-dir", str(run)])
    return run


def _copy_policy(tiny_run, dest, drop=()):
    import shutil

    shutil.copytree(tiny_run / "final", dest)
    for name in drop:
        (dest / name).unlink()
    return dest


def _evaluate(*argv, out=None):
    return ev.main(["--policy", *argv, "--split", "test", "--no-progress", "--out-dir", str(out)])


def test_a_policy_runs_on_the_env_it_was_trained_on_and_says_so(tiny_run, tmp_path, capsys):
    policy = _copy_policy(tiny_run, tmp_path / "mine")
    results = _evaluate(str(policy), out=tmp_path / "res")
    header = capsys.readouterr().out
    assert f"env            {ENV_ID}, rules highway, action Unicycle" in header
    assert "normalization  " in header and "mine/normalization.json" in header and "mine/config.json" in header
    assert results["paper"]["protocol"]["rules"] == "highway" and results["paper"]["protocol"]["policy"] == str(policy)
    assert results["paper"]["protocol"]["normalization"].endswith("mine/normalization.json")


def test_a_policy_that_does_not_say_its_env_is_refused_naming_the_flags(tiny_run, tmp_path):
    policy = _copy_policy(tiny_run, tmp_path / "noconfig", drop=["config.json"])
    with pytest.raises(
        SystemExit, match=r"does not say which env it was trained on .*--rules paper\|highway \[--env-config"
    ):
        _evaluate(str(policy), out=tmp_path / "res")
    # told which env, it runs
    results = _evaluate(str(policy), "--env-id", ENV_ID, "--rules", "highway", out=tmp_path / "res")
    assert results["paper"]["table"]["episodes"] == 4


def test_a_policy_without_its_normalisation_is_refused_unless_told(tiny_run, tmp_path, capsys):
    policy = _copy_policy(tiny_run, tmp_path / "nostats", drop=["normalization.json"])
    with pytest.raises(SystemExit, match=r"no observation statistics at .*normalization.json.*--no-normalization"):
        _evaluate(str(policy), out=tmp_path / "res")
    results = _evaluate(str(policy), "--no-normalization", out=tmp_path / "res")
    assert "normalization  none (raw observations)" in capsys.readouterr().out
    assert results["paper"]["protocol"]["normalization"] is None
    # --normalization FILE points at statistics elsewhere
    results = _evaluate(
        str(policy), "--normalization", str(tiny_run / "final" / "normalization.json"), out=tmp_path / "r2"
    )
    assert results["paper"]["protocol"]["normalization"].endswith("final/normalization.json")


def _sb3_save(tiny_run, tmp_path, env_file=True, stats=True):
    """The tiny policy saved as an SB3 user saves it: ppo.zip, ppo_vecnormalize.pkl, ppo_env.json."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv
    from test_agents_standin_env import StandInEnv

    from agents.normalize import MaskedVecNormalize
    from agents.policy import save_policy_env

    model = PPO.load(tiny_run / "final" / "model.zip", device="cpu")
    model.save(tmp_path / "ppo")
    if stats:
        venv = MaskedVecNormalize(DummyVecEnv([StandInEnv]))
        venv.load_stats_dict(json.loads((tiny_run / "final" / "normalization.json").read_text()))
        venv.save(str(tmp_path / "ppo_vecnormalize.pkl"))
    if env_file:
        save_policy_env(tmp_path / "ppo.zip", ENV_ID, "highway", {"n_pedestrians": 8})
    return tmp_path / "ppo.zip"


def test_an_sb3_zip_with_its_vecnormalize_pickle_acts_like_the_run_it_came_from(tiny_run, tmp_path, capsys):
    zipped = _sb3_save(tiny_run, tmp_path)
    results = _evaluate(str(zipped), out=tmp_path / "res")
    assert "ppo_vecnormalize.pkl" in capsys.readouterr().out and (tmp_path / "res" / "ppo_test.json").is_file()
    same = _evaluate(str(tiny_run / "final"), out=tmp_path / "res")
    assert results["paper"]["episodes"] == same["paper"]["episodes"]
    assert (
        _evaluate(str(tmp_path / "ppo"), "--name", "nosuffix", out=tmp_path / "res")["paper"]["episodes"]
        == same["paper"]["episodes"]
    )  # SB3's "ppo" for "ppo.zip"


def test_an_sb3_zip_without_env_file_or_statistics_is_refused(tiny_run, tmp_path):
    bare = tmp_path / "bare"
    bare.mkdir()
    zipped = _sb3_save(tiny_run, bare, env_file=False, stats=False)
    with pytest.raises(
        SystemExit, match=r"no observation statistics at .*ppo_vecnormalize.pkl \(VecNormalize.save\)"
    ):
        _evaluate(str(zipped), out=tmp_path / "res")
    with pytest.raises(SystemExit, match="does not say which env it was trained on"):
        _evaluate(str(zipped), "--no-normalization", out=tmp_path / "res")


def test_a_policy_trained_on_other_observations_is_refused(tiny_run, tmp_path):
    policy = _copy_policy(tiny_run, tmp_path / "p")
    with pytest.raises(SystemExit, match=r"trained on observations of shapes .*differs in \{'pedestrians'"):
        _evaluate(str(policy), "--env-config", '{"n_pedestrians": 4}', out=tmp_path / "res")


def test_result_files_are_named_after_the_policy_and_never_overwrite_another_policys(tiny_run, tmp_path):
    out = tmp_path / "res"
    _copy_policy(tiny_run, tmp_path / "a" / "best")
    b = _copy_policy(tiny_run, tmp_path / "b" / "best")
    _evaluate(str(tmp_path / "a"), out=out)  # a run directory: its best/, named after the run
    _evaluate(str(b), out=out)
    assert sorted(p.name for p in out.glob("*.json")) == ["a_test.json", "b_test.json"]
    before = (out / "a_test.json").read_text()
    with pytest.raises(
        SystemExit, match=r"a_test.json holds the results of policy .*a'; not overwriting them .*--name"
    ):
        _evaluate(str(b), "--name", "a", out=out)
    assert (out / "a_test.json").read_text() == before
    _evaluate(str(tmp_path / "a"), out=out)  # the same policy again: its own files are refreshed
    from agents.policy import policy_name

    assert policy_name("x", tiny_run / "final" / "model.zip") == "tiny_run_final"


def test_the_default_output_is_outside_the_committed_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ev.main(["--policy", "constant-speed", "--env-id", ENV_ID, "--rules", "highway", "--no-progress"])
    assert (tmp_path / "outputs" / "agents" / "constant-speed_test.json").is_file() and not (
        tmp_path / "results"
    ).exists()


def test_evaluation_setup_tests_pcg_cached_policies_with_online_pcg_and_merges_overrides():
    from agents.policy import PolicyEnv, TrainedPolicy

    trained = {"forecaster": "pcg_cached", "observation": {"closest_approach": True}, "random_start_frames": 15}
    policy = TrainedPolicy(
        None, trained_on=PolicyEnv("sharedspace_env:SharedSpace-v0", "paper", trained, "config.json")
    )
    setup = ev.evaluation_setup(policy, "test")
    assert setup.forecaster == "pcg" and setup.trained_forecaster == "pcg_cached"
    assert setup.env_config["action"]["type"] == "Unicycle" and setup.env_config["random_start_frames"] == 0
    assert setup.notes == ["trained with pcg_cached, tested with pcg (the model it stands in for)"]
    # an option dict merges onto the training one; --forecaster replaces the forecaster
    setup = ev.evaluation_setup(policy, "test", env_config={"observation": {"goal_arc": True}}, forecaster="none")
    assert setup.env_config["observation"] == {"closest_approach": True, "goal_arc": True}
    assert setup.forecaster == "none" and "forecaster none, the policy was trained with pcg_cached" in setup.notes
    # the {"type": ...} form keeps its options when pcg_cached becomes pcg
    policy.trained_on.env_config = {"forecaster": {"type": "pcg_cached", "context_range": 20.0}}
    assert ev.evaluation_setup(policy, "test").env_config["forecaster"] == {"type": "pcg", "context_range": 20.0}
    with pytest.raises(ev.UserError, match=r"--forecaster 'pgc': expected one of .*\(did you mean 'pcg'\?\)"):
        ev.evaluation_setup(policy, "test", forecaster="pgc")


@pytest.mark.dut
def test_evaluate_on_dut_writes_files_of_its_own(dut, tmp_path):
    """agents.evaluate takes --data dut (--scene): the human drivers of a DUT test clip, files named after the data."""
    import json

    from agents.evaluate import main
    from predictor.data.dut import DUT_SPLIT

    clip = DUT_SPLIT["test"][1]
    main(["--policy", "human", "--data", "dut", "--scene", clip, "--out-dir", str(tmp_path), "--no-progress"])
    payload = json.loads((tmp_path / f"human_on-dut-{clip}_test.json").read_text())
    assert payload["table"]["episodes"] >= 1 and payload["table"]["success"]["rate"] == 1.0
    with pytest.raises(SystemExit, match="error: .*did you mean 'dut'"):
        main(["--policy", "human", "--data", "dutt", "--out-dir", str(tmp_path), "--no-progress"])


def test_batched_evaluation_gives_the_single_envs_episodes_and_diagnostics(hbs, tmp_path):
    """--batched on HBS among social-force pedestrians: the same episodes, outcomes, realism and forecast scores
    as the single env, for a bundled policy; what it cannot run is refused naming the flag."""
    argv = ["--policy", "ppo_paper_pcg", "--split", "test", "--scenarios", "280,283,298", "--start-offsets", "10",
            "--forecaster", "constant_velocity", "--pedestrians", "social_force", "--no-progress"]
    single = ev.main(argv + ["--out-dir", str(tmp_path / "single")])
    batched = ev.main(argv + ["--out-dir", str(tmp_path / "batched"), "--batched"])
    for part in ("paper", "offsets"):
        a, b = single[part]["table"], batched[part]["table"]
        assert b["episodes"] == a["episodes"] and b["success"] == a["success"] and b["collision"] == a["collision"]
        assert b["nav_time"]["mean"] == pytest.approx(a["nav_time"]["mean"], abs=1e-9)
        assert b["pedestrian_deviation"] == pytest.approx(a["pedestrian_deviation"], abs=1e-5)  # policy-call float bits
        assert b["forecast_scores"]["ade"] == pytest.approx(a["forecast_scores"]["ade"], abs=1e-6)
        assert a["pedestrian_deviation"]["max"] > 0.3  # the pedestrians reacted
        engines = (batched[part]["protocol"]["engine"], single[part]["protocol"]["engine"])
        assert engines == ("batched core", "single env")
    name = "ppo_paper_pcg_eval-constant_velocity_peds-social_force_test_offsets.csv"
    csv = [(tmp_path / d / name).read_text().splitlines() for d in ("single", "batched")]
    assert [r.split(",")[:4] for r in csv[0]] == [r.split(",")[:4] for r in csv[1]]
    with pytest.raises(SystemExit, match="--batched runs trained policies .* stopped is not one"):
        ev.main(["--policy", "stopped", "--batched", "--out-dir", str(tmp_path / "x")])
    with pytest.raises(SystemExit, match="--batched: the safety filter wraps the single env"):
        ev.main(["--policy", "ppo_paper_pcg", "--batched", "--safety-filter", "{}", "--out-dir", str(tmp_path / "x")])
