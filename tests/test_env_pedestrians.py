"""Pedestrian models (config["pedestrians"]): constructed scenes with known geometry, and the HBS checks."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import AgentClass
from predictor.data.synthetic import SceneBuilder
from sharedspace_env.config import ConfigError, UnknownConfigKey
from sharedspace_env.env import HUMAN_REPLAY_CONFIG, PAPER_CONFIG, SharedSpaceEnv

MODELS = ("yield", "social_force")


def crossing_scene():
    """The recorded car drives along +x at 1 m/s (x = frame / 2); a pedestrian walks up the line x = 11.5
    at 1 m/s and crosses the car's line at frame 14, far ahead of the recorded car (at x = 7 then) but
    just when an ego that took over at frame 5 (x = 2.5) at 2 m/s gets there."""
    b = SceneBuilder(61)
    b.add((0.0, 0.0), (1.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -8.0), (0.0, 0.0))
    b.add((60.0, 8.0), (0.0, 0.0))
    b.add((11.5, -7.0), (0.0, 1.0))
    return b.build()


def stopped_car_scene(last: int | None = None):
    """The ego stops at x = 5 (the recorded car drives on along +x); a pedestrian walks up the line
    x = 5.3, straight through the stopped car at frame 10."""
    b = SceneBuilder(41)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -8.0), (0.0, 0.0))
    b.add((60.0, 8.0), (0.0, 0.0))
    b.add((5.3, -6.0), (0.0, 1.2), last=last)
    return b.build()


def make_env(rec, rules: dict, **config) -> SharedSpaceEnv:
    base = {"recording": rec, "scenario_protocol": "all", "split": "all", "forecaster": "none"}
    return SharedSpaceEnv(config={**rules, **base, **config})


def walker(env) -> int:
    """The window column of the crossing pedestrian (recording id 4)."""
    return env.replay.agent_ids.tolist().index(4)


def drive(env, action, steps: int = 100):
    """Run an episode with a constant action; returns the infos and the walker's actual and recorded
    positions at every decision state."""
    obs, info = env.reset(seed=0, options={"scenario_id": 0})
    col = walker(env)
    infos = [info]
    actual, recorded = [env.crowd_positions[env.data_row, col]], [env.replay.positions[env.data_row, col]]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        infos.append(info)
        actual.append(env.crowd_positions[env.data_row, col].copy())
        recorded.append(env.replay.positions[env.data_row, col])
        if terminated or truncated:
            break
    return infos, np.array(actual), np.array(recorded)


def crossing_env(model: str, **config) -> SharedSpaceEnv:
    return make_env(crossing_scene(), PAPER_CONFIG, pedestrians=model, **config)


def driving_crossing(model: str):
    """The paper's unicycle through the crossing straight on at 2 m/s (the recorded car drove at 1 m/s)."""
    env = crossing_env(model)
    return drive(env, [env.action_type.speed_action(2.0), 0.0])


# ---------------------------------------------------------------------------------------------- configuration
def test_replay_is_the_default_and_names_and_dicts_are_accepted():
    env = SharedSpaceEnv(config={"recording": crossing_scene(), "scenario_protocol": "all", "forecaster": "none"})
    assert env.config["pedestrians"] == "replay" and env.pedestrian_options == {"type": "replay"}
    env.configure({"pedestrians": "yield"})
    assert env.pedestrian_options["type"] == "yield" and env.pedestrian_options["reaction_distance"] > 0
    env.configure({"pedestrians": {"type": "social_force", "strength": 10.0}})
    assert env.pedestrian_options["strength"] == 10.0 and env.pedestrian_options["range"] > 0


@pytest.mark.parametrize("value, match", [
    ("yeild", r"config\['pedestrians'\]: unknown pedestrian model 'yeild' \(did you mean 'yield'\?\)"),
    ({"type": "social_force", "strength": -1.0},
     r"config\['pedestrians'\]\['strength'\] = -1.0: expected a number >= 0"),
    ({"type": "social_force", "range": 0.0}, r"config\['pedestrians'\]\['range'\] = 0.0: expected a number > 0"),
    ({"type": "social_force", "anisotropy": 1.5}, r"\['anisotropy'\] = 1.5: expected a number in \[0, 1\]"),
    ({"type": "yield", "stop_distance": 3.0, "reaction_distance": 2.0},
     r"\['stop_distance'\] = 3.0: expected a number in "
     r"\[0, reaction_distance = 2.0\)"),
    ({"type": "yield", "max_speed": "fast"}, r"\['max_speed'\] = 'fast': expected a number > 0"),
    (3, r"config\['pedestrians'\] = 3: expected a type name or a dict"),
])
def test_bad_pedestrian_parameters_are_one_named_error(value, match):
    env = SharedSpaceEnv(config={"recording": crossing_scene(), "scenario_protocol": "all", "forecaster": "none"})
    with pytest.raises(ConfigError, match=match) as err:
        env.configure({"pedestrians": value})
    assert "\n" not in str(err.value)
    with pytest.raises(UnknownConfigKey, match=r"unknown option 'strenght' \(did you mean 'strength'\?\)"):
        env.configure({"pedestrians": {"type": "social_force", "strenght": 1.0}})
    assert env.config["pedestrians"] == "replay"  # a refused update changes nothing


# ---------------------------------------------------------------------------------------------- hand-built scenes
def test_replayed_pedestrian_on_a_collision_course_is_hit():
    infos, actual, recorded = driving_crossing("replay")
    assert infos[-1]["collision"] and np.array_equal(actual, recorded)
    assert infos[-1]["pedestrians"] == {"model": "replay", "mean_deviation": 0.0, "max_deviation": 0.0,
                                        "deviated_share": 0.0, "pedestrians": 3}


def test_yielding_pedestrian_stops_for_the_car_then_catches_up_on_its_path():
    infos, actual, recorded = driving_crossing("yield")
    assert not any(i["collision"] for i in infos) and infos[-1]["is_success"]
    assert np.allclose(actual[:, 0], 11.5)  # never leaves its path
    lag = recorded[:, 1] - actual[:, 1]
    assert (lag >= -1e-12).all() and lag.max() > 1.0  # held back by more than a metre ...
    y = actual[:, 1]
    waiting = np.nonzero(np.diff(y) < 1e-9)[0]
    assert len(waiting) and (y[waiting] < -1.0).all()  # ... standing still short of the car's line
    assert lag[-1] == 0.0 and np.array_equal(actual[-5:], recorded[-5:])  # back on its recorded timing, exactly
    step = np.hypot(*np.diff(actual, axis=0).T) / 0.5
    assert step.max() <= 1.8 + 1e-9  # catching up at most at max_speed (the recording walks at 1 m/s)
    assert infos[-1]["pedestrians"]["max_deviation"] > 1.0 and infos[-1]["pedestrians"]["deviated_share"] == 1 / 3


def test_social_force_pedestrian_sidesteps_the_car_then_returns_to_its_track():
    infos, actual, recorded = driving_crossing("social_force")
    assert not any(i["collision"] for i in infos) and infos[-1]["is_success"]
    off = np.hypot(*(actual - recorded).T)
    assert off.max() > 1.0  # pushed off its track ...
    assert (np.abs(actual[:, 0] - 11.5) > 0.2).any()  # ... sideways too, not only held back
    assert off[-1] < 1e-12  # ... and back on it at the end, exactly
    assert min(i["min_distance"] for i in infos) > 0.0


@pytest.mark.parametrize("model", MODELS)
def test_pedestrian_walking_into_a_stopped_car_keeps_out(model):
    env = make_env(stopped_car_scene(), PAPER_CONFIG, pedestrians=model)
    stop = env.action_type.speed_action(0.0)
    env_replay = make_env(stopped_car_scene(), PAPER_CONFIG)
    assert drive(env_replay, [stop, 0.0])[0][-1]["collision"]  # the replayed pedestrian walks into it
    infos, actual, recorded = drive(env, [stop, 0.0], steps=30)
    assert not any(i["collision"] for i in infos) and min(i["min_distance"] for i in infos) > 0.0
    if model == "social_force":  # it walks around the car and returns to its track
        assert np.hypot(*(actual[-1] - recorded[-1])) < 0.05
    else:  # it keeps its path: it waits in front of the car
        assert np.allclose(actual[:, 0], 5.3) and recorded[-1, 1] - actual[-1, 1] > 5.0


@pytest.mark.parametrize("model", MODELS)
def test_a_track_that_ends_mid_reaction_leaves_without_nan(model):
    # the pedestrian's recording ends at frame 12, while the stopped car holds it back (2-3 m off its recording)
    env = make_env(stopped_car_scene(last=12), PAPER_CONFIG, pedestrians=model, forecaster="constant_velocity")
    stop = env.action_type.speed_action(0.0)
    obs, _ = env.reset(seed=0, options={"scenario_id": 0})
    col = walker(env)
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(np.asarray([stop, 0.0], np.float32))
        assert all(np.isfinite(v).all() for v in obs.values()) and np.isfinite(reward)
        assert np.isfinite(env.crowd_positions).all() and np.isfinite(env.crowd_velocities).all()
        if env.data_row == 12:
            off = env.crowd_positions[12, col] - env.replay.positions[12, col]
            assert col in env._crowd_idx and np.hypot(*off) > 1.0
        if env.data_row > 12:
            assert col not in env._crowd_idx  # it left when the recording says
    assert not info["collision"]


@pytest.mark.parametrize("model", MODELS)
def test_reactive_episodes_are_deterministic_given_the_seed(model, hbs):
    def run():
        env = SharedSpaceEnv(config={**PAPER_CONFIG, "split": "validation", "forecaster": "constant_velocity",
                                     "pedestrians": model, "random_start_frames": 5})
        env.action_space.seed(3)
        out = []
        obs, info = env.reset(seed=11)
        for _ in range(25):
            obs, r, terminated, truncated, info = env.step(env.action_space.sample())
            out.append((obs, r, info))
            if terminated or truncated:
                obs, info = env.reset()
        return out

    a, b = run(), run()
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        assert ra == rb and all(np.array_equal(oa[k], ob[k]) for k in oa)
        assert ia["pedestrians"] == ib["pedestrians"]


@pytest.mark.parametrize("model", MODELS)
def test_tick_by_tick_rendering_gives_the_same_crowd_as_the_fast_path(model):
    fast = crossing_env(model)
    ticks = crossing_env(model, sync_road_objects=True)
    for env in (fast, ticks):
        env.reset(seed=0, options={"scenario_id": 0})
        for _ in range(15):
            env.step(np.asarray([env.action_type.speed_action(2.0), 0.0], np.float32))
    assert np.array_equal(fast.crowd_positions, ticks.crowd_positions)
    assert np.array_equal(fast._crowd_pos, ticks._crowd_pos)


# ---------------------------------------------------------------------------------------------- forecasts
class CountingPredictor:
    """PCG's interface, constant velocity; counts its calls and remembers the last input positions."""

    obs_len, pred_len = 6, 6

    def __init__(self) -> None:
        self.calls = 0

    def predict(self, positions, present, classes, targets):
        self.calls += 1
        self.last = positions.copy()
        v = positions[:, -1] - positions[:, -2]
        mean = positions[:, -1][:, :, None, :] + v[:, :, None, :] * np.arange(1, 7)[None, None, :, None]
        return mean, np.zeros(mean.shape[:3] + (2, 2))


def test_pcg_cached_recomputes_the_rows_where_the_crowd_left_its_recording():
    predictor = CountingPredictor()
    fc = {"type": "pcg_cached", "predictor": predictor}
    replay = make_env(crossing_scene(), HUMAN_REPLAY_CONFIG, forecaster=fc, pedestrians={"type": "yield"})
    # with the recorded car nobody deviates: every row comes from the memo after the first episode
    drive(replay, [0.0, 0.0])
    first = predictor.calls
    drive(replay, [0.0, 0.0])
    assert first > 0 and predictor.calls == first
    # a stopped car holds a walker back: those rows are forecast afresh from where it actually is
    stopped = make_env(stopped_car_scene(), PAPER_CONFIG, forecaster=fc, pedestrians="yield")
    stop = stopped.action_type.speed_action(0.0)
    stopped.reset(seed=0, options={"scenario_id": 0})
    col = walker(stopped)
    for _ in range(12):
        before = predictor.calls
        stopped.step(np.asarray([stop, 0.0], np.float32))
        r = stopped.data_row
        if stopped.crowd.deviated(slice(r - 5, r + 1)):
            assert predictor.calls == before + 1  # not memoised: it depends on the ego
            k = int(np.nonzero(stopped.replay.present[r])[0].tolist().index(col))
            np.testing.assert_array_equal(predictor.last[0, :, k], stopped.crowd_positions[r - 5 : r + 1, col])
    assert stopped.crowd.deviated(slice(0, stopped.data_row + 1))


# ---------------------------------------------------------------------------------------------- HBS
@pytest.mark.parametrize("model", MODELS)
def test_the_recorded_car_moves_no_pedestrian_and_the_human_table_is_unchanged(model, hbs):
    from sharedspace_env.human import evaluate_human_driver

    replay, _ = evaluate_human_driver("test")
    table, records = evaluate_human_driver("test", extra_config={"pedestrians": model})
    assert max(r.max_deviation for r in records) == 0.0 and all(r.mean_deviation == 0.0 for r in records)
    for key in ("success", "nav_time", "path_length", "intrusion_ratio", "intrusion_min_distance", "intrusion_speed"):
        assert table[key] == replay[key], key
    assert round(table["intrusion_ratio"][0], 2) == 2.54 and round(table["intrusion_min_distance"][0], 2) == 0.62


@pytest.fixture(scope="module")
def stopped_env(hbs):
    import gymnasium as gym

    env = gym.make("SharedSpace-v0", config={**PAPER_CONFIG, "forecaster": "none"})
    yield env
    env.close()


@pytest.mark.parametrize("model", MODELS)
def test_a_stopped_car_is_walked_into_in_at_most_2_of_the_58_test_scenarios(model, stopped_env):
    from sharedspace_env.pedestrians import make_pedestrian_model
    from sharedspace_env.scripted import scripted_rollout

    base = stopped_env.unwrapped
    base.reset(seed=0)
    ids = base.scenarios.split_ids("test")
    out = {}
    for name in ("replay", model):
        m = make_pedestrian_model({**base.config, "pedestrians": name}, base.data_dt, num_envs=len(ids))
        out[name] = scripted_rollout(stopped_env, m, ids, "stopped")
    assert out["replay"].collision.sum() == 30 and len(ids) == 58  # the published rules' walk-ins
    assert out[model].collision.sum() <= 2


@pytest.mark.parametrize("model", MODELS)
def test_the_batched_rollout_is_the_single_env(model, stopped_env):
    from sharedspace_env.pedestrians import make_pedestrian_model
    from sharedspace_env.scripted import scripted_rollout

    base = stopped_env.unwrapped
    base.reset(seed=0)
    ids = base.scenarios.split_ids("validation")[:8]
    m = make_pedestrian_model({**base.config, "pedestrians": model}, base.data_dt, num_envs=len(ids))
    batch = scripted_rollout(stopped_env, m, ids, "stopped")
    base.configure({"pedestrians": model})
    try:
        for i, sid in enumerate(ids):
            infos = drive_hbs(base, int(sid))
            last = infos[-1]
            assert last["collision"] == batch.collision[i]
            assert last["pedestrians"]["mean_deviation"] == pytest.approx(batch.mean_deviation[i], abs=1e-12)
            assert last["pedestrians"]["max_deviation"] == pytest.approx(batch.max_deviation[i], abs=1e-12)
    finally:
        base.configure({"pedestrians": "replay"})


def drive_hbs(base, sid: int):
    _, info = base.reset(seed=0, options={"scenario_id": sid})
    infos = [info]
    stop = np.asarray([base.action_type.speed_action(0.0), 0.0], np.float32)
    while True:
        _, _, terminated, truncated, info = base.step(stop)
        infos.append(info)
        if terminated or truncated:
            return infos


def test_the_defaults_are_the_fitted_points():
    import json
    from pathlib import Path

    from sharedspace_env.pedestrians import PEDESTRIAN_MODELS

    root = Path(__file__).resolve().parents[1]
    for model in MODELS:
        fit = json.loads((root / f"results/pedestrians/fit_{model}_train.json").read_text())
        defaults = PEDESTRIAN_MODELS[model].SCHEMA.defaults()
        assert fit["chosen"] is not None
        assert {k: defaults[k] for k in fit["chosen"]["options"]} == fit["chosen"]["options"], model


def test_evaluate_runs_under_a_pedestrian_model_and_the_tables_read_it(hbs, tmp_path, capsys):
    import json

    from agents.evaluate import main
    from studies.driving.pedestrian_tables import main as tables

    for model in ("replay", "yield"):
        main(["--policy", "stopped", "--split", "validation", "--scenarios", "0", "--pedestrians", model,
              "--forecaster", "constant_velocity", "--out-dir", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    assert "pedestrians    yield (reaction_distance" in out
    assert "| stopped_peds-yield, forecaster constant_velocity" in out
    payload = json.loads((tmp_path / "stopped_peds-yield_validation.json").read_text())
    assert payload["protocol"]["pedestrians"] == "yield" and payload["protocol"]["env_config"]["pedestrians"] == "yield"
    table = payload["table"]
    assert table["pedestrian_deviation"]["max"] > 1.0 and table["collisions_unavoidable"] == 0
    assert table["forecast_scores"]["forecasts"] > 0 and table["forecast_scores"]["nll"] is None
    assert "| stopped_peds-yield | yield |" in (tmp_path / "stopped_peds-yield_validation.md").read_text()
    replay = json.loads((tmp_path / "stopped_validation.json").read_text())["table"]
    assert replay["pedestrian_deviation"] == {"mean": 0.0, "max": 0.0, "deviated_share": 0.0}
    text = tables(["--results", str(tmp_path), "--protocol", "validation"])
    rows = [line.split(" | ") for line in text.splitlines() if line.startswith("| stopped |")]
    summary, *full = rows  # the README's summary row (one column per model), then one row per model
    assert summary[1].startswith("success 0.00, collision 1.00: 1") and summary[3].rstrip(" |") == "-"
    assert [r[1] for r in full] == ["replay", "yield"]
    with pytest.raises(SystemExit, match="--pedestrians: not valid JSON"):
        main(["--policy", "stopped", "--pedestrians", "{bad", "--out-dir", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"unknown pedestrian model 'yeild' \(did you mean 'yield'\?\)"):
        main(["--policy", "stopped", "--pedestrians", "yeild", "--out-dir", str(tmp_path)])


def test_the_environment_page_carries_the_fit_table():
    from pathlib import Path

    from studies.driving.fit_pedestrians import summary_table

    text = (Path(__file__).resolve().parents[1] / "docs/environment.md").read_text()
    assert summary_table() in text, "docs/environment.md: paste python -m studies.driving.fit_pedestrians --summary"


def test_the_cross_table_pools_the_seeds_of_each_trained_among_tested_among_pair(tmp_path):
    import json

    from sharedspace_env.metrics import clopper_pearson
    from studies.driving.pedestrian_tables import cross_table

    def write(name, successes, collisions, avoidable, episodes=58):
        table = {"episodes": episodes, "success": {"rate": successes / episodes, "count": successes},
                 "collision": {"rate": collisions / episodes, "count": collisions}, "collisions_avoidable": avoidable}
        (tmp_path / f"{name}_test.json").write_text(json.dumps({"table": table, "protocol": {}}))

    write("ppo1500k_rp_pcg_cached_s0_eval-pcg", 56, 1, 1)
    write("ppo1500k_rp_pcg_cached_s1_eval-pcg", 54, 3, 2)
    write("ppo1500k_sf_pcg_cached_s0_eval-pcg_peds-yield", 58, 0, 0)
    write("ppo1500k_sf_pcg_cached_s0_eval-pcg_peds-social_force_test_offsets", 1, 0, 0)  # another protocol
    lines, files = cross_table(tmp_path, "test")
    header = "| trained among \\ tested among, HBS test (58 episodes per seed) |"
    assert lines[0] == header + " replay | yield | social_force |"
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ")[1:] for line in lines[2:]}
    lo, hi = clopper_pearson(110, 116)
    assert rows["replay"][0] == (f"success 0.95 ± 0.02, collision 0.03 ± 0.02 (2 seeds); pooled 0.948 [{lo:.3f}, "
                                 f"{hi:.3f}], 4 collisions (3 avoidable)")
    assert rows["replay"][1] == "-" and rows["yield"] == ["-", "-", "- |"]
    assert rows["social_force"][1].startswith("success 1.00 ± 0.00, collision 0.00 ± 0.00 (1 seed); pooled 1.000")
    assert len(files) == 3
    assert cross_table(tmp_path, "validation") == ([], [])
    write("ppo1500k_yl_pcg_cached_s0_eval-pcg_cached_peds-yield", 57, 1, 0)  # the training forecaster's
    lines, files = cross_table(tmp_path, "test", "pcg_cached")
    assert lines[0].startswith(header[:-2] + ", tested with pcg_cached |")
    assert [line.split(" | ")[2] for line in lines[2:]][1].endswith("1 collisions (0 avoidable)") and len(files) == 1


def test_the_headline_runs_table_pools_their_seeds_under_each_model(tmp_path):
    import json

    from studies.driving.pedestrian_tables import headline_table, policy_tables

    for seed, wins in ((0, 57), (1, 55)):
        table = {"episodes": 58, "success": {"rate": wins / 58, "count": wins},
                 "collision": {"rate": (58 - wins) / 58, "count": 58 - wins}, "collisions_avoidable": 58 - wins}
        (tmp_path / f"ppo10m_pcg_cached_s{seed}_eval-pcg_peds-yield_test.json").write_text(
            json.dumps({"table": table, "protocol": {}}))
    lines, files = headline_table(tmp_path, "test")
    assert lines[0].startswith("| `headline` recipe, 10 M steps, HBS test (58 episodes per seed) | replay |")
    cells = lines[2].split(" | ")
    assert cells[0] == "| trained among replay" and cells[1] == "-" and cells[3] == "- |"
    assert cells[2].startswith("success 0.97 ± 0.02, collision 0.03 ± 0.02 (2 seeds); pooled 0.966") and len(files) == 2
    assert policy_tables(tmp_path, "test") == ([], [])  # not a policy row of its own
