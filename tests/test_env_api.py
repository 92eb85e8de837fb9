"""The Gymnasium / SB3 contract, configuration errors, determinism and memory of SharedSpace-v0."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import sharedspace_env
from predictor.data import AgentClass
from predictor.data.synthetic import SceneBuilder, random_plaza
from sharedspace_env.env import PAPER_CONFIG, SharedSpaceEnv
from sharedspace_env.observation import PEDESTRIAN_FEATURES, PEDESTRIAN_FEATURES_WITH_COVARIANCE


def plaza(seed: int = 0):
    return random_plaza(60, pedestrians=25, vehicles=3, cyclists=1, seed=seed)


def make_env(rec=None, **config) -> SharedSpaceEnv:
    base = {"recording": plaza() if rec is None else rec, "scenario_protocol": "all", "split": "all"}
    return SharedSpaceEnv(config={**base, **config})


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the checker's warnings are failures here
        check_env(make_env(forecaster="constant_velocity"), skip_render_check=True)
        check_env(make_env(observation={"flatten": True, "forecast_covariance": True}, forecaster="ground_truth",
                           **PAPER_CONFIG), skip_render_check=True)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        # the set keys are (N, F) by design (the agents' extractor reads them as sets)
        warnings.filterwarnings("ignore", message=".*unconventional shape", category=UserWarning)
        check_env(make_env(), warn=True)
        check_env(make_env(observation={"flatten": True}), warn=True)


def test_make_by_id_and_by_module_id(hbs):
    env = gym.make("SharedSpace-v0")
    obs, info = env.reset(seed=3)
    assert info["split"] == "train" and "scenario_id" in info
    env2 = gym.make("sharedspace_env:SharedSpace-v0", config={"split": "test"})
    _, info2 = env2.reset(seed=3)
    assert info2["split"] == "test"
    sharedspace_env.register()  # idempotent
    env.close()
    env2.close()


def test_hbs_splits_and_invalid_scenario_ids(hbs):
    env = SharedSpaceEnv(config={"recording": hbs})
    s = env.scenarios
    assert [len(s.split_ids(k)) for k in ("validation", "train", "test")] == [48, 195, 58]
    assert s.split_ids("test")[0] == 248 and s.split_ids("test")[-1] == 310
    _, info = env.reset(options={"scenario_id": 260})
    assert info["scenario_id"] == 260 and info["split"] == "test"
    assert info["agent_id"] == int(np.sort(hbs.agent_ids[hbs.agent_class == 1])[260])
    for bad in (311, -1, 23, 250):
        with pytest.raises(KeyError, match=r"valid ids are 0\.\.310"):
            env.reset(options={"scenario_id": bad})


def test_unknown_config_keys_are_rejected():
    with pytest.raises(KeyError, match="unknown config key 'sensor_rang' .did you mean 'sensor_range'.*valid keys:"):
        make_env(sensor_rang=10.0)
    with pytest.raises(KeyError, match=r"config\['reward'\]: unknown option 'gaol' \(did you mean 'goal'\?\)"):
        make_env(reward={"gaol": 1.0})
    with pytest.raises(KeyError, match="unknown option 'acceleration_range'"):
        make_env(action={"type": "Unicycle", "acceleration_range": (-1, 1)})
    with pytest.raises(ValueError, match="unknown action type"):
        make_env(action={"type": "DiscreteMetaAction"})
    with pytest.raises(ValueError, match="unknown forecaster"):
        make_env(forecaster="oracle")
    env = make_env()
    with pytest.raises(KeyError, match="unknown config key"):
        env.reset(options={"config": {"bogus": 1}})
    with pytest.raises(KeyError, match="unknown reset options"):
        env.reset(options={"scenario": 1})


def test_bad_actions_raise_clear_errors():
    env = make_env()
    env.reset(seed=0)
    for bad in ([np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array(bad, dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(3, dtype=np.float32))
    # the state is untouched by rejected actions; out-of-range values are clipped
    obs, *_ = env.step(np.array([5.0, -5.0], dtype=np.float32))
    assert np.isfinite(obs["ego"]).all()


def _rollout(env, seed, n=40):
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=seed)
    out = [obs, info["scenario_id"]]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out += [obs, r, term, trunc]
        if term or trunc:
            obs, info = env.reset()
            out += [obs, info["scenario_id"]]
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    return a == b


def test_determinism_bit_for_bit():
    cfg = dict(forecaster="constant_velocity", observation={"forecast_covariance": True})
    a = _rollout(make_env(**cfg), seed=11)
    b = _rollout(make_env(**cfg), seed=11)
    assert len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    c = make_env(**cfg)
    _rollout(c, seed=5)
    assert all(_same(x, y) for x, y in zip(a, _rollout(c, seed=11), strict=True))  # reset(seed) restores everything


def test_observation_layout_on_a_constructed_scene():
    # ego car along +x; pedestrians at known offsets; a cyclist; one pedestrian beyond the sensor range
    b = SceneBuilder(20)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)  # at x=5 at the start frame, heading +x
    # (SceneBuilder positions are at frame 0; the start frame 5 is 2.5 s later)
    b.add((8.0, 4.0 + 2.5), (0.0, -1.0))  # at the start: 5 m away, rel (3, 4)
    b.add((3.0 - 2.5, 0.0), (1.0, 0.0))  # at the start: 2 m behind, rel (-2, 0), nearest
    b.add((5.0 + 20.0, 0.0), (0.0, 0.0))  # 20 m: outside 15 m
    b.add((5.0, -6.0 - 7.5), (0.0, 3.0), cls=AgentClass.CYCLIST)  # at the start rel (0, -6)
    env = make_env(b.build(), forecaster="constant_velocity", **PAPER_CONFIG | {"other_vehicles": "observe"})
    obs, info = env.reset(options={"scenario_id": 0})
    assert obs["pedestrians"].shape == (60, len(PEDESTRIAN_FEATURES))
    assert obs["pedestrians_mask"][:3].tolist() == [1.0, 1.0, 0.0]
    np.testing.assert_allclose(obs["pedestrians"][0, :4], [-2.0, 0.0, 1.0 - 2.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(obs["pedestrians"][1, :4], [3.0, 4.0, -2.0, -1.0], atol=1e-5)
    # forecasts: constant velocity, ego frame; step k at 0.5 k s
    np.testing.assert_allclose(obs["pedestrians"][1, 4:6], [3.0, 3.5], atol=1e-5)
    np.testing.assert_allclose(obs["pedestrians"][1, 14:16], [3.0, 1.0], atol=1e-5)
    assert not obs["pedestrians"][2:].any()
    assert obs["vehicles_mask"].tolist()[:2] == [1.0, 0.0]
    np.testing.assert_allclose(obs["vehicles"][0, :4], [0.0, -6.0, -2.0, 3.0], atol=1e-5)
    speed, c, s, gx, gy, gd, tl = obs["ego"]
    assert (speed, c, s) == pytest.approx((2.0, 1.0, 0.0))
    assert (gx, gy, gd) == pytest.approx((14.0, 0.0, 14.0), abs=1e-4)  # goal: the car's last position x=19
    assert tl == pytest.approx(((20 - 6) + 30) * 0.5)
    # the ego frame turns with the ego: after a left turn, a pedestrian ahead appears to the right
    obs2, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
    assert obs2["ego"][2] == pytest.approx(np.sin(0.1), abs=1e-6)
    # ignoring other vehicles hides them
    env = make_env(b.build(), **PAPER_CONFIG)
    obs, _ = env.reset(options={"scenario_id": 0})
    assert not obs["vehicles_mask"].any()


def test_closest_approach_columns_on_a_constructed_scene():
    # ego along +x at 2 m/s; pedestrian A at rel (3, 4) walking -y at 1 m/s, B at rel (-2, 0) walking +x
    b = SceneBuilder(20)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((8.0, 4.0 + 2.5), (0.0, -1.0))
    b.add((3.0 - 2.5, 0.0), (1.0, 0.0))
    cpa = {"observation": {"closest_approach": True}}  # merges into the default observation type
    env = make_env(b.build(), forecaster="constant_velocity", **PAPER_CONFIG, **cpa)
    assert env.observation_space["pedestrians"].shape == (60, len(PEDESTRIAN_FEATURES) + 2)
    obs, _ = env.reset(options={"scenario_id": 0})
    # A at step k: (3, 4 - 0.5 k), ego (k, 0): nearest at k = 4, sqrt(5) m after 2 s
    np.testing.assert_allclose(obs["pedestrians"][1, -2:], [np.sqrt(5.0), 2.0], atol=1e-5)
    # B at (-2 + 0.5 k, 0), ego (k, 0): nearest at k = 1, 2.5 m
    np.testing.assert_allclose(obs["pedestrians"][0, -2:], [2.5, 0.5], atol=1e-5)
    np.testing.assert_allclose(
        obs["pedestrians"][1, :16],
        make_env(b.build(), forecaster="constant_velocity", **PAPER_CONFIG).reset(
            options={"scenario_id": 0})[0]["pedestrians"][1],
        atol=1e-6,
    )
    assert obs in env.observation_space
    # without forecasts the agents stand still: A at (3, 4) is nearest at k = 3 (4 m), B at k = 1 (3 m)
    env = make_env(b.build(), forecaster="none", **PAPER_CONFIG, **cpa)
    obs, _ = env.reset(options={"scenario_id": 0})
    np.testing.assert_allclose(obs["pedestrians"][:2, -2:], [[3.0, 0.5], [4.0, 1.5]], atol=1e-5)
    cov = make_env(forecaster="constant_velocity", observation={"closest_approach": True, "forecast_covariance": True})
    assert cov.observation_space["pedestrians"].shape[-1] == len(PEDESTRIAN_FEATURES_WITH_COVARIANCE) + 2
    with pytest.raises(ValueError, match="closest_aproach"):
        make_env(observation={"closest_aproach": True})


def test_closest_approach_function_handles_no_agents_and_reversing():
    from sharedspace_env.observation import closest_approach

    d, t = closest_approach(np.zeros((0, 6, 2)), 3.0, 0.5)
    assert d.shape == t.shape == (0,)
    future = np.array([[[-1.0 * k, 0.0] for k in range(1, 7)]])  # an agent 1 m/step behind, moving away
    d, t = closest_approach(future, -2.0, 0.5)  # the ego reverses after it exactly: always 0 m
    np.testing.assert_allclose(d, [0.0], atol=1e-12)
    np.testing.assert_allclose(t, [0.5])


def test_nearest_n_sorted_and_options():
    env = make_env(observation={"max_pedestrians": 5, "max_vehicles": 2, "forecast_covariance": True},
                   forecaster="constant_velocity")
    assert env.observation_space["pedestrians"].shape == (5, len(PEDESTRIAN_FEATURES_WITH_COVARIANCE))
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        for _ in range(5):
            obs, *_ = env.step(np.array([0.5, 0.2], dtype=np.float32))
        m = obs["pedestrians_mask"] > 0
        d = np.hypot(*obs["pedestrians"][m, :2].T)
        assert np.all(np.diff(d) >= 0) and np.all(d <= 15.0 + 1e-5)
        assert obs in env.observation_space
    flat = make_env(observation={"flatten": True})
    o, _ = flat.reset(seed=0)
    assert o.shape == flat.observation_space.shape == (7 + 60 * 16 + 60 + 10 * 16 + 10,)


def test_observations_are_fresh_arrays():
    env = make_env()
    o1, _ = env.reset(seed=1)
    snapshot = {k: v.copy() for k, v in o1.items()}
    o2, *_ = env.step(np.zeros(2, dtype=np.float32))
    for k in o1:
        assert not np.shares_memory(o1[k], o2[k])
        o2[k][...] = 123.0
    assert all(np.array_equal(o1[k], snapshot[k]) for k in o1)


def test_spaces_are_not_rebuilt_on_reset():
    env = make_env()
    space, atype = env.observation_space, env.action_type
    env.reset(seed=1)
    env.reset(seed=2)
    assert env.observation_space is space and env.action_type is atype
    env.reset(options={"config": {"observation": {"max_pedestrians": 7}}})
    assert env.observation_space["pedestrians"].shape[0] == 7


def _rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096


def test_memory_flat_over_10k_steps():
    import gc

    env = make_env(forecaster="constant_velocity")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (10_000, 2)).astype(np.float32)
    env.reset(seed=0)
    episodes = 0

    def steps(lo, hi):
        nonlocal episodes
        for a in actions[lo:hi]:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
                episodes += 1

    steps(0, 1000)  # warm caches (replay windows, pygame-free)
    gc.collect()
    objects, rss = len(gc.get_objects()), _rss_bytes()
    steps(1000, 10_000)
    gc.collect()
    assert episodes > 20
    assert len(gc.get_objects()) - objects < 2_000, "Python objects accumulate across steps"
    assert _rss_bytes() - rss < 20_000_000, "resident memory grew by more than 20 MB over 9,000 steps"


def test_a_users_csv_yields_scenarios(tmp_path):
    from predictor.data.synthetic import write_csv

    rec = plaza(seed=4)
    path = tmp_path / "my_plaza.csv"
    write_csv(rec, path)
    env = SharedSpaceEnv(config={"recording": str(path), "scenario_protocol": "all"})  # split: all (no train split)
    vehicles = int((rec.agent_class == 1).sum())
    assert len(env.scenarios) == vehicles
    _, info = env.reset(options={"scenario_id": vehicles - 1})
    assert info["split"] == "all"
    with pytest.raises(ValueError, match="unknown split"):
        env.reset(options={"config": {"split": "train"}})


def test_road_objects_mirror_the_crowd_when_synced():
    a = make_env(sync_road_objects=True, forecaster="constant_velocity")
    b = make_env(forecaster="constant_velocity")
    oa, _ = a.reset(seed=2)
    ob, _ = b.reset(seed=2)
    for _ in range(8):
        ra = a.step(np.array([0.6, 0.1], dtype=np.float32))
        rb = b.step(np.array([0.6, 0.1], dtype=np.float32))
        assert all(ra[0][k].tobytes() == rb[0][k].tobytes() for k in ra[0]) and ra[1] == rb[1]
        objs = a.road.objects[1:]
        assert len(objs) == len(a._crowd_idx)
        np.testing.assert_array_equal(np.array([o.position for o in objs]).reshape(-1, 2), a._crowd_pos)
        assert a.road.objects[0] is a.goal
        if ra[2] or ra[3]:
            break


def test_default_env_on_hbs_uses_the_bundled_pcg_and_is_deterministic(hbs):
    from sharedspace_env.forecasters import PCGForecaster

    cfg = {"recording": hbs, "observation": {"forecast_covariance": True}}
    a, b = SharedSpaceEnv(config=cfg), SharedSpaceEnv(config=cfg)
    assert isinstance(a.forecaster, PCGForecaster)
    ra, rb = _rollout(a, seed=21, n=25), _rollout(b, seed=21, n=25)
    assert all(_same(x, y) for x, y in zip(ra, rb, strict=True))
    obs = [x for x in ra if isinstance(x, dict)]
    assert any(o["pedestrians_mask"].sum() > 0 and o["pedestrians"][:, 16:].any() for o in obs)  # covariances
    assert all(o in a.observation_space for o in obs)


def test_merge_options_merges_the_same_type_and_replaces_another():
    from sharedspace_env.env import merge_options

    uni = {"type": "Unicycle", "max_speed": 4.0, "allow_reverse": True}
    assert merge_options(uni, {"allow_reverse": False}) == {"type": "Unicycle", "max_speed": 4.0,
                                                            "allow_reverse": False}
    assert merge_options(uni, {"type": "Unicycle", "max_speed": 2.0}) == {"type": "Unicycle", "max_speed": 2.0,
                                                                          "allow_reverse": True}
    assert merge_options(uni, {"type": "ContinuousAction"}) == {"type": "ContinuousAction"}
    assert merge_options({"a": 1}, {"b": 2}) == {"a": 1, "b": 2}  # untyped dicts merge, no "type" added
    assert uni == {"type": "Unicycle", "max_speed": 4.0, "allow_reverse": True}  # inputs untouched


def test_goal_arc_entries_on_a_constructed_scene():
    from sharedspace_env.observation import CURVATURE_BOUND, EGO_FEATURES, GOAL_ARC_FEATURES, goal_arc

    # the arc tangent to +x at the origin through (3, 4) is the circle about (0, 3.125): radius 3.125 m
    assert goal_arc(np.array([3.0, 4.0]), 2.0) == pytest.approx((0.32, 0.64))
    assert goal_arc(np.array([3.0, -4.0]), -1.0) == pytest.approx((-0.32, 0.32))  # right turn, reversing
    assert goal_arc(np.array([10.0, 0.0]), 4.0) == (0.0, 0.0)  # straight ahead
    assert goal_arc(np.zeros(2), 3.0) == (0.0, 0.0)  # on the goal centre
    assert goal_arc(np.array([0.0, 1e-3]), 1.0)[0] == CURVATURE_BOUND  # clipped

    b = SceneBuilder(20)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((8.0, 4.0), (0.0, -1.0))
    plain = make_env(b.build(), **PAPER_CONFIG)
    arc = make_env(b.build(), **PAPER_CONFIG, observation={"goal_arc": True})
    assert arc.observation_space["ego"].shape == (len(EGO_FEATURES) + len(GOAL_ARC_FEATURES),)
    obs_plain, _ = plain.reset(options={"scenario_id": 0})
    obs, _ = arc.reset(options={"scenario_id": 0})
    np.testing.assert_array_equal(obs["ego"][:-2], obs_plain["ego"])  # the published entries unchanged
    speed, gx, gy = (float(v) for v in obs_plain["ego"][[0, 3, 4]])
    np.testing.assert_allclose(obs["ego"][-2:], goal_arc(np.array([gx, gy]), speed), rtol=1e-5)
    assert obs in arc.observation_space
    obs, *_ = arc.step(np.array([0.0, 1.0], dtype=np.float32))
    assert obs in arc.observation_space
    with pytest.raises(ValueError, match="goal_arc"):
        make_env(observation={"goal_arc": "yes"})


def test_plaza_position_entries_follow_the_ego():
    from sharedspace_env.observation import EGO_FEATURES, PLAZA_POSITION_FEATURES

    b = SceneBuilder(20)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((8.0, 4.0), (0.0, -1.0))
    plain = make_env(b.build(), **PAPER_CONFIG)
    env = make_env(b.build(), **PAPER_CONFIG, observation={"goal_arc": True, "plaza_position": True})
    assert env.observation_space["ego"].shape == (len(EGO_FEATURES) + 2 + len(PLAZA_POSITION_FEATURES),)
    obs_plain, _ = plain.reset(options={"scenario_id": 0})
    obs, _ = env.reset(options={"scenario_id": 0})
    np.testing.assert_array_equal(obs["ego"][: len(EGO_FEATURES)], obs_plain["ego"])
    centre = env.unwrapped.plaza_bounds.mean(axis=0)
    np.testing.assert_allclose(obs["ego"][-2:], env.unwrapped.vehicle.position - centre, atol=1e-5)
    before = obs["ego"][-2:].copy()
    obs, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))  # full speed, straight on (heading +x)
    assert obs in env.observation_space
    moved = obs["ego"][-2:] - before
    np.testing.assert_allclose(moved, env.unwrapped.vehicle.position - centre - before, atol=1e-5)
    assert moved[0] > 1.0 and abs(moved[1]) < 1e-3  # one 0.5 s step at ~4 m/s along +x
    with pytest.raises(ValueError, match="plaza_position"):
        make_env(observation={"plaza_position": 1})
