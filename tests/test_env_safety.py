"""The forecast safety filter (sharedspace_env.safety) on constructed scenes with known geometry.

Paper rules: unicycle ego, 1 m circle, speed on [-15/3.6, 15/3.6] m/s (action 0 = standing still),
pedestrians 0.3 m discs. The ego car of ``car_scene`` drives along +x; frame 5 is the take-over.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_env_termination import car_scene, make_env, run

from agents import evaluate as ev
from sharedspace_env.env import PAPER_CONFIG
from sharedspace_env.safety import DEFAULT_SAFETY_CONFIG, ForecastSafetyFilter, pedestrian_paths, unicycle_paths

FULL_SPEED = [1.0, 0.0]  # 15 km/h straight on
STAND = [0.0, 0.0]


def paper_env(rec, **config):
    return make_env(rec, **{**PAPER_CONFIG, **config})


def standing_pedestrian_scene():
    # the ego takes over at x = 10 (2 m/s recorded car, frame 5); a pedestrian stands on its line at x = 20
    return car_scene(frames=41, speed=2.0, extra=[(((20.0, 0.0), (0.0, 0.0)), {})]).build()


def oncoming_pedestrian_scene():
    # a pedestrian walks at 1.5 m/s along -x on the ego's line, from x = 25 at frame 0 (x = 17.5 at frame 5)
    return car_scene(frames=41, speed=2.0, extra=[(((25.0, 0.0), (-1.5, 0.0)), {})]).build()


def test_pedestrian_paths_interpolate_the_forecast_linearly():
    now = np.array([[0.0, 0.0]])
    forecast = np.array([[[1.0, 0.0], [1.0, 2.0]]])  # at 0.5 s and 1.0 s
    got = pedestrian_paths(now, forecast, 0.5, np.array([0.0, 0.25, 0.5, 0.75, 1.0, 2.0]))
    np.testing.assert_allclose(got[:, 0], [[0, 0], [0.5, 0], [1, 0], [1, 1], [1, 2], [1, 2]])  # held after the horizon


def test_unicycle_paths_turn_then_drive_straight():
    pos, heading = unicycle_paths(np.array([1.0, 1.0]), 0.0, np.array([2.0, 0.0]), np.array([np.pi / 2, 0.0]),
                                  np.array([0.5, 1.0]))
    np.testing.assert_allclose(pos[0], [[1, 2], [1, 3]], atol=1e-12)
    np.testing.assert_allclose(pos[1], [[1, 1], [1, 1]])
    np.testing.assert_allclose(heading, [np.pi / 2, 0.0])


def test_clear_road_passes_every_action_unchanged():
    rec = car_scene(frames=41).build()
    plain = run(paper_env(rec), FULL_SPEED)
    filtered = run(ForecastSafetyFilter(paper_env(rec)), FULL_SPEED)
    assert [i["safety_filter"]["mode"] for i in filtered[2][1:]] == ["pass"] * (len(filtered[2]) - 1)
    assert [i["distance_travelled"] for i in filtered[2]] == [i["distance_travelled"] for i in plain[2]]
    assert filtered[2][-1]["is_success"]


@pytest.mark.parametrize("forecaster", ["constant_velocity", "none"])
def test_filter_stops_short_of_a_standing_pedestrian(forecaster):
    rec = standing_pedestrian_scene()
    _, _, infos, _ = run(paper_env(rec, forecaster=forecaster), FULL_SPEED)
    assert infos[-1]["collision"]  # the policy alone drives into them
    env = ForecastSafetyFilter(paper_env(rec, forecaster=forecaster), margin=0.3, horizon=1.0)
    terminated, truncated, infos, _ = run(env, FULL_SPEED)
    modes = [i["safety_filter"]["mode"] for i in infos[1:]]
    # it waits in front of them until the recording (and so the pedestrian) ends, then drives on to the goal
    assert terminated and infos[-1]["is_success"]
    assert modes[0] == "pass" and "slow" in modes and "evade" not in modes
    assert sum(i["speed"] == 0.0 for i in infos[1:]) >= 20
    assert min(i["min_distance"] for i in infos) >= 0.3 - 1e-9
    assert env.interventions == sum(m != "pass" for m in modes) and env.decisions == len(modes)


def test_filter_backs_away_from_a_pedestrian_walking_at_the_standing_car():
    rec = oncoming_pedestrian_scene()
    _, _, infos, _ = run(paper_env(rec, forecaster="constant_velocity"), STAND)
    assert infos[-1]["collision"]  # standing still is not safe: they walk into the car
    env = ForecastSafetyFilter(paper_env(rec, forecaster="constant_velocity"))
    _, _, infos, _ = run(env, STAND)
    assert not infos[-1]["collision"]
    assert "evade" in [i["safety_filter"]["mode"] for i in infos[1:]]
    assert min(i["speed"] for i in infos) < 0  # it reversed


def test_filter_rejects_bad_options_and_other_action_types():
    rec = car_scene().build()
    with pytest.raises(KeyError, match="unknown safety filter options"):
        ForecastSafetyFilter(paper_env(rec), margins=1.0)
    for key, bad in (("margin", "0.3"), ("horizon", 0.0), ("slow_factors", [1.5]), ("evade_turns", 0)):
        with pytest.raises(ValueError, match=key):
            ForecastSafetyFilter(paper_env(rec), **{key: bad})
    env = ForecastSafetyFilter(make_env(rec))  # highway-env bicycle ego
    with pytest.raises(ValueError, match="Unicycle"):
        env.reset(seed=0)
    assert set(ForecastSafetyFilter(paper_env(rec)).options) == set(DEFAULT_SAFETY_CONFIG)


def test_evaluation_counts_the_interventions(tmp_path):
    config = {**PAPER_CONFIG, "recording": standing_pedestrian_scene(), "scenario_protocol": "all", "split": "all",
              "forecaster": "constant_velocity"}
    env = ev.make_eval_env("SharedSpace-v0", config, safety_filter={"margin": 0.3})
    assert isinstance(env, ForecastSafetyFilter)
    episodes = ev.run_protocol(env, ev.ConstantActionPolicy(FULL_SPEED), [0], progress=False)
    assert episodes[0].outcome == "success" and episodes[0].interventions > 20
    table = ev.benchmark_table(episodes)
    assert table["safety_interventions"] == {"count": episodes[0].interventions, "decisions": episodes[0].steps}
    for bad, message in (("[1, 2]", "expected a JSON object"), ('{"margins": 1}', "unknown safety filter options"),
                         ('{"horizon": -1}', "'horizon' must be > 0")):
        with pytest.raises(SystemExit, match=f"--safety-filter: .*{message}"):
            ev.main(["--policy", "constant-speed", "--safety-filter", bad, "--out-dir", str(tmp_path)])


def test_unicycle_speed_maps_are_inverse_and_match_the_action():
    env = paper_env(car_scene().build())
    env.reset(seed=0)
    kind = env.action_type
    x = np.linspace(-1, 1, 9)
    np.testing.assert_allclose(kind.speed_action(kind.commanded_speed(x)), x, atol=1e-12)
    assert kind.commanded_speed(-1.0) == pytest.approx(-15 / 3.6) and kind.commanded_speed(0.0) == pytest.approx(0.0)
    assert [kind.get_action(np.array([v, 0.0]))["speed"] for v in x] == list(kind.commanded_speed(x))
