"""Every model trains for a few steps on a synthetic recording and its loss falls; the Gaussian
head and NLL against hand-computed values; the baselines against their definitions."""

from __future__ import annotations

import math

import pytest
import torch

from predictor.baselines import ConstantVelocityConfig, constant_velocity, linear_regression
from predictor.data import build_windows
from predictor.data.synthetic import random_plaza, straight_walkers
from predictor.models import (
    LEARNED_MODELS,
    ModelConfig,
    TrajectoryLSTM,
    bivariate_nll,
    gaussian_cov,
    position_nll,
    sample_gaussian,
)
from predictor.train import Tensors, training_loss


@pytest.fixture(scope="module")
def plaza():
    return Tensors(build_windows(random_plaza(40, pedestrians=10, seed=3)))


@pytest.mark.parametrize("name", LEARNED_MODELS)
@pytest.mark.parametrize("loss", ["rollout", "teacher-forcing"])
def test_loss_falls(plaza, name, loss):
    torch.manual_seed(0)
    model = TrajectoryLSTM(ModelConfig(model=name, embedding=16, hidden=32))
    opt = torch.optim.RMSprop(model.parameters(), lr=3e-3)
    b = plaza.batch(torch.arange(min(8, len(plaza))))
    first = float(training_loss(model, b, plaza.dt, plaza.obs_len, loss).detach())
    for _ in range(25):
        l = training_loss(model, b, plaza.dt, plaza.obs_len, loss)
        opt.zero_grad()
        l.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
    last = float(training_loss(model, b, plaza.dt, plaza.obs_len, loss).detach())
    assert math.isfinite(last) and last < first - 0.5


def test_model_inputs_match_variant():
    assert set(n for n, _ in TrajectoryLSTM(ModelConfig("vanilla-lstm")).named_children()) == {
        "disp_embed", "cell", "head"
    }
    assert (hasattr(TrajectoryLSTM(ModelConfig("pcg")), "veh_embed")
            and hasattr(TrajectoryLSTM(ModelConfig("pcg")), "ped_embed"))
    assert not hasattr(TrajectoryLSTM(ModelConfig("p-cg")), "veh_embed")
    assert not hasattr(TrajectoryLSTM(ModelConfig("v-cg")), "ped_embed")
    m = TrajectoryLSTM(ModelConfig("social-lstm"))
    assert m.social_embed.in_features == 16 * 128  # 4 x 4 cells of 128-d hidden states
    with pytest.raises(ValueError, match="unknown learned model"):
        ModelConfig("transformer")


def test_social_pooling_sums_hidden_states_per_cell():
    m = TrajectoryLSTM(ModelConfig("social-lstm", hidden=2))
    h = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [5.0, 5.0], [2.0, 2.0]]])
    # agent 0 at origin; 1 and 3 in the same cell (+0.5, +0.5) and (+0.7, +0.2); 2 out of range
    p = torch.tensor([[[0.0, 0.0], [0.5, 0.5], [9.0, 0.0], [0.7, 0.2]]])
    pooled = m.social_tensor(h, p, torch.zeros_like(p), torch.ones(1, 4, dtype=torch.bool)).view(1, 4, 16, 2)
    cell = 2 * 4 + 2  # floor((0.5 + 2) / 1) = 2 on both axes
    assert pooled[0, 0, cell].tolist() == [2.0, 3.0]
    assert pooled[0, 0].sum() == 5.0


def test_social_ttc_filter_drops_non_interacting():
    m = TrajectoryLSTM(ModelConfig("social-lstm-ttc", hidden=1))
    h = torch.ones(1, 2, 1)
    p = torch.tensor([[[0.0, 0.0], [1.5, 0.0]]])
    away = torch.tensor([[[-1.0, 0.0], [1.0, 0.0]]])  # diverging: no collision
    toward = torch.tensor([[[1.0, 0.0], [-1.0, 0.0]]])
    nb = torch.ones(1, 2, dtype=torch.bool)
    assert m.social_tensor(h, p, away, nb).sum() == 0
    assert m.social_tensor(h, p, toward, nb).sum() == 2


def test_bivariate_nll_hand_computed():
    raw = torch.tensor([0.0, 0.0, math.log(2.0), math.log(0.5), 0.0])  # sx 2, sy 0.5, rho 0
    x = torch.tensor([2.0, 0.5])
    want = 0.5 * (1 + 1) + math.log(2 * math.pi * 2.0 * 0.5)
    assert float(bivariate_nll(raw, x)) == pytest.approx(want, rel=1e-5)
    mean, cov = gaussian_cov(raw)
    assert float(position_nll(mean, cov, x)) == pytest.approx(want, rel=1e-5)


def test_sampling_matches_covariance():
    raw = torch.tensor([1.0, -1.0, math.log(0.3), math.log(0.6), math.atanh(0.5 / 0.999)]).expand(20000, 5)
    s = sample_gaussian(raw, torch.Generator().manual_seed(0))
    _, cov = gaussian_cov(raw[0])
    assert torch.allclose(s.mean(0), torch.tensor([1.0, -1.0]), atol=0.02)
    assert torch.allclose(torch.cov(s.T), cov, atol=0.01)


def _obs(rec_fn=straight_walkers):
    ws = build_windows(rec_fn())
    t = Tensors(ws)
    b = t.batch(torch.arange(2))
    O = ws.obs_len
    return b, O, ws


def test_constant_velocity_on_straight_walkers():
    b, O, ws = _obs()
    mean, cov, rolled = constant_velocity(b["positions"][:, :O], b["velocities"][:, :O], b["present"][:, :O],
                                          b["agent_class"], pred_len=ws.pred_len, dt=ws.dt)
    true = b["positions"][:, O:].transpose(1, 2)
    assert torch.allclose(mean[0][rolled], true[rolled], atol=1e-4)
    assert float(cov.abs().max()) < 1e-5  # no noise -> (numerically) zero covariance
    noisy, _, _ = constant_velocity(
        b["positions"][:, :O], b["velocities"][:, :O], b["present"][:, :O], b["agent_class"], pred_len=ws.pred_len,
        dt=ws.dt, n_samples=5, config=ConstantVelocityConfig(0.2, 0.1), generator=torch.Generator().manual_seed(0),
    )
    assert noisy.shape[0] == 5 and not torch.allclose(noisy[0], noisy[1])
    # the noise turns and scales the velocity, the start point is the last observation
    step0 = noisy[:, :, :, 0] - b["positions"][:, O - 1]  # (S, B, M, 2)
    speed = step0.norm(dim=-1)[:, rolled] / ws.dt
    assert 0.7 < float(speed.mean() / b["velocities"][:, O - 1][rolled].norm(dim=-1).mean()) < 1.3


def test_linear_regression_exact_on_lines_and_handles_partial_presence():
    b, O, ws = _obs()
    mean, rolled = linear_regression(b["positions"][:, :O], b["present"][:, :O], b["agent_class"], pred_len=ws.pred_len)
    true = b["positions"][:, O:].transpose(1, 2)
    assert torch.allclose(mean[0][rolled], true[rolled], atol=1e-4)
    p = torch.zeros(1, 6, 1, 2)
    p[0, 3:, 0, 0] = torch.tensor([0.0, 1.0, 2.0])  # present only for the last 3 frames
    pres = torch.zeros(1, 6, 1, dtype=torch.bool)
    pres[0, 3:] = True
    m, _ = linear_regression(p, pres, torch.zeros(1, 1, dtype=torch.long), pred_len=2)
    assert m[0, 0, 0, :, 0].tolist() == pytest.approx([3.0, 4.0])


def test_social_pooling_matches_dense_reference(rng):
    m = TrajectoryLSTM(ModelConfig("social-lstm", hidden=6))
    B, M = 3, 9
    h = torch.from_numpy(rng.normal(size=(B, M, 6))).float()
    p = torch.from_numpy(rng.uniform(-3, 3, (B, M, 2))).float()
    nb = torch.from_numpy(rng.random((B, M)) < 0.8)
    got = m.social_tensor(h, p, torch.zeros_like(p), nb)
    # dense one-hot formulation
    rel = p.unsqueeze(-3) - p.unsqueeze(-2)
    cell = torch.floor((rel + 2.0) / 1.0).long()
    ok = ((cell >= 0) & (cell < 4)).all(-1) & nb.unsqueeze(-2) & ~torch.eye(M, dtype=torch.bool)
    onehot = torch.nn.functional.one_hot((cell[..., 0] * 4 + cell[..., 1]).clamp(0, 15), 16).float() * ok.unsqueeze(-1)
    want = torch.einsum("bijc,bjh->bich", onehot, h).reshape(B, M, -1)
    assert torch.allclose(got, want, atol=1e-6)
