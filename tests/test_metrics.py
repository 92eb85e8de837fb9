"""Metrics against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from predictor.metrics import (
    SIGMA_MASS,
    agent_errors,
    collision_rates,
    gaussian_metrics,
    mahalanobis_sq,
    select,
    trajectory_metrics,
)


def straight(n=3, speed=1.0, dt=0.5, y=0.0):
    """(n, 2) points along +x from x = speed*dt."""
    x = torch.arange(1, n + 1, dtype=torch.float64) * speed * dt
    return torch.stack([x, torch.full_like(x, y)], -1)


def test_ade_fde_mhd_hand_computed():
    true = straight().view(1, 1, 3, 2)
    pred = true + torch.tensor([0.0, 1.0], dtype=torch.float64)  # offset 1 m sideways
    mask = torch.ones(1, 1, dtype=torch.bool)
    last = torch.zeros(1, 1, 2, dtype=torch.float64)
    m = trajectory_metrics(pred, true, mask, last, 0.5)
    assert m["ade"] == pytest.approx(1.0) and m["fde"] == pytest.approx(1.0)
    # paper MHD: farthest pair = first predicted (0.5, 1) to last true (1.5, 0): sqrt(1 + 1)
    assert m["mhd"] == pytest.approx(math.sqrt(2.0))
    assert m["mhd_std"] == pytest.approx(1.0)  # every point's nearest counterpart is 1 m away
    # speeds: true 1 m/s; predicted first step from (0,0) to (0.5,1): sqrt(1.25)/0.5, then 1 m/s
    se = math.sqrt(((math.sqrt(1.25) / 0.5 - 1.0) ** 2) / 3)
    assert m["se"] == pytest.approx(se)
    he = math.sqrt((math.degrees(math.atan2(1.0, 0.5)) ** 2) / 3)
    assert m["he"] == pytest.approx(he)


def test_per_window_then_over_windows():
    # window 0: two targets with errors 1 and 3 -> 2; window 1: one target with error 5 -> mean 3.5
    true = torch.zeros(2, 2, 1, 2)
    pred = torch.zeros(2, 2, 1, 2)
    pred[0, 0, 0, 0], pred[0, 1, 0, 0], pred[1, 0, 0, 0] = 1.0, 3.0, 5.0
    mask = torch.tensor([[True, True], [True, False]])
    m = trajectory_metrics(pred, true, mask, torch.zeros(2, 2, 2), 0.5)
    assert m["ade"] == pytest.approx(3.5)


def test_heading_error_wraps():
    true = torch.tensor([[[[-1.0, 0.01]]]])  # heading ~ +179.4 deg
    pred = torch.tensor([[[[-1.0, -0.01]]]])  # ~ -179.4 deg: 1.15 deg apart, not 358.9
    m = trajectory_metrics(pred, true, torch.ones(1, 1, dtype=torch.bool), torch.zeros(1, 1, 2), 1.0)
    assert m["he"] == pytest.approx(2 * math.degrees(math.atan(0.01)), rel=1e-4)


def test_selection_rules():
    true = torch.zeros(1, 2, 1, 2)
    # sample 0: agent errors (1, 4) -> mean 2.5; sample 1: (3, 0) -> 1.5 (joint pick); per agent: (1, 0)
    pred = torch.zeros(2, 1, 2, 1, 2)
    pred[0, 0, 0, 0, 0], pred[0, 0, 1, 0, 0] = 1.0, 4.0
    pred[1, 0, 0, 0, 0], pred[1, 0, 1, 0, 0] = 3.0, 0.0
    mask = torch.ones(1, 2, dtype=torch.bool)
    assert select(pred, true, mask, "joint")[0, :, 0, 0].tolist() == [3.0, 0.0]
    assert select(pred, true, mask, "per-agent")[0, :, 0, 0].tolist() == [1.0, 0.0]
    assert select(pred, true, mask, "first")[0, :, 0, 0].tolist() == [1.0, 4.0]
    with pytest.raises(ValueError, match="selection rule"):
        select(pred, true, mask, "best")
    ade, fde = agent_errors(pred, true)
    assert ade.shape == (2, 1, 2) and torch.equal(ade, fde)


def test_gaussian_metrics_hand_computed():
    mean = torch.zeros(1, 1, 4, 2)
    cov = torch.eye(2).expand(1, 1, 4, 2, 2) * 4.0  # sigma 2 m
    # distances 1, 3, 5, 7 m -> Mahalanobis radii 0.5, 1.5, 2.5, 3.5
    true = torch.tensor([[[[1.0, 0.0], [0.0, 3.0], [5.0, 0.0], [0.0, 7.0]]]])
    g = gaussian_metrics(mean, cov, true, torch.ones(1, 1, dtype=torch.bool))
    assert g["cal1"] == pytest.approx(0.25 - SIGMA_MASS[1])
    assert g["cal2"] == pytest.approx(0.50 - SIGMA_MASS[2])
    assert g["cal3"] == pytest.approx(0.75 - SIGMA_MASS[3])
    r2 = torch.tensor([0.25, 2.25, 6.25, 12.25])
    nll = (0.5 * r2 + 0.5 * math.log(16.0) + math.log(2 * math.pi)).mean()
    assert g["nll"] == pytest.approx(float(nll), rel=1e-6)
    assert float(mahalanobis_sq(mean[0, 0, 0], cov[0, 0, 0], true[0, 0, 2])) == pytest.approx(6.25)
    assert SIGMA_MASS[2] == pytest.approx(0.8647, abs=1e-4)


def test_collision_rates():
    # targets 0 and 1 meet at step 1 (0.5 m apart); target 2 passes 0.8 m from a vehicle at step 0
    pred = torch.zeros(1, 4, 2, 2)
    pred[0, 0] = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    pred[0, 1] = torch.tensor([[3.0, 0.0], [1.5, 0.0]])
    pred[0, 2] = torch.tensor([[10.0, 0.0], [12.0, 0.0]])
    mask = torch.tensor([[True, True, True, False]])
    veh = torch.zeros(1, 4, 2, 2)
    veh[0, 3] = torch.tensor([[10.8, 0.0], [20.0, 0.0]])
    vpres = torch.zeros(1, 4, 2, dtype=torch.bool)
    vpres[0, 3] = True
    c = collision_rates(pred, mask, veh, vpres)
    assert c["col_pp"] == pytest.approx(2 / 3)
    assert c["col_pv"] == pytest.approx(1 / 3)
