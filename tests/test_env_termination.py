"""Every way an episode ends, and the reward terms, on constructed scenes with known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import AgentClass
from predictor.data.synthetic import SceneBuilder
from sharedspace_env.env import HUMAN_REPLAY_CONFIG, PAPER_CONFIG, SharedSpaceEnv


def make_env(rec, **config) -> SharedSpaceEnv:
    base = {"recording": rec, "scenario_protocol": "all", "split": "all", "forecaster": "none"}
    return SharedSpaceEnv(config={**base, **config})


def car_scene(frames: int = 21, speed: float = 2.0, extra=()) -> "SceneBuilder":
    """The ego car drives along +x from (0, 0) at ``speed`` m/s for ``frames`` frames; far walkers fix the plaza
    size."""
    b = SceneBuilder(frames)
    b.add((0.0, 0.0), (speed, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -3.0), (0.0, 0.0))
    b.add((30.0, 3.0), (0.0, 0.0))
    for args, kwargs in extra:
        b.add(*args, **kwargs)
    return b


def run(env, action, scenario_id=0, max_steps=1000):
    obs, info = env.reset(seed=0, options={"scenario_id": scenario_id})
    infos = [info]
    rewards = []
    for _ in range(max_steps):
        obs, r, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        infos.append(info)
        rewards.append(r)
        if terminated or truncated:
            return terminated, truncated, infos, rewards
    raise AssertionError("episode did not end")


def test_goal_reached_by_replay():
    env = make_env(car_scene().build(), **HUMAN_REPLAY_CONFIG)
    terminated, truncated, infos, rewards = run(env, [0, 0])
    last = infos[-1]
    assert terminated and not truncated
    assert last["is_success"] and not last["collision"] and not last["timeout"]
    # car at 2 m/s (1 m per frame) from x=0: start frame 5 at x=5, goal x=20, reached within 2 m at x=18: 13 steps
    assert last["step"] == 13
    assert last["distance_to_goal"] == pytest.approx(2.0)
    assert last["distance_travelled"] == pytest.approx(13.0)
    assert rewards[-1] == pytest.approx(10.0 + 1.0)  # goal + the step's progress
    assert infos[0]["scenario_id"] == 0 and last["scenario_id"] == 0


def test_goal_margin_shrinks_the_goal_region_and_rejects_bad_values():
    # replay at 1 m per step: the 2 m goal is reached at x = 18 (13 steps); a 0.5 m margin needs 1.5 m,
    # first met at x = 19 (14 steps)
    env = make_env(car_scene().build(), **HUMAN_REPLAY_CONFIG, goal_margin=0.5)
    terminated, _, infos, _ = run(env, [0, 0])
    assert terminated and infos[-1]["is_success"] and infos[-1]["step"] == 14
    assert infos[-1]["distance_to_goal"] == pytest.approx(1.0)
    for bad in (-0.1, 2.0, True, "1"):
        with pytest.raises(ValueError, match="goal_margin"):
            make_env(car_scene().build(), goal_margin=bad)


def test_pedestrian_collision_terminates():
    # a pedestrian standing on the car's line at x = 10
    rec = car_scene(extra=[(((10.0, 0.0), (0.0, 0.0)), {})]).build()
    env = make_env(rec, **{**HUMAN_REPLAY_CONFIG, "pedestrian_overlap": "collision"})
    terminated, truncated, infos, rewards = run(env, [0, 0])
    last = infos[-1]
    assert terminated and last["collision"] and not last["is_success"]
    assert last["min_distance"] < 0
    assert last["rewards"]["event"] == -20.0
    # circle ego (1 m) + pedestrian (0.3 m): first overlap when the ego centre passes x = 8.7, during step 4
    assert last["step"] == 4
    assert not last["collision_appeared"]  # they stood there all along


def test_collision_with_a_pedestrian_who_appears_on_the_car_is_flagged():
    # the replayed car is at x = 9 at frame 9, when a pedestrian enters the recording right there
    rec = car_scene(extra=[(((9.0, 0.0), (0.0, 0.0)), {"first": 9})]).build()
    env = make_env(rec, **{**HUMAN_REPLAY_CONFIG, "pedestrian_overlap": "collision"})
    terminated, _, infos, _ = run(env, [0, 0])
    assert terminated and infos[-1]["collision"] and infos[-1]["collision_appeared"] and infos[-1]["step"] == 4
    assert not any(i["collision_appeared"] for i in infos[:-1])
    from sharedspace_env.metrics import EpisodeRecord, summarize

    assert summarize([EpisodeRecord.from_infos(infos, 0.5)])["collisions_appeared"] == 1


def test_overlap_is_intrusion_for_human_replay():
    rec = car_scene(extra=[(((10.0, 0.0), (0.0, 0.0)), {})]).build()
    env = make_env(rec, **HUMAN_REPLAY_CONFIG)
    terminated, truncated, infos, _ = run(env, [0, 0])
    assert infos[-1]["is_success"] and not any(i["collision"] for i in infos)
    assert any(i["intrusion"] and i["min_distance"] < 0 for i in infos)


def test_vehicle_collision_terminates_and_can_be_ignored():
    # another car driving head-on along the same line
    oncoming = (((25.0, 0.0), (-1.0, 0.0)), {"cls": AgentClass.VEHICLE})
    rec = car_scene(extra=[oncoming]).build()
    env = make_env(rec, action={"type": "Replay"}, other_vehicles="collide")
    terminated, _, infos, _ = run(env, [0, 0])
    assert terminated and infos[-1]["vehicle_collision"] and not infos[-1]["collision"]
    assert infos[-1]["rewards"]["event"] == -20.0
    env = make_env(rec, action={"type": "Replay"}, other_vehicles="ignore")
    terminated, _, infos, _ = run(env, [0, 0])
    assert infos[-1]["is_success"] and not any(i["vehicle_collision"] for i in infos)


def test_timeout_truncates():
    rec = car_scene().build()
    env = make_env(rec, **PAPER_CONFIG)
    terminated, truncated, infos, _ = run(env, [0.0, 0.0])  # unicycle speed 0: stands still
    last = infos[-1]
    assert truncated and not terminated and last["timeout"]
    assert last["step"] == (21 - 6) + 30  # recorded drive's steps + 15 s
    assert infos[0]["speed"] == pytest.approx(2.0)


def test_leaving_the_plaza_terminates():
    rec = car_scene().build()
    env = make_env(rec, **PAPER_CONFIG)
    terminated, truncated, infos, rewards = run(env, [1.0, 1.0])  # full speed, turning left
    last = infos[-1]
    assert terminated and last["out_of_bounds"] and not last["is_success"]
    assert last["rewards"]["event"] == -20.0
    y = env.vehicle.position[1]
    assert y > 3.0 + 5.0  # past the recorded area (|y| <= 3) plus the 5 m margin


def test_step_after_end_is_an_error():
    env = make_env(car_scene().build(), **HUMAN_REPLAY_CONFIG)
    run(env, [0, 0])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))


def test_intrusion_penalty_value():
    # a pedestrian standing 1.8 m beside the line at x = 10: surface distance 1.8 - 1 - 0.3 = 0.5 m
    rec = car_scene(extra=[(((10.0, 1.8), (0.0, 0.0)), {})]).build()
    env = make_env(rec, **HUMAN_REPLAY_CONFIG)
    _, _, infos, _ = run(env, [0, 0])
    at = [i for i in infos[1:] if abs(env.scenario.track[5 + i["step"], 0] - 10.0) < 1e-9]
    assert len(at) == 1
    assert at[0]["intrusion"] and at[0]["min_distance"] == pytest.approx(0.5)
    assert at[0]["rewards"]["intrusion"] == pytest.approx(20.0 * (0.5 - 1.0))
    assert at[0]["rewards"]["progress"] == 0.0
    # speed-dependent variant multiplies by 1 + v / v_max
    env = make_env(rec, **HUMAN_REPLAY_CONFIG, reward={"speed_dependent_intrusion": True})
    _, _, infos2, _ = run(env, [0, 0])
    same = infos2[at[0]["step"]]
    assert same["rewards"]["intrusion"] == pytest.approx(-10.0 * (1 + 2.0 / (15 / 3.6)))


def test_forecast_collision_penalty():
    # the ego stands still at x = 5; a pedestrian walks towards it along y = 0 at 1 m/s
    # after step 1 it is 3.6 m away: constant-velocity forecasts 3.1, 2.6, 2.1 ... -> first hit at k = 3
    walker = (((5.0 + 3.6 + 0.5 * 6, 0.0), (-1.0, 0.0)), {})
    rec = car_scene(extra=[walker]).build()
    env = make_env(rec, **PAPER_CONFIG, forecaster="constant_velocity")
    env.reset(seed=0, options={"scenario_id": 0})
    _, r, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["rewards"]["forecast_collision"] == pytest.approx(-10.0 * 2.0 ** -(3 - 1))
    env = make_env(rec, **PAPER_CONFIG, forecaster="none")
    env.reset(seed=0, options={"scenario_id": 0})
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["rewards"]["forecast_collision"] == 0.0


def test_reward_sums_terms_and_steering_penalty():
    env = make_env(car_scene().build(), **PAPER_CONFIG)
    env.reset(seed=0, options={"scenario_id": 0})
    _, r, _, _, info = env.step(np.array([0.5, -0.5], dtype=np.float32))
    assert r == pytest.approx(sum(info["rewards"].values()))
    assert info["rewards"]["steering"] == pytest.approx(-0.1 * 0.5)
    assert info["rewards"]["reversing"] == 0.0
    _, r, _, _, info = env.step(np.array([-0.5, 0.0], dtype=np.float32))
    assert info["speed"] < 0 and info["rewards"]["reversing"] == -1.0


def test_off_path_penalty_follows_the_distance_to_the_recorded_track():
    # the recorded track runs along y = 0 for 0 <= x <= 20: the distance to it is |y| while x stays inside
    env = make_env(car_scene().build(), **PAPER_CONFIG, reward={"off_path_weight": 0.5, "off_path_tolerance": 1.0})
    env.reset(seed=0, options={"scenario_id": 0})
    terms = []
    for _ in range(6):
        _, r, terminated, _, info = env.step(np.array([0.6, 1.0], dtype=np.float32))  # 2.5 m/s, turning left
        x, y = env.vehicle.position
        assert 0.0 <= x <= 20.0 and not terminated
        assert info["rewards"]["off_path"] == pytest.approx(-0.5 * max(0.0, abs(y) - 1.0))
        assert r == pytest.approx(sum(info["rewards"].values()))
        terms.append(info["rewards"]["off_path"])
    assert terms[:3] == [0.0] * 3 and min(terms) < -0.5  # inside the tolerance, then 2.5 m off
    default = make_env(car_scene().build(), **PAPER_CONFIG)  # off by default
    default.reset(seed=0, options={"scenario_id": 0})
    for _ in range(6):
        _, _, _, _, info = default.step(np.array([0.0, 1.0], dtype=np.float32))
    assert info["rewards"]["off_path"] == 0.0
    for bad in ({"off_path_weight": -1.0}, {"off_path_tolerance": float("nan")}, {"off_path_weight": "0.5"}):
        key = next(iter(bad))
        with pytest.raises(ValueError, match=f"config\\['reward'\\]\\['{key}'\\] = .*: expected a number >= 0"):
            make_env(car_scene().build(), **PAPER_CONFIG, reward=bad)


@pytest.mark.parametrize("options, lowest", [({}, -15 / 3.6), ({"max_reverse_speed": 1.0}, -1.0),
                                             ({"allow_reverse": False}, 0.0),
                                             ({"allow_reverse": False, "max_reverse_speed": 1.0}, 0.0)])
def test_unicycle_reverse_speed_limit(options, lowest):
    env = make_env(car_scene().build(), **{**PAPER_CONFIG, "action": {"type": "Unicycle", **options}})
    env.reset(seed=0, options={"scenario_id": 0})
    assert env.action_type.speed_range == pytest.approx((lowest, 15 / 3.6))
    _, _, _, _, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
    assert info["speed"] == pytest.approx(lowest)
    assert info["rewards"]["reversing"] == (-1.0 if lowest < 0 else 0.0)
    _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert info["speed"] == pytest.approx(15 / 3.6)


@pytest.mark.parametrize("options", [{}, {"max_reverse_speed": 1.0}, {"allow_reverse": False}])
def test_constant_speed_baseline_holds_the_start_speed_under_any_reverse_limit(options):
    from agents.evaluate import ConstantSpeedPolicy

    env = make_env(car_scene().build(),
                   **{**PAPER_CONFIG, "action": {"type": "Unicycle", **options}, "forecaster": "none"})
    obs, info = env.reset(seed=0, options={"scenario_id": 0})
    policy = ConstantSpeedPolicy()
    policy.reset(env, obs, info)
    _, _, _, _, info = env.step(policy.act(obs))
    assert info["speed"] == pytest.approx(2.0, abs=1e-5)


@pytest.mark.parametrize("steering", [None, (-0.3, 0.3)])
def test_constant_speed_baseline_steers_on_the_bicycles_steering_range(steering):
    from agents.evaluate import ConstantSpeedPolicy

    config = ({"forecaster": "none"} if steering is None
              else {"forecaster": "none", "action": {"steering_range": steering}})
    env = make_env(car_scene().build(), **config)
    obs, info = env.reset(seed=0, options={"scenario_id": 0})
    policy = ConstantSpeedPolicy()
    policy.reset(env, obs, info)
    assert policy.speed_action == 0.0  # zero acceleration holds the speed
    assert policy.turn_scale == pytest.approx(np.pi / 4 if steering is None else 0.3)
    obs = {**obs, "ego": obs["ego"].copy()}
    obs["ego"][3:5] = [1.0, 0.1]  # goal 0.0997 rad to the left
    assert policy.act(obs)[1] == pytest.approx(np.arctan2(0.1, 1.0) / policy.turn_scale, rel=1e-5)


@pytest.mark.parametrize("bad", [-0.5, 5.0, True, "1"])
def test_unicycle_bad_reverse_speed_is_named(bad):
    expected = r"config\['action'\]\['max_reverse_speed'\] = .*: expected None .*(>= 0|\[0, max_speed = 4\.1)"
    with pytest.raises(ValueError, match=expected):
        make_env(car_scene().build(), **{**PAPER_CONFIG, "action": {"type": "Unicycle", "max_reverse_speed": bad}})


def test_bicycle_never_reverses_by_default():
    env = make_env(car_scene().build())
    env.reset(seed=0, options={"scenario_id": 0})
    for _ in range(6):
        _, _, term, trunc, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
        assert info["speed"] >= 0.0
    assert info["speed"] == 0.0


def test_later_start_frame():
    env = make_env(car_scene().build(), **HUMAN_REPLAY_CONFIG)
    _, _, infos, _ = run(env, [0, 0])
    env.reset(seed=0, options={"scenario_id": 0, "start_frame": 9})
    assert env.vehicle.position[0] == pytest.approx(9.0)
    np.testing.assert_allclose(env.ego_history[:, 0], np.arange(4.0, 10.0))
    terminated, _, later, _ = run_from_current(env)
    assert later[-1]["is_success"] and later[-1]["step"] == infos[-1]["step"] - 4
    assert later[-1]["start_frame"] == 9 and env.max_steps == (21 - 1 - 9) + 30
    for bad in (4, 20, 2.5):
        with pytest.raises(ValueError, match=r"start_frame .* outside 5\.\.19"):
            env.reset(options={"scenario_id": 0, "start_frame": bad})


def test_random_start_frames_draws_the_take_over_frame_from_5_to_5_plus_n():
    rec = car_scene().build()  # track of 21 frames: valid take-over frames 5..19
    env = make_env(rec, **HUMAN_REPLAY_CONFIG, random_start_frames=6)
    starts = []
    for seed in range(40):
        _, info = env.reset(seed=seed, options={"scenario_id": 0})
        starts.append(info["start_frame"])
        assert env.vehicle.position[0] == pytest.approx(info["start_frame"])  # the car's track at 1 m/frame
    assert set(starts) == set(range(5, 12))
    _, info = env.reset(seed=0, options={"scenario_id": 0, "start_frame": 15})  # the option wins
    assert info["start_frame"] == 15
    env.configure({"random_start_frames": 100})  # capped by the track
    assert {env.reset(seed=s, options={"scenario_id": 0})[1]["start_frame"] for s in range(60)} <= set(range(5, 20))
    assert make_env(rec).reset(seed=3, options={"scenario_id": 0})[1]["start_frame"] == 5  # default: published start
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="random_start_frames"):
            make_env(rec, random_start_frames=bad).reset(seed=0)


def run_from_current(env):
    infos = []
    while True:
        _, r, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        infos.append(info)
        if terminated or truncated:
            return terminated, truncated, infos, None


def test_rectangle_surface_distance():
    from sharedspace_env.env import rectangle_distance

    cfg = {"ego_length": 4.0, "ego_width": 2.0}
    pts = np.array([[3.0, 0.0], [0.0, 2.0], [3.0, 2.0], [0.0, 0.0], [1.5, 0.5]])
    np.testing.assert_allclose(rectangle_distance(pts, 0.0, cfg), [1.0, 1.0, np.hypot(1.0, 1.0), -1.0, -0.5])
    # rotated by 90 degrees the long side points along y
    np.testing.assert_allclose(rectangle_distance(pts, np.pi / 2, cfg), [2.0, 0.0, 2.0, -1.0, 0.5], atol=1e-12)
