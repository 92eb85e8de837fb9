"""The rollout never reads the future; the reference-code switches do (and are labelled)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from predictor.data import build_windows
from predictor.data.synthetic import entering_and_leaving, random_plaza
from predictor.history import velocity_known
from predictor.models import ModelConfig, TrajectoryLSTM
from predictor.rollout import Protocol, backward_velocities, rollout
from predictor.train import Tensors, predict_tensors


def corrupt_future(ws, seed=0):
    rng = np.random.default_rng(seed)
    O = ws.obs_len
    pos, vel, pres = ws.positions.copy(), ws.velocities.copy(), ws.present.copy()
    pos[:, O:] += rng.normal(0, 5, pos[:, O:].shape).astype(np.float32)
    vel[:, O:] = rng.normal(0, 3, vel[:, O:].shape).astype(np.float32)
    pres[:, O:] = rng.random(pres[:, O:].shape) < 0.5
    return dataclasses.replace(ws, positions=pos, velocities=vel, present=pres)


@pytest.fixture(scope="module")
def scene():
    ws = build_windows(random_plaza(40, pedestrians=10, vehicles=3, seed=5))
    return ws, corrupt_future(ws)


@pytest.mark.parametrize("name", ["pcg", "social-lstm-ttc", "vanilla-lstm"])
def test_predictions_ignore_the_true_future(scene, name):
    ws, bad = scene
    torch.manual_seed(0)
    model = TrajectoryLSTM(ModelConfig(model=name, embedding=8, hidden=16)).eval()
    idx = torch.arange(len(ws))
    with torch.inference_mode():
        for ns in (0, 4):
            a = predict_tensors(model, Tensors(ws), idx, n_samples=ns, generator=torch.Generator().manual_seed(1))
            b = predict_tensors(model, Tensors(bad), idx, n_samples=ns, generator=torch.Generator().manual_seed(1))
            assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


@pytest.mark.parametrize("switch", ["a", "d"])
def test_reference_switches_read_the_future(scene, switch):
    ws, bad = scene
    torch.manual_seed(0)
    model = TrajectoryLSTM(ModelConfig(model="pcg", embedding=8, hidden=16)).eval()
    idx = torch.arange(len(ws))
    proto = Protocol.parse(switch)
    with torch.inference_mode():
        a = predict_tensors(model, Tensors(ws), idx, protocol=proto)[0]
        b = predict_tensors(model, Tensors(bad), idx, protocol=proto)[0]
    assert not torch.equal(a, b)
    assert "reference-code protocol" in proto.label()


def test_anchor_switch_chains_from_true_first_future_position(scene):
    ws, _ = scene
    model = TrajectoryLSTM(ModelConfig(model="vanilla-lstm", embedding=8, hidden=16)).eval()
    t = Tensors(ws)
    idx = torch.arange(len(ws))
    with torch.inference_mode():
        free = predict_tensors(model, t, idx)[0][0]
        anch, _, b = predict_tensors(model, t, idx, protocol=Protocol(anchor_first_future=True))
    anch = anch[0]
    tg = b["is_target"]
    O = ws.obs_len
    # same displacements, shifted by the error of the first step
    shift = (b["positions"][:, O] - free[:, :, 0])[tg]
    assert torch.allclose(anch[:, :, 0][tg], free[:, :, 0][tg])
    assert torch.allclose(anch[:, :, 1:][tg], free[:, :, 1:][tg] + shift[:, None], atol=1e-5)


def test_switches_need_future_and_parse():
    model = TrajectoryLSTM(ModelConfig(model="pcg", embedding=8, hidden=16)).eval()
    x = torch.zeros(1, 6, 2, 2)
    with pytest.raises(ValueError, match="true future"):
        rollout(model, x, x, torch.ones(1, 6, 2, dtype=torch.bool), torch.zeros(1, 2), pred_len=6, dt=0.5,
                protocol=Protocol(true_vehicle_future=True))
    assert Protocol.parse("leak-free") == Protocol()
    assert Protocol.parse("acd") == Protocol(True, True, True)
    assert Protocol.parse("c").label() == "reference-code protocol (c)"
    with pytest.raises(ValueError, match="acd"):
        Protocol.parse("b")


def test_deterministic_and_seeded(scene):
    ws, _ = scene
    model = TrajectoryLSTM(ModelConfig(model="pcg", embedding=8, hidden=16)).eval()
    t = Tensors(ws)
    idx = torch.arange(len(ws))
    with torch.inference_mode():
        a = predict_tensors(model, t, idx)[0]
        b = predict_tensors(model, t, idx)[0]
        s1 = predict_tensors(model, t, idx, n_samples=3, generator=torch.Generator().manual_seed(7))[0]
        s2 = predict_tensors(model, t, idx, n_samples=3, generator=torch.Generator().manual_seed(7))[0]
    assert torch.equal(a, b) and torch.equal(s1, s2) and not torch.equal(s1[0], s1[1])


def test_rollout_covariance_grows_and_only_pedestrians_present_at_t0():
    ws = build_windows(entering_and_leaving())
    t = Tensors(ws)
    model = TrajectoryLSTM(ModelConfig(model="pcg", embedding=8, hidden=16)).eval()
    with torch.inference_mode():
        mean, cov, b = predict_tensors(model, t, torch.arange(len(ws)))
    O = ws.obs_len
    rolled = b["present"][:, O - 1] & (b["agent_class"] == 0)
    assert torch.all(mean[0][~rolled] == 0)
    var = cov[0][rolled][..., 0, 0]  # (N, P)
    assert torch.all(var[:, 1:] >= var[:, :-1])


def test_history_velocities_are_causal_and_match_the_data_layer_where_known():
    ws = build_windows(entering_and_leaving())
    pos, pres = torch.from_numpy(ws.positions), torch.from_numpy(ws.present)
    v = backward_velocities(pos, pres, ws.dt)
    ref = torch.from_numpy(ws.velocities)
    known = velocity_known(pres)
    # where the previous frame is in the window the values are the recording's backward differences
    assert torch.allclose(v[known], ref[known], atol=1e-4)
    # unknown: the window's first frame and an agent's first frame inside it; never a forward difference
    assert torch.all(v[~known] == 0)
    assert not known[:, 0].any()
    # corrupting every frame after t leaves the velocities at <= t unchanged
    for t in range(1, ws.seq_len - 1):
        bad = pos.clone()
        bad[:, t + 1 :] += 1000.0
        assert torch.equal(backward_velocities(bad, pres, ws.dt)[:, : t + 1], v[:, : t + 1])


def test_sample_scale_scales_only_the_coherent_noise(scene):
    ws, _ = scene
    torch.manual_seed(1)
    model = TrajectoryLSTM(ModelConfig(model="pcg", embedding=8, hidden=16)).eval()
    t = Tensors(ws)
    idx = torch.arange(len(ws))

    def run(scale, sampling="coherent", n=4):
        model.config.sample_scale = scale
        with torch.inference_mode():
            return predict_tensors(model, t, idx, n_samples=n, generator=torch.Generator().manual_seed(3),
                                   sampling=sampling)

    det_mean, det_cov, _ = run(1.0, n=0)
    zero_mean, zero_cov, _ = run(0.0)
    # scale 0: every sample is the mean rollout (same feedback, same grids) and its covariance the
    # calibrated one of the mean rollout (sample_scale never enters the covariance)
    for s in range(zero_mean.shape[0]):
        assert torch.allclose(zero_mean[s], det_mean[0], atol=1e-6)
    assert torch.allclose(zero_cov, det_cov.expand_as(zero_cov), atol=1e-7)
    one = run(1.0)[0]
    half = run(0.5)[0]
    d1 = (one - det_mean).norm(dim=-1).mean()
    dh = (half - det_mean).norm(dim=-1).mean()
    assert 0 < dh < d1  # smaller noise, closer to the mean
    # independent sampling is the paper's and ignores sample_scale
    assert torch.equal(run(0.5, "independent")[0], run(1.0, "independent")[0])
    model.config.sample_scale = 1.0


def test_sample_scale_is_validated():
    with pytest.raises(ValueError, match="sample_scale"):
        ModelConfig(sample_scale=-0.1)
    with pytest.raises(ValueError, match="sample_scale"):
        ModelConfig(sample_scale=float("nan"))
