"""Tracking noise: the noise models, augmentation, the least-squares diagnostic and the noise gain."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from predictor.baselines import fit_least_squares_map, least_squares_map
from predictor.data import build_windows
from predictor.data.synthetic import random_plaza, straight_walkers
from predictor.history import NoiseAugmentation, add_observation_noise, history_velocities, noisy_windows
from predictor.robustness import constant_velocity_gain, least_squares_gain, noise_gain
from predictor.train import PredictorTrainConfig, fit_least_squares, train


def test_noisy_windows_perturb_only_the_observed_frames_reproducibly():
    ws = build_windows(random_plaza(40, pedestrians=10, seed=3))
    O = ws.obs_len
    a = noisy_windows(ws, 0.02, seed=5)
    b = noisy_windows(ws, 0.02, seed=5)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.positions[:, O:], ws.positions[:, O:])  # the scored future is as recorded
    d = (a.positions[:, :O] - ws.positions[:, :O])[ws.present[:, :O]]
    assert 0.015 < d.std() < 0.025 and np.all(
        a.positions[:, :O][~ws.present[:, :O]] == ws.positions[:, :O][~ws.present[:, :O]]
    )
    assert noisy_windows(ws, 0.0) is ws
    t = noisy_windows(ws, 0.02, seed=5, agents="targets")
    n = noisy_windows(ws, 0.02, seed=5, agents="neighbours")
    tg = ws.is_target[:, None, :, None]
    # the two partial variants share the full draw and split it between them
    np.testing.assert_array_equal(np.where(tg, t.positions[:, :O], n.positions[:, :O]), a.positions[:, :O])
    with pytest.raises(ValueError, match="unknown noise agents"):
        noisy_windows(ws, 0.01, agents="cars")


def test_random_walk_noise_drifts_from_zero():
    rng = np.random.default_rng(0)
    pos = np.zeros((2000, 6, 1, 2))
    pres = np.ones((2000, 6, 1), bool)
    rw = add_observation_noise(pos, pres, 0.01, rng, model="random-walk")
    assert np.all(rw[:, 0] == 0)
    np.testing.assert_allclose(rw[:, 5].std(), 0.01 * np.sqrt(5), rtol=0.1)
    with pytest.raises(ValueError, match="unknown noise model"):
        add_observation_noise(pos, pres, 0.01, rng, model="pink")


def test_noise_augmentation_levels():
    rng = np.random.default_rng(0)
    aug = NoiseAugmentation(0.06, 0.25, "log-uniform", 0.002)
    s = aug.sample(20000, rng)
    assert abs((s == 0).mean() - 0.25) < 0.02 and s.max() <= 0.06 and s[s > 0].min() >= 0.002
    assert not NoiseAugmentation().active and np.all(NoiseAugmentation().sample(5, rng) == 0)
    for bad in ({"max_sigma": -1.0}, {"max_sigma": 0.05, "zero_fraction": 2.0},
                {"max_sigma": 0.05, "distribution": "normal"}, {"max_sigma": 0.05, "distribution": "log-uniform"}):
        with pytest.raises(ValueError):
            NoiseAugmentation(**bad)


def test_least_squares_map_is_exact_on_constant_velocity_tracks():
    ws = build_windows(straight_walkers())
    w, b = fit_least_squares(ws)
    O = ws.obs_len
    pos = torch.from_numpy(ws.positions[:, :O])
    pres = torch.from_numpy(ws.present[:, :O])
    vel = history_velocities(pos, pres, ws.dt)
    mean, rolled = least_squares_map(pos, vel, pres, torch.from_numpy(ws.agent_class.astype(np.int64)), w, b,
                                     pred_len=ws.pred_len, dt=ws.dt)
    true = np.transpose(ws.positions[:, O:], (0, 2, 1, 3))
    tg = ws.is_target
    np.testing.assert_allclose(mean[0].numpy()[tg], true[tg], atol=1e-3)


def test_noise_gain_of_a_least_squares_map_that_is_constant_velocity():
    # weights copying the last observed displacement into every future displacement = constant velocity
    O, P = 6, 6
    w = torch.zeros(2 * (O - 1), 2 * P)
    for j in range(P):
        w[2 * (O - 2), 2 * j] = 1.0
        w[2 * (O - 2) + 1, 2 * j + 1] = 1.0
    np.testing.assert_allclose(least_squares_gain(w, torch.zeros(2 * P), O, P), constant_velocity_gain(P), rtol=1e-6)
    # a map that also reads the change of the displacement (acceleration) amplifies noise more
    w2 = w.clone()
    w2[2 * (O - 3), 0] = -1.0
    assert least_squares_gain(w2, torch.zeros(2 * P), O, P)[0] > constant_velocity_gain(P)[0]
    x = torch.randn(500, 10)
    ww, bb = fit_least_squares_map(x, x[:, :12] if x.shape[1] >= 12 else torch.cat([x, x[:, :2]], 1))
    assert ww.shape == (10, 12) and bb.shape == (12,)


def test_noise_gain_of_a_learned_model_has_one_value_per_step():
    from predictor.models import ModelConfig, TrajectoryLSTM

    torch.manual_seed(0)
    model = TrajectoryLSTM(ModelConfig(model="pcg", embedding=8, hidden=16)).eval()
    r = noise_gain(model, build_windows(random_plaza(40, pedestrians=8, seed=1)), max_targets=20)
    assert r["median"].shape == (6,) and np.all(r["median"] > 0) and r["per_frame_median"].shape == (6,)
    assert np.all(r["per_frame_median"] > 0)  # frame 0's position enters through the displacement of frame 1


def test_noise_augmented_training_selects_on_the_noisy_validation_mean(tmp_path):
    ws = build_windows(random_plaza(60, pedestrians=10, seed=4))
    n = len(ws)
    windows = (ws.subset(np.arange(int(0.7 * n))), ws.subset(np.arange(int(0.7 * n), n)), "synthetic")
    cfg = PredictorTrainConfig(epochs=2, batch_size=8, noise_max=0.05, noise_zero_fraction=0.25)
    best = train("vanilla-lstm", tmp_path / "v", cfg, progress=False, windows=windows, log=lambda _: None)
    hist = json.loads((tmp_path / "v" / "history.json").read_text())
    for h in hist:
        assert set(h["val_ade_noise"]) == {"0", "0.01", "0.02", "0.05"}
        assert h["val_selection"] == pytest.approx(np.mean(list(h["val_ade_noise"].values())), abs=1e-5)
    from predictor.checkpoint import load_checkpoint

    ck = load_checkpoint(best)
    assert "gaussian observation noise" in ck["meta"]["augmentation"]
    assert ck["meta"]["epoch"] == int(np.argmin([h["val_selection"] for h in hist]))
    # the least-squares diagnostic trains (fits) with the same augmentation and round-trips
    ls = train("least-squares", tmp_path / "ls", cfg, progress=False, windows=windows, log=lambda _: None)
    assert load_checkpoint(ls)["kind"] == "least-squares"


def test_observed_roughness_is_zero_at_constant_acceleration_and_measures_iid_noise():
    from predictor.robustness import observed_roughness

    B, O, M = 400, 6, 5
    t = np.arange(O, dtype=float)[None, :, None, None]
    rng = np.random.default_rng(0)
    p0, v, a = (rng.normal(size=(B, 1, M, 2)) for _ in range(3))
    smooth = p0 + v * t + 0.5 * a * t**2  # constant acceleration: no third difference
    present = np.ones((B, O, M), bool)
    peds = np.ones((B, M), bool)
    np.testing.assert_allclose(observed_roughness(smooth, present, peds), 0.0, atol=1e-9)
    sigma = 0.01
    noisy = smooth + rng.normal(0.0, sigma, smooth.shape)
    r = observed_roughness(noisy, present, peds)
    assert np.median(r) == pytest.approx(np.sqrt(40.0) * sigma, rel=0.1)  # 20 sigma^2 per coordinate
    # vehicles and frames without four present in a row do not count; no pedestrian track: inf
    cars = peds.copy()
    cars[:, 1:] = False
    only_one = observed_roughness(np.where(cars[:, None, :, None], noisy, 1e3 * noisy), present, cars)
    np.testing.assert_allclose(only_one, observed_roughness(noisy[:, :, :1], present[:, :, :1], peds[:, :1]))
    gaps = present.copy()
    gaps[:, 2] = False  # no run of four present frames
    assert np.isinf(observed_roughness(noisy, gaps, peds)).all()
    with pytest.raises(ValueError, match=r"\(B, O, M, 2\)"):
        observed_roughness(noisy[0], present[0], peds[0])


def test_rotation_keeps_distances_and_the_interaction_grids_and_is_reproducible():
    from predictor.history import rotate_positions, rotated_windows
    from predictor.interaction import collision_grids

    ws = build_windows(random_plaza(60, pedestrians=10, vehicles=3, seed=4))
    rot = rotated_windows(ws, "random", seed=3)
    again = rotated_windows(ws, "random", seed=3)
    np.testing.assert_array_equal(rot.positions, again.positions)
    assert not np.allclose(rot.positions, ws.positions)
    assert (rot.positions[~ws.present] == 0).all()  # padding stays zero
    d0 = np.linalg.norm(ws.positions[:, :, :1] - ws.positions, axis=-1)
    d1 = np.linalg.norm(rot.positions[:, :, :1] - rot.positions, axis=-1)
    both = ws.present[:, :, :1] & ws.present
    np.testing.assert_allclose(d1[both], d0[both], atol=1e-4)
    assert rotated_windows(ws, 0) is ws
    np.testing.assert_allclose(rotated_windows(ws, 360).positions, ws.positions, atol=1e-4)
    with pytest.raises(ValueError, match="degrees or 'random'"):
        rotated_windows(ws, "sideways")
    # numpy and torch agree; the grids (times to collision, relative headings) do not change
    pos = torch.from_numpy(ws.positions).double()
    pres = torch.from_numpy(ws.present)
    angles = np.linspace(0.3, 5.0, len(pos))
    np.testing.assert_allclose(rotate_positions(pos, angles).numpy(), rotate_positions(pos.numpy(), angles), atol=1e-12)
    vel = history_velocities(pos, pres, ws.dt)
    cls = torch.from_numpy(ws.agent_class.astype(np.int64)).unsqueeze(1)
    g0 = collision_grids(pos, vel, pres, cls)
    g1 = collision_grids(rotate_positions(pos, angles), rotate_positions(vel, angles), pres, cls)
    for a, b in zip(g0, g1, strict=True):
        np.testing.assert_allclose(b.numpy(), a.numpy(), atol=1e-6)
    assert (g0[0] > 0).sum() > 20  # the synthetic plaza has pedestrian interactions to keep


def test_rotation_augmented_training_is_reproducible_and_differs_from_plain_training(tmp_path):
    ws = build_windows(random_plaza(60, pedestrians=10, seed=4))
    n = len(ws)
    windows = (ws.subset(np.arange(int(0.7 * n))), ws.subset(np.arange(int(0.7 * n), n)), "synthetic")
    runs = {}
    for name, rotate in (("a", True), ("b", True), ("plain", False)):
        cfg = PredictorTrainConfig(epochs=1, batch_size=8, rotate=rotate)
        train("vanilla-lstm", tmp_path / name, cfg, progress=False, windows=windows, log=lambda _: None)
        runs[name] = json.loads((tmp_path / name / "history.json").read_text())[0]["train_nll"]
    assert runs["a"] == runs["b"] != runs["plain"]
