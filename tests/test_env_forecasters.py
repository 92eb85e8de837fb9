"""Forecasters: constant velocity, ground truth, and the PCG paths (with a stand-in predictor object)."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import AgentClass
from predictor.data.synthetic import SceneBuilder
from sharedspace_env.env import PAPER_CONFIG, SharedSpaceEnv
from sharedspace_env.forecasters import DEFAULT_FORECASTER, FORECASTERS, evaluation_forecaster


def scene():
    b = SceneBuilder(30)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)  # the ego's car
    b.add((9.0, 3.0), (0.0, -1.0))  # walker crossing ahead of the (standing) ego
    b.add((8.0, -2.0), (0.5, 0.5), last=9)  # leaves after frame 9
    b.add((2.0, 5.0), (1.0, 0.0), first=3)
    b.add((12.0, 1.0), (-1.0, 0.0), cls=AgentClass.VEHICLE)
    return b.build()


def make_env(**config):
    base = {"recording": scene(), "scenario_protocol": "all", "split": "all", **PAPER_CONFIG,
            "other_vehicles": "observe"}
    return SharedSpaceEnv(config={**base, **config})


class FakePredictor:
    """Predictor's interface: forecasts 'last position + 0.1 k' and records the calls."""

    obs_len, pred_len, dt = 6, 6, 0.5

    def __init__(self):
        self.calls = []

    def predict(self, positions, present, agent_class, targets):
        B, O, M, _ = positions.shape
        assert present.shape == (B, O, M) and agent_class.shape == (B, M) and targets.shape == (B, M)
        assert not (targets & (agent_class != 0)).any(), "targets must be pedestrians"
        assert (present[:, -1] | ~targets).all()
        self.calls.append((positions.copy(), present.copy(), agent_class.copy(), targets.copy()))
        k = np.arange(1, 7)[None, None, :, None]
        mean = positions[:, -1][:, :, None, :] + 0.1 * k
        cov = np.broadcast_to(np.eye(2) * 0.2, (B, M, 6, 2, 2)).copy()
        mean = np.where(targets[..., None, None], mean, 0.0)
        cov = np.where(targets[..., None, None, None], cov, 0.0)
        return mean.astype(np.float32), cov.astype(np.float32)


def world_forecasts(env):
    return env.perception.pedestrians.forecast_world, env.perception.pedestrians.cols


def test_default_forecaster_is_documented_and_registered():
    assert DEFAULT_FORECASTER in FORECASTERS
    assert SharedSpaceEnv.default_config()["forecaster"] == DEFAULT_FORECASTER


def test_constant_velocity_and_ground_truth():
    env = make_env(forecaster="constant_velocity")
    env.reset(options={"scenario_id": 0})
    fc, cols = world_forecasts(env)
    w, r = env.replay, env.data_row
    expect = w.positions[r, cols][:, None] + w.velocities[r, cols][:, None] * (0.5 * np.arange(1, 7))[None, :, None]
    np.testing.assert_allclose(fc, expect)

    env = make_env(forecaster="ground_truth")
    env.reset(options={"scenario_id": 0})
    fc, cols = world_forecasts(env)
    w, r = env.replay, env.data_row
    for j, c in enumerate(cols):
        for k in range(6):
            if w.present[r + 1 : r + 2 + k, c].all():
                np.testing.assert_allclose(fc[j, k], w.positions[r + 1 + k, c])
    # the walker that leaves after frame 9 (4 frames after the start) continues at constant velocity
    leaving = [j for j, c in enumerate(cols) if not w.present[r + 1 : r + 7, c].all()]
    assert leaving
    j = leaving[0]
    np.testing.assert_allclose(np.diff(fc[j], axis=0)[-1], 0.5 * w.velocities[r, cols[j]])


def test_pcg_online_sees_the_ego_as_a_vehicle_and_is_deterministic():
    fake = FakePredictor()
    env = make_env(forecaster={"type": "pcg", "predictor": fake}, observation={"forecast_covariance": True})
    obs, _ = env.reset(options={"scenario_id": 0})
    positions, present, classes, targets = fake.calls[-1]
    assert positions.shape[0] == 1 and classes[0, -1] == 1 and present[0, :, -1].all()
    np.testing.assert_allclose(positions[0, :, -1], env.scenario.track[:6])  # the ego's history
    n_ped = int(obs["pedestrians_mask"].sum())
    assert targets.sum() == n_ped > 0
    # forecasts reach the observation in the ego frame (ego heading +x at the start: a shift only)
    ego = env.vehicle.position
    fc, cols = world_forecasts(env)
    np.testing.assert_allclose(fc[:, 0], env.replay.positions[env.data_row, cols] + 0.1, atol=1e-5)
    np.testing.assert_allclose(obs["pedestrians"][:n_ped, 4:6], fc[:, 0] - ego, atol=1e-4)
    # covariance columns: var_x, var_y, cov_xy per step
    np.testing.assert_allclose(obs["pedestrians"][:n_ped, 16:19], [[0.2, 0.2, 0.0]] * n_ped, atol=1e-6)
    # after a step the ego history holds the simulated position
    env.step(np.array([0.5, 0.0], dtype=np.float32))
    np.testing.assert_allclose(fake.calls[-1][0][0, -1, -1], env.vehicle.position)
    # vehicles get constant-velocity forecasts
    assert obs["vehicles_mask"].sum() == 1


def test_pcg_cached_is_ego_independent_and_memoised():
    fake = FakePredictor()
    env = make_env(forecaster={"type": "pcg_cached", "predictor": fake}, scenario_id=0)
    assert len(fake.calls) == 1  # the construction's reset: the first row, on first use
    env.reset(options={"scenario_id": 0})
    assert len(fake.calls) == 1  # memoised
    w = env.replay
    ego_col_absent = all(c[2].shape[1] == w.present[env.data_row].sum() for c in fake.calls)
    assert ego_col_absent  # the recorded agents present at the row, no ego column
    for _ in range(3):
        env.step(np.zeros(2, dtype=np.float32))
    assert len(fake.calls) == 4
    fc, cols = world_forecasts(env)
    np.testing.assert_allclose(fc[:, 0], w.positions[env.data_row, cols] + 0.1, atol=1e-5)
    first = [o.copy() for o in fake.calls[0][:1]]
    # a second episode of the same scenario reuses the rows: no new calls, identical observations
    obs_a, _ = env.reset(options={"scenario_id": 0})
    obs_b = [env.step(np.zeros(2, dtype=np.float32))[0] for _ in range(3)]
    assert len(fake.calls) == 4
    # precompute mode computes the whole episode at reset, with the same per-row calls
    fake2 = FakePredictor()
    env2 = make_env(forecaster={"type": "pcg_cached", "predictor": fake2, "precompute": True}, scenario_id=0)
    obs2_a, _ = env2.reset(options={"scenario_id": 0})
    w2 = env2.replay
    rows = range(w2.start_row, w2.start_row + env2.scenario.max_steps + 1)
    # rows with pedestrians
    assert len(fake2.calls) == sum(bool((w2.present[r] & w2.is_pedestrian).any()) for r in rows)
    np.testing.assert_array_equal(fake2.calls[0][0], first[0])
    obs2_b = [env2.step(np.zeros(2, dtype=np.float32))[0] for _ in range(3)]
    for a, b in zip([obs_a] + obs_b, [obs2_a] + obs2_b, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)


def test_pcg_cached_memo_is_shared_by_envs_with_the_same_predictor():
    fake, rec = FakePredictor(), scene()
    env_a = make_env(forecaster={"type": "pcg_cached", "predictor": fake}, recording=rec, scenario_id=0)
    for _ in range(3):
        env_a.step(np.zeros(2, dtype=np.float32))
    n = len(fake.calls)
    # e.g. a second DummyVecEnv env
    env_b = make_env(forecaster={"type": "pcg_cached", "predictor": fake}, recording=rec, scenario_id=0)
    for _ in range(3):
        env_b.step(np.zeros(2, dtype=np.float32))
    assert len(fake.calls) == n  # rows computed by env_a are reused
    other = FakePredictor()  # a different model never sees another model's forecasts
    make_env(forecaster={"type": "pcg_cached", "predictor": other}, recording=rec, scenario_id=0)
    assert len(other.calls) == 1


def test_pcg_predictor_with_the_wrong_horizon_is_rejected():
    fake = FakePredictor()
    fake.pred_len = 12
    with pytest.raises(ValueError, match="pred_len=12"):
        make_env(forecaster={"type": "pcg", "predictor": fake}).reset(options={"scenario_id": 0})


def test_none_forecaster_gives_zero_forecast_columns():
    env = make_env(forecaster="none")
    obs, _ = env.reset(options={"scenario_id": 0})
    assert obs["pedestrians_mask"].sum() > 0
    assert not obs["pedestrians"][:, 4:].any()


def test_missing_pcg_checkpoint_gives_a_clear_error(tmp_path):
    with pytest.raises(RuntimeError, match=r"could not load the checkpoint .*nope\.pt.*constant_velocity"):
        make_env(forecaster={"type": "pcg", "checkpoint": str(tmp_path / "nope.pt")})


def test_pcg_path_with_the_predictor_packages_constant_velocity_model():
    """The real ``predictor.inference`` interface object in the PCG slot: its constant-velocity model
    must agree with the env's own constant-velocity forecaster (the same backward differences)."""
    from predictor.inference import ConstantVelocityPredictor

    ours = make_env(forecaster="constant_velocity")
    theirs = make_env(forecaster={"type": "pcg", "predictor": ConstantVelocityPredictor()},
                      observation={"forecast_covariance": True})
    a, _ = ours.reset(options={"scenario_id": 0})
    b, _ = theirs.reset(options={"scenario_id": 0})
    for _ in range(4):  # the ego stands still (unicycle speed 0) while the walkers move
        m = a["pedestrians_mask"] > 0
        assert m.any()
        np.testing.assert_allclose(b["pedestrians"][m, :16], a["pedestrians"][m, :16], atol=1e-4)
        assert (b["pedestrians"][m, 16::3] > 0).all()  # var_x > 0 from its noise model
        a = ours.step(np.zeros(2, dtype=np.float32))[0]
        b = theirs.step(np.zeros(2, dtype=np.float32))[0]


def test_evaluation_forecaster_maps_the_training_stand_in_to_the_online_model():
    # the one rule the driving study's scripts share: pcg_cached is tested with online pcg, every other
    # forecaster with itself, and a misspelt name is a named error
    assert evaluation_forecaster("pcg_cached") == "pcg"
    for name in ("pcg", "none", "constant_velocity", "ground_truth"):
        assert evaluation_forecaster(name) == name
    assert all(evaluation_forecaster(name) in FORECASTERS for name in FORECASTERS)
    with pytest.raises(ValueError, match="unknown forecaster 'pcg-cached'"):
        evaluation_forecaster("pcg-cached")
