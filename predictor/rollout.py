"""Leak-free multi-step rollout of a learned model over the prediction horizon.

Protocol (the paper's text, our default): the model observes ``obs_len`` frames; every
pedestrian present at the last observed frame is rolled out jointly. Each future step feeds the
model's own previous output back (the mean, or a sample for best-of-N). The interaction inputs at
future steps come from the other pedestrians' *predicted* states and from vehicles (and cyclists)
extrapolated at constant velocity from their last observed state; agents absent at the last
observed frame are unknown in the future. The true future is never read.

Three switches reproduce the reference code's behaviour ("reference-code protocol"); each one
reads information that a forecaster cannot have, so they are for measurement only:

(a) ``anchor_first_future``: from the second predicted step on, positions are chained from the
    *true* position of the first future frame;
(c) ``ignore_overlapping``: agents already within d_min get no grid entry instead of TTC = 0
    (this one is not a leak, but differs from the paper's text);
(d) ``true_vehicle_future``: the vehicle grid uses the vehicles' true future states.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .data.recording import is_vehicle
from .history import history_velocities, velocity_known
from .interaction import collision_grids, row_grids
from .models import TrajectoryLSTM, gaussian_cov, sample_gaussian


@dataclass(frozen=True)
class Protocol:
    """Rollout switches; all False is the leak-free protocol of the paper's text."""

    anchor_first_future: bool = False
    ignore_overlapping: bool = False
    true_vehicle_future: bool = False

    @property
    def reads_future(self) -> bool:
        return self.anchor_first_future or self.true_vehicle_future

    def label(self) -> str:
        on = [n for n, f in (("a", self.anchor_first_future), ("c", self.ignore_overlapping),
                             ("d", self.true_vehicle_future)) if f]
        if not on:
            return ("leak-free (own outputs fed back; future grids from predicted pedestrians and "
                    "constant-velocity vehicles)")
        return "reference-code protocol (" + ", ".join(on) + ")"

    @classmethod
    def parse(cls, text: str) -> "Protocol":
        """'' or 'leak-free' -> default; otherwise letters from 'acd', e.g. 'a', 'acd'."""
        t = text.strip().lower()
        if t in ("", "leak-free", "none"):
            return cls()
        bad = set(t) - set("acd")
        if bad:
            raise ValueError(f"unknown reference-code switches {sorted(bad)} in {text!r}; expected letters from 'acd'")
        return cls("a" in t, "c" in t, "d" in t)


def backward_velocities(positions: torch.Tensor, present: torch.Tensor, dt: float) -> torch.Tensor:
    """The history's causal velocities, (B, T, M, 2) m/s (see :func:`predictor.history.history_velocities`)."""
    return history_velocities(positions, present, dt)


def _chol2(cov: torch.Tensor, scale: torch.Tensor | float = 1.0) -> torch.Tensor:
    """Lower Cholesky factor of (..., 2, 2) covariances times ``scale``, in closed form."""
    a = cov[..., 0, 0] * scale
    b = cov[..., 1, 0] * scale
    c = cov[..., 1, 1] * scale
    l11 = torch.sqrt(a.clamp(min=1e-12))
    l21 = b / l11
    l22 = torch.sqrt((c - l21 * l21).clamp(min=1e-12))
    zero = torch.zeros_like(l11)
    return torch.stack([torch.stack([l11, zero], -1), torch.stack([l21, l22], -1)], -2)


def rollout(
    model: TrajectoryLSTM,
    positions: torch.Tensor,
    velocities: torch.Tensor,
    present: torch.Tensor,
    agent_class: torch.Tensor,
    *,
    pred_len: int,
    dt: float,
    n_samples: int = 0,
    generator: torch.Generator | None = None,
    protocol: Protocol = Protocol(),
    future: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
    obs_grids: tuple[torch.Tensor, torch.Tensor] | None = None,
    obs_raw: list | None = None,
    sampling: str = "coherent",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Forecast every pedestrian present at the last observed frame.

    Args:
        model: a :class:`TrajectoryLSTM` (call under ``torch.inference_mode()`` and ``.eval()``).
        positions: (B, O, M, 2) observed metres, 0 where absent.
        velocities: (B, O, M, 2) observed m/s, the history's causal backward differences
            (:func:`predictor.history.history_velocities`: 0 where unknown).
        present: (B, O, M) bool.
        agent_class: (B, M) int (0 ped, 1 vehicle, 2 cyclist, -1 pad).
        pred_len: future frames; dt: seconds per frame.
        n_samples: 0 for the mean rollout, else the number of sampled rollouts.
        generator: random source for sampling.
        protocol: see the module docstring; only the reference-code switches (a), (d) read ``future``.
        future: (positions (B, P, M, 2), velocities, present (B, P, M)) true future, required by
            and only passed for switches (a) and (d).
        obs_grids: precomputed observed-frame grids (each (B, O, M, n_sectors)), optional.
        obs_raw: if a list, receives the raw (B, M, 5) outputs of the observed frames (training).
        sampling: how a sampled rollout draws its steps (both feed the sample back):
            "independent" (the paper's): each step's displacement is drawn from its own predicted
            Gaussian; "coherent": one standard normal z per sampled rollout and agent, the step
            noise is (L_k - L_{k-1}) z with L_k the Cholesky factor of the accumulated (scaled)
            position covariance, so a sample's position deviation at step k is L_k z: the
            marginals are the model's position Gaussians and each sample is a smooth path. The
            coherent noise is multiplied by the model's ``sample_scale`` (fitted on validation for
            best-of-20 joint ADE; 0 makes every sample the mean rollout); independent sampling
            and the returned covariance are not scaled.

    Returns:
        (mean (S, B, M, P, 2) metres, cov (S, B, M, P, 2, 2) m^2, rolled (B, M) bool), S =
        max(1, n_samples). ``cov`` is the sum of the predicted step covariances along the path,
        times the model's validation-fitted ``variance_scale``. Entries of agents not rolled out are 0.
    """
    if protocol.reads_future and future is None:
        raise ValueError("reference-code switches (a) and (d) need the true future")
    cfg = model.config
    B, O, M = present.shape
    cls = agent_class.long()
    is_ped = cls == 0
    is_veh = is_vehicle(cls)
    ped_spec = cfg.ped_spec(protocol.ignore_overlapping)
    veh_spec = cfg.veh_spec(protocol.ignore_overlapping)
    need_grids = cfg.uses_ped_grid or cfg.uses_veh_grid
    if need_grids and obs_grids is None:
        obs_grids = collision_grids(positions, velocities, present, cls.unsqueeze(1), ped_spec, veh_spec,
                                    which=(cfg.uses_ped_grid, cfg.uses_veh_grid))
    gp = obs_grids[0] if (obs_grids is not None and cfg.uses_ped_grid) else None
    gv = obs_grids[1] if (obs_grids is not None and cfg.uses_veh_grid) else None

    # observation phase
    state = model.initial_state((B, M), positions.device)
    raw = None
    known = velocity_known(present)  # an agent's LSTM advances only on frames whose velocity is known
    for t in range(O):
        act = present[:, t] & known[:, t] & is_ped
        raw, state = model.step(
            state,
            velocities[:, t] * dt,
            None if gp is None else gp[:, t],
            None if gv is None else gv[:, t],
            positions[:, t],
            velocities[:, t],
            act,
            act,
        )
        if obs_raw is not None:
            obs_raw.append(raw)
    rolled = present[:, -1] & is_ped

    S = max(1, n_samples)

    def rep(x: torch.Tensor) -> torch.Tensor:
        return x.unsqueeze(0).expand(S, *x.shape).reshape(S * B, *x.shape[1:])

    h, c = rep(state[0]), rep(state[1])
    raw = rep(raw)
    roll = rep(rolled)
    veh_now = rep(present[:, -1] & is_veh)
    pos = rep(positions[:, -1])
    veh_p0, veh_v0 = rep(positions[:, -1]), rep(velocities[:, -1])
    cls_r = rep(cls)
    if future is not None:
        f_pos, f_vel, f_pres = (rep(x) for x in future)
    dev = positions.device
    scale = torch.as_tensor(cfg.variance_scale, dtype=positions.dtype, device=dev)
    out_pos, out_cov = [], []
    if sampling not in ("independent", "coherent"):
        raise ValueError(f"unknown sampling {sampling!r}; expected 'independent' or 'coherent'")
    cov_acc = torch.zeros(S * B, M, 2, 2, dtype=positions.dtype, device=dev)
    zero = torch.zeros_like(pos)
    zero_cov = torch.zeros_like(cov_acc)
    scale_k = [scale[min(k, len(scale) - 1)] for k in range(pred_len)]
    # loop invariants: the rolled-out set (and, leak-free, the vehicles known) never change
    r3 = roll.unsqueeze(-1)
    r4 = r3.unsqueeze(-1)
    roll_idx = roll.reshape(-1).nonzero().squeeze(1)
    roll_b = torch.div(roll_idx, M, rounding_mode="floor")  # window (row of S * B) of each rolled agent
    not_self = torch.arange(M, device=dev).unsqueeze(0) != (roll_idx - roll_b * M).unsqueeze(1)  # (R, M)
    veh_now3 = veh_now.unsqueeze(-1)
    which = (cfg.uses_ped_grid, cfg.uses_veh_grid)
    if n_samples and sampling == "coherent":
        sample_scale = float(cfg.sample_scale)
        # drawn on the CPU: device-independent
        z = torch.randn((S * B, M, 2), generator=generator, dtype=positions.dtype).to(dev)
        L_prev = torch.zeros(S * B, M, 2, 2, dtype=positions.dtype, device=dev)
    for k in range(pred_len):
        mean_d, cov_d = gaussian_cov(raw)
        if not n_samples:
            disp = mean_d
        elif sampling == "independent":
            disp = sample_gaussian(raw, generator)
        else:
            L = _chol2(cov_acc + cov_d, scale_k[k])
            disp = mean_d + sample_scale * ((L - L_prev) @ z.unsqueeze(-1)).squeeze(-1)
            L_prev = L
        base = pos
        if protocol.anchor_first_future and k == 1:
            has = f_pres[:, 0].unsqueeze(-1)
            base = torch.where(has, f_pos[:, 0], pos)
        ped_pos = base + disp
        cov_acc = cov_acc + cov_d
        if protocol.true_vehicle_future:
            vp, vv, vpres = f_pos[:, k], f_vel[:, k], f_pres[:, k] & is_vehicle(cls_r)
            vpres3 = vpres.unsqueeze(-1)
        else:
            vp, vv, vpres, vpres3 = veh_p0 + veh_v0 * (dt * (k + 1)), veh_v0, veh_now, veh_now3
        pos = torch.where(r3, ped_pos, torch.where(vpres3, vp, zero))
        vel = torch.where(r3, disp / dt, torch.where(vpres3, vv, zero))
        out_pos.append(torch.where(r3, ped_pos, zero))
        out_cov.append(torch.where(r4, cov_acc * scale_k[k], zero_cov))
        if k == pred_len - 1:
            break
        g_p = g_v = None
        if need_grids:
            # features, not a path for gradients (TTC roots are not differentiable everywhere)
            # only the rolled-out agents' rows (the only ones the model reads), against every agent
            pd, vd = pos.detach(), vel.detach()
            g_p, g_v = row_grids(
                pd.reshape(-1, 2)[roll_idx], vd.reshape(-1, 2)[roll_idx], pd[roll_b], vd[roll_b],
                (roll | vpres)[roll_b] & not_self, cls_r[roll_b], ped_spec, veh_spec, which=which,
            )
        raw, (h, c) = model.step((h, c), disp, g_p, g_v, pos, vel, roll, roll, active_index=roll_idx,
                                 grids_per_active=need_grids)
    mean = torch.stack(out_pos, 2).reshape(S, B, M, pred_len, 2)
    cov = torch.stack(out_cov, 2).reshape(S, B, M, pred_len, 2, 2)
    return mean, cov, rolled
