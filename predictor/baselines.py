"""Baselines without learning: linear regression and constant velocity (deterministic, noisy).

All take observed tracks and return the same shapes as :func:`predictor.rollout.rollout`:
(S, B, M, P, 2) positions for every pedestrian present at the last observed frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch


def linear_regression(
    positions: torch.Tensor, present: torch.Tensor, agent_class: torch.Tensor, *, pred_len: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Least-squares line per coordinate over each agent's observed frames, extrapolated.

    Args:
        positions: (B, O, M, 2) metres; present: (B, O, M) bool; agent_class: (B, M).

    Returns:
        (mean (1, B, M, P, 2), rolled (B, M)). An agent observed in one frame stays put.
    """
    B, O, M = present.shape
    w = present.to(positions.dtype)  # (B, O, M)
    t = torch.arange(O, dtype=positions.dtype).view(1, O, 1)
    n = w.sum(1).clamp(min=1.0)
    tm = (w * t).sum(1) / n  # (B, M)
    pm = (w.unsqueeze(-1) * positions).sum(1) / n.unsqueeze(-1)  # (B, M, 2)
    dtc = (t - tm.unsqueeze(1)) * w  # (B, O, M)
    var = (dtc * (t - tm.unsqueeze(1))).sum(1)  # (B, M)
    cov = (dtc.unsqueeze(-1) * (positions - pm.unsqueeze(1))).sum(1)  # (B, M, 2)
    slope = torch.where(var.unsqueeze(-1) > 1e-9, cov / var.clamp(min=1e-9).unsqueeze(-1), torch.zeros_like(cov))
    tf = torch.arange(O, O + pred_len, dtype=positions.dtype).view(1, 1, pred_len, 1)
    mean = pm.unsqueeze(2) + slope.unsqueeze(2) * (tf - tm.view(B, M, 1, 1))
    rolled = present[:, -1] & (agent_class.long() == 0)
    mean = torch.where(rolled.view(B, M, 1, 1), mean, torch.zeros_like(mean))
    return mean.unsqueeze(0), rolled


@dataclass
class ConstantVelocityConfig:
    """Constant velocity from the last observed velocity; noisy variant samples per rollout a
    heading offset ~ N(0, heading_std) radians and a speed factor ~ N(1, speed_std), constant
    over the horizon. The noise levels are fitted on the validation split (``train`` command)."""

    heading_std: float = 0.0
    speed_std: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def constant_velocity(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    present: torch.Tensor,
    agent_class: torch.Tensor,
    *,
    pred_len: int,
    dt: float,
    n_samples: int = 0,
    config: ConstantVelocityConfig | None = None,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Constant-velocity forecasts.

    Args:
        positions, velocities: (B, O, M, 2) observed; present: (B, O, M); agent_class: (B, M).
        n_samples: 0 for the deterministic forecast, else the number of noisy samples.

    Returns:
        (mean (S, B, M, P, 2), cov (S, B, M, P, 2, 2) or zeros, rolled (B, M)). The covariance is
        the linearised spread of the noise around the deterministic path (zero without noise).
    """
    if config is None:  # the noiseless default
        config = ConstantVelocityConfig()
    B, O, M = present.shape
    S = max(1, n_samples)
    p0, v0 = positions[:, -1], velocities[:, -1]  # (B, M, 2)
    steps = torch.arange(1, pred_len + 1, dtype=positions.dtype).view(1, 1, 1, pred_len, 1) * dt
    if n_samples and (config.heading_std > 0 or config.speed_std > 0):
        th = torch.randn((S, B, M), generator=generator, dtype=positions.dtype) * config.heading_std
        sf = 1.0 + torch.randn((S, B, M), generator=generator, dtype=positions.dtype) * config.speed_std
        c, s = torch.cos(th), torch.sin(th)
        vx = sf * (c * v0[..., 0] - s * v0[..., 1])
        vy = sf * (s * v0[..., 0] + c * v0[..., 1])
        v = torch.stack([vx, vy], -1)
    else:
        v = v0.unsqueeze(0).expand(S, B, M, 2)
    mean = p0.view(1, B, M, 1, 2) + v.unsqueeze(3) * steps
    rolled = present[:, -1] & (agent_class.long() == 0)
    mean = torch.where(rolled.view(1, B, M, 1, 1), mean, torch.zeros_like(mean))
    # linearised covariance: along-track (speed_std |d|)^2, cross-track (heading_std |d|)^2
    d = v0.view(1, B, M, 1, 2) * steps  # (1, B, M, P, 2)
    L = d.norm(dim=-1).clamp(min=1e-6)
    u = d / L.unsqueeze(-1)
    n = torch.stack([-u[..., 1], u[..., 0]], -1)
    var_a = (config.speed_std * L) ** 2 + 1e-6
    var_c = (config.heading_std * L) ** 2 + 1e-6
    cov = (var_a[..., None, None] * u.unsqueeze(-1) * u.unsqueeze(-2)
           + var_c[..., None, None] * n.unsqueeze(-1) * n.unsqueeze(-2))
    cov = torch.where(rolled.view(1, B, M, 1, 1, 1), cov, torch.zeros_like(cov)).expand(S, B, M, pred_len, 2, 2)
    return mean, cov, rolled


# ---------------------------------------------------------------------- least-squares map
def displacement_features(velocities: torch.Tensor, dt: float) -> torch.Tensor:
    """The observed displacements of every agent as one feature row: (B, O, M, 2) m/s -> (B, M, 2 (O-1)) metres.

    Frames 1..O-1 of the history (frame 0 has no known velocity); unknown displacements are 0."""
    d = velocities[:, 1:] * dt  # (B, O-1, M, 2)
    return d.transpose(1, 2).reshape(d.shape[0], d.shape[2], -1)


def least_squares_map(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    present: torch.Tensor,
    agent_class: torch.Tensor,
    weights: torch.Tensor,
    bias: torch.Tensor,
    *,
    pred_len: int,
    dt: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """A linear map from an agent's observed displacements to its future ones (a diagnostic baseline).

    The future displacement vector (2 pred_len) is ``features @ weights + bias`` with
    :func:`displacement_features`; positions are the last observed position plus their running sum.

    Args:
        positions, velocities: (B, O, M, 2); present: (B, O, M); agent_class: (B, M).
        weights: (2 (O-1), 2 pred_len); bias: (2 pred_len,).

    Returns:
        (mean (1, B, M, P, 2), rolled (B, M)).
    """
    x = displacement_features(velocities, dt)
    d = (x @ weights.to(x.dtype) + bias.to(x.dtype)).view(*x.shape[:2], pred_len, 2)
    mean = positions[:, -1].unsqueeze(2) + d.cumsum(2)
    rolled = present[:, -1] & (agent_class.long() == 0)
    mean = torch.where(rolled.view(*rolled.shape, 1, 1), mean, torch.zeros_like(mean))
    return mean.unsqueeze(0), rolled


def fit_least_squares_map(features: torch.Tensor, targets: torch.Tensor,
                          ridge: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """Ordinary least squares with an intercept (a tiny ridge term only for numerical safety).

    Args:
        features: (N, F) observed displacements (metres); targets: (N, 2 P) future displacements (metres).

    Returns:
        (weights (F, 2 P), bias (2 P,)), float32.
    """
    x = torch.cat([features.double(), torch.ones(features.shape[0], 1, dtype=torch.float64)], 1)
    y = targets.double()
    gram = x.T @ x + ridge * torch.eye(x.shape[1], dtype=torch.float64) * x.shape[0]
    coef = torch.linalg.solve(gram, x.T @ y)
    return coef[:-1].float(), coef[-1].float()
