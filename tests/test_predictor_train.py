"""Training helpers: the env-test holdout, the split loader, the validation-fitted variance scale."""

from __future__ import annotations

import numpy as np
import torch

from predictor.data import build_windows
from predictor.data.synthetic import random_plaza
from predictor.metrics import gaussian_metrics
from predictor.models import ModelConfig, TrajectoryLSTM
from predictor.train import (
    ENV_EXCLUDED_CARS,
    ENV_TAIL_FRAMES,
    Tensors,
    env_holdout_windows,
    fit_variance_scale,
    load_splits,
    predict_tensors,
)


def test_env_holdout_excludes_the_env_test_cars(hbs):
    ws = build_windows(hbs)
    drop = env_holdout_windows(hbs, ws)
    cars = np.nonzero(hbs.agent_class == 1)[0]
    cars = cars[np.argsort(hbs.agent_ids[cars])][:-20]
    test_cars = [cars[i] for i in range(248, 311) if i not in ENV_EXCLUDED_CARS]
    assert len(test_cars) == 58  # issue 4: 58 test scenarios
    first, last = hbs.first_frame()[test_cars], hbs.last_frame()[test_cars]
    _, tr, va, te, note = load_splits("env-test")
    for part in (tr, va):
        s, e = part.start, part.start + part.seq_len - 1
        # a test episode reads up to the car's last frame + 30 (timeout margin) + 6 (forecast horizon)
        assert ENV_TAIL_FRAMES == 36
        assert not ((s[:, None] <= last[None, :] + ENV_TAIL_FRAMES) & (e[:, None] >= first[None, :])).any()
    assert tr.start.max() + tr.seq_len <= va.start.min()  # train ends before validation starts
    assert len(te) == 1081 and "env-test holdout" in note
    assert drop.sum() > 0 and len(tr) > 900 and len(va) > 50


def test_default_splits_are_the_papers(hbs):
    _, tr, va, te, note = load_splits()
    assert (len(tr), len(va), len(te)) == (2142, 224, 1081)


def test_variance_scale_improves_calibration():
    ws = build_windows(random_plaza(60, pedestrians=12, seed=8))
    data = Tensors(ws)
    torch.manual_seed(0)
    model = TrajectoryLSTM(ModelConfig(model="vanilla-lstm", embedding=8, hidden=16)).eval()
    idx = torch.arange(len(ws))

    def calib():
        with torch.inference_mode():
            mean, cov, b = predict_tensors(model, data, idx)
        true = b["positions"][:, ws.obs_len :].transpose(1, 2)
        total = 0.0
        for step in range(ws.pred_len):  # the scale is per horizon step: judge each step
            sl = slice(step, step + 1)
            g = gaussian_metrics(mean[0][:, :, sl], cov[0][:, :, sl], true[:, :, sl], b["is_target"])
            total += sum(abs(g[f"cal{k}"]) for k in (1, 2, 3))
        return total

    before = calib()
    scale = fit_variance_scale(model, data)
    assert len(scale) == ws.pred_len and model.config.variance_scale == [1.0] * 6  # not changed in place
    model.config.variance_scale = scale
    assert calib() < before


def test_fit_sample_scale_is_deterministic_and_in_the_grid():
    from predictor.train import SAMPLE_SCALE_GRID, best_of_n_joint_ade, fit_sample_scale

    ws = build_windows(random_plaza(50, pedestrians=10, seed=4))
    data = Tensors(ws)
    torch.manual_seed(0)
    model = TrajectoryLSTM(ModelConfig(model="vanilla-lstm", embedding=8, hidden=16)).eval()
    best, scores = fit_sample_scale(model, data, n_samples=5, seed=0)
    assert best in SAMPLE_SCALE_GRID and set(scores) == set(SAMPLE_SCALE_GRID)
    assert scores[best] == min(scores.values()) and model.config.sample_scale == 1.0  # not changed in place
    assert fit_sample_scale(model, data, n_samples=5, seed=0) == (best, scores)
    model.config.sample_scale = best
    assert best_of_n_joint_ade(model, data, n_samples=5, seed=0) == scores[best]
