"""MaskedVecNormalize: statistics from real rows only, masks untouched, padded rows stay zero."""

import json

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv
from test_agents_standin_env import StandInEnv

from agents.normalize import MaskedVecNormalize, ObservationNormalizer


def _venv(n=2):
    return MaskedVecNormalize(DummyVecEnv([lambda: StandInEnv({"split": "train"}) for _ in range(n)]))


def test_masks_untouched_padding_zero_and_stats_from_real_rows_only():
    venv = _venv()
    venv.seed(3)
    venv.reset()
    raw_rows = []
    for _ in range(40):
        obs, _, _, _ = venv.step(np.zeros((2, 2), np.float32))
        raw = venv.get_original_obs()
        np.testing.assert_array_equal(obs["pedestrians_mask"], raw["pedestrians_mask"])
        np.testing.assert_array_equal(obs["vehicles_mask"], raw["vehicles_mask"])
        pad = raw["pedestrians_mask"] == 0
        assert np.all(obs["pedestrians"][pad] == 0)
        raw_rows.append(raw["pedestrians"][~pad])
    rows = np.concatenate(raw_rows)
    assert len(rows) > 20
    rms = venv.obs_rms["pedestrians"]
    assert rms.mean.shape == (16,)
    # the reset batch also counted; the running mean is that of real rows, not of zero padding
    assert abs(rms.mean[0] - rows[:, 0].mean()) < 0.2 * (abs(rows[:, 0].mean()) + 1)
    assert "pedestrians_mask" not in venv.obs_rms


def test_stats_json_round_trip_and_frozen_normalizer_agree():
    venv = _venv()
    venv.seed(0)
    venv.reset()
    for _ in range(20):
        obs, _, _, _ = venv.step(np.zeros((2, 2), np.float32))
    raw = venv.get_original_obs()
    stats = json.loads(venv.stats_json())
    frozen = ObservationNormalizer(stats, venv.observation_space)
    single = {k: v[0] for k, v in raw.items()}
    for key, value in frozen(single).items():
        np.testing.assert_allclose(value, obs[key][0], rtol=1e-6, atol=1e-6)
    other = _venv()
    other.load_stats_dict(stats)
    np.testing.assert_allclose(other.obs_rms["ego"].var, venv.obs_rms["ego"].var)


def test_statistics_of_another_width_are_rejected_clearly():
    stats = json.loads(_venv().stats_json())
    wide = StandInEnv({"forecast_covariance": True})
    with pytest.raises(ValueError, match="forecast_covariance"):
        ObservationNormalizer(stats, wide.observation_space)
