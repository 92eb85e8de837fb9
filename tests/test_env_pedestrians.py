"""Pedestrian models (config["pedestrians"]): constructed scenes with known geometry, and the HBS checks."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import AgentClass
from predictor.data.synthetic import SceneBuilder
from sharedspace_env.config import ConfigError, UnknownConfigKey
from sharedspace_env.env import HUMAN_REPLAY_CONFIG, PAPER_CONFIG, SharedSpaceEnv

MODELS = ("yield", "social_force")


def crossing_scene(crossing_frame: int = 14, walk_speed: float = 1.0, last: int | None = None):
    """The recorded car drives along +x at 2 m/s (x = frame); a pedestrian walks up the line x = 14 and
    crosses the car's line at ``crossing_frame`` (the car reaches x = 14 at frame 14)."""
    b = SceneBuilder(41)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -8.0), (0.0, 0.0))
    b.add((60.0, 8.0), (0.0, 0.0))
    b.add((14.0, -crossing_frame * 0.5 * walk_speed), (0.0, walk_speed), last=last)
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
    infos, actual, recorded = [info], [env.crowd_positions[env.data_row, col]], [env.replay.positions[env.data_row, col]]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        infos.append(info)
        actual.append(env.crowd_positions[env.data_row, col].copy())
        recorded.append(env.replay.positions[env.data_row, col])
        if terminated or truncated:
            break
    return infos, np.array(actual), np.array(recorded)


def human_crossing(model: str):
    """The recorded car (Replay action) through the crossing, pedestrian overlaps counted as collisions."""
    env = make_env(crossing_scene(), {**HUMAN_REPLAY_CONFIG, "pedestrian_overlap": "collision"}, pedestrians=model)
    return drive(env, [0.0, 0.0])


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
    ({"type": "social_force", "strength": -1.0}, r"config\['pedestrians'\]\['strength'\] = -1.0: expected a number >= 0"),
    ({"type": "social_force", "range": 0.0}, r"config\['pedestrians'\]\['range'\] = 0.0: expected a number > 0"),
    ({"type": "social_force", "anisotropy": 1.5}, r"\['anisotropy'\] = 1.5: expected a number in \[0, 1\]"),
    ({"type": "yield", "stop_distance": 3.0, "reaction_distance": 2.0}, r"\['stop_distance'\] = 3.0: expected a number in "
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
    infos, actual, recorded = human_crossing("replay")
    assert infos[-1]["collision"] and np.array_equal(actual, recorded)
    assert infos[-1]["pedestrians"] == {"model": "replay", "mean_deviation": 0.0, "max_deviation": 0.0,
                                        "deviated_share": 0.0, "pedestrians": 3}


def test_yielding_pedestrian_stops_for_the_car_then_catches_up_on_its_path():
    infos, actual, recorded = human_crossing("yield")
    assert not any(i["collision"] for i in infos) and infos[-1]["is_success"]
    assert np.allclose(actual[:, 0], 14.0)  # never leaves its path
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
    infos, actual, recorded = human_crossing("social_force")
    assert not any(i["collision"] for i in infos) and infos[-1]["is_success"]
    off = np.hypot(*(actual - recorded).T)
    assert off.max() > 1.0  # pushed off its track ...
    assert (np.abs(actual[:, 0] - 14.0) > 0.3).any()  # ... sideways, not only held back
    assert off[-1] < 1e-12  # ... and back on it at the end, exactly
    assert min(i["min_distance"] for i in infos) > 0.3


@pytest.mark.parametrize("model", MODELS)
def test_pedestrian_walking_into_a_stopped_car_keeps_out(model):
    b = SceneBuilder(41)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -8.0), (0.0, 0.0))
    b.add((60.0, 8.0), (0.0, 0.0))
    b.add((5.3, -6.0), (0.0, 1.2))  # straight through the stopped car (x = 5) at frame 10
    env = make_env(b.build(), PAPER_CONFIG, pedestrians=model)
    stop = env.action_type.speed_action(0.0)
    env_replay = make_env(b.build(), PAPER_CONFIG)
    assert drive(env_replay, [stop, 0.0])[0][-1]["collision"]  # the replayed pedestrian walks into it
    infos, actual, recorded = drive(env, [stop, 0.0], steps=30)
    assert not any(i["collision"] for i in infos) and min(i["min_distance"] for i in infos) > 0.0
    if model == "social_force":  # it walks around the car and returns to its track
        assert np.hypot(*(actual[-1] - recorded[-1])) < 0.05
    else:  # it keeps its path: it waits in front of the car
        assert np.allclose(actual[:, 0], 5.3) and recorded[-1, 1] - actual[-1, 1] > 5.0


@pytest.mark.parametrize("model", MODELS)
def test_a_track_that_ends_mid_reaction_leaves_without_nan(model):
    # the pedestrian's recording ends at frame 16, while the stopped car holds it back
    b = SceneBuilder(41)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -8.0), (0.0, 0.0))
    b.add((60.0, 8.0), (0.0, 0.0))
    b.add((5.0, -6.0), (0.0, 1.2), last=16)
    env = make_env(b.build(), PAPER_CONFIG, pedestrians=model, forecaster="constant_velocity")
    stop = env.action_type.speed_action(0.0)
    obs, _ = env.reset(seed=0, options={"scenario_id": 0})
    col = walker(env)
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(np.asarray([stop, 0.0], np.float32))
        assert all(np.isfinite(v).all() for v in obs.values()) and np.isfinite(reward)
        assert np.isfinite(env.crowd_positions).all() and np.isfinite(env.crowd_velocities).all()
        if env.data_row == 16:
            assert col in env._crowd_idx and np.hypot(*(env.crowd_positions[16, col] - env.replay.positions[16, col])) > 0.5
        if env.data_row > 16:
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
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b):
        assert ra == rb and all(np.array_equal(oa[k], ob[k]) for k in oa)
        assert ia["pedestrians"] == ib["pedestrians"]


def test_tick_by_tick_rendering_gives_the_same_crowd_as_the_fast_path():
    rec = crossing_scene()
    fast = make_env(rec, {**HUMAN_REPLAY_CONFIG, "pedestrian_overlap": "collision"}, pedestrians="social_force")
    ticks = make_env(rec, {**HUMAN_REPLAY_CONFIG, "pedestrian_overlap": "collision"}, pedestrians="social_force",
                     sync_road_objects=True)
    for env in (fast, ticks):
        env.reset(seed=0, options={"scenario_id": 0})
        for _ in range(15):
            env.step(np.zeros(2, np.float32))
    assert np.array_equal(fast.crowd_positions, ticks.crowd_positions)
    assert np.array_equal(fast._crowd_pos, ticks._crowd_pos)
