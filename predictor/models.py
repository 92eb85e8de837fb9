"""The learned models: Polar Collision Grid LSTMs (P-, V-, PV-CollisionGrid), Vanilla LSTM and
Social LSTM (with and without the TTC neighbour filter), and the bivariate Gaussian NLL.

Every model is one :class:`TrajectoryLSTM`: per step an agent's input is its displacement over the
last frame (metres per frame) embedded by Linear 64 + ReLU, concatenated with the embedded
interaction features of the variant, fed to an LSTM cell (hidden 128), and a linear head gives
the bivariate Gaussian (mu_x, mu_y, sigma_x, sigma_y, rho) of the next displacement.

Agents are (batch, slot) pairs processed together; an agent's LSTM state only advances on frames
where it is present, so agents that appeared late start from a zero state (no padding inputs).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import torch
from torch import nn

from .interaction import N_SECTORS, PED_GRID, VEH_GRID, GridSpec, interaction_mask, pairwise_ttc

#: model names of the command line, in table order.
LEARNED_MODELS = ("vanilla-lstm", "social-lstm", "social-lstm-ttc", "p-cg", "v-cg", "pcg")
MODEL_LABELS = {
    "linear": "Linear regression",
    "constant-velocity": "Constant velocity",
    "least-squares": "Least-squares map (diagnostic)",
    "vanilla-lstm": "Vanilla LSTM",
    "social-lstm": "Social LSTM",
    "social-lstm-ttc": "Social LSTM + TTC filter",
    "p-cg": "P-CollisionGrid",
    "v-cg": "V-CollisionGrid",
    "pcg": "PV-CollisionGrid",
}


@dataclass
class ModelConfig:
    """Architecture of a :class:`TrajectoryLSTM` (stored in checkpoints).

    Attributes:
        model: one of :data:`LEARNED_MODELS` ("pcg" is PV-CollisionGrid).
        embedding: width of every input embedding (paper: 64).
        hidden: LSTM hidden size (paper: 128).
        social_cells: Social LSTM grid cells per side (cells = social_cells ** 2).
        social_size: Social LSTM neighbourhood side in metres, a square centred on the agent,
            axis-aligned with the world frame as in Alahi et al. 2016.
        variance_scale: (pred_len,) factors on the predicted position covariance per horizon
            step, fitted on the validation split after training (1 = unscaled).
        sample_scale: factor on the noise of the coherent sampled rollout (best-of-N), fitted on
            the validation split for best-of-20 joint ADE after training (1 = the model's own
            calibrated position Gaussians; 0 = every sample is the mean rollout). It changes
            neither the mean rollout, nor the returned covariance, nor independent sampling.
            Checkpoints written before it existed load with 1.0.
    """

    model: str = "pcg"
    embedding: int = 64
    hidden: int = 128
    social_cells: int = 4
    social_size: float = 4.0
    n_sectors: int = N_SECTORS
    ped_ttc_threshold: float = PED_GRID.ttc_threshold
    ped_d_min: float = PED_GRID.d_min
    veh_ttc_threshold: float = VEH_GRID.ttc_threshold
    veh_d_min: float = VEH_GRID.d_min
    variance_scale: list = field(default_factory=lambda: [1.0] * 6)
    sample_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.model not in LEARNED_MODELS:
            raise ValueError(f"unknown learned model {self.model!r}; expected one of {', '.join(LEARNED_MODELS)}")
        s = self.sample_scale
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or s < 0:
            raise ValueError(f"model config field 'sample_scale' must be a finite number >= 0, got {s!r}")
        self.sample_scale = float(s)

    @property
    def uses_ped_grid(self) -> bool:
        return self.model in ("pcg", "p-cg")

    @property
    def uses_veh_grid(self) -> bool:
        return self.model in ("pcg", "v-cg")

    @property
    def social(self) -> bool:
        return self.model.startswith("social")

    def ped_spec(self, ignore_overlapping: bool = False) -> GridSpec:
        return GridSpec(self.ped_ttc_threshold, self.ped_d_min, self.n_sectors, ignore_overlapping=ignore_overlapping)

    def veh_spec(self, ignore_overlapping: bool = False) -> GridSpec:
        return GridSpec(self.veh_ttc_threshold, self.veh_d_min, self.n_sectors, ignore_overlapping=ignore_overlapping)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown model config keys {sorted(unknown)}")
        return cls(**d)


class TrajectoryLSTM(nn.Module):
    """One LSTM per agent with optional interaction inputs (see module docstring)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        E, H = config.embedding, config.hidden
        self.disp_embed = nn.Linear(2, E)
        width = E
        if config.uses_ped_grid:
            self.ped_embed = nn.Linear(config.n_sectors, E)
            width += E
        if config.uses_veh_grid:
            self.veh_embed = nn.Linear(config.n_sectors, E)
            width += E
        if config.social:
            self.social_embed = nn.Linear(config.social_cells**2 * H, E)
            width += E
        self.cell = nn.LSTMCell(width, H)
        self.head = nn.Linear(H, 5)

    # ------------------------------------------------------------------ pieces
    def initial_state(self, batch_shape: tuple[int, ...], device=None) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(*batch_shape, self.config.hidden, device=device)
        return z, z.clone()

    def social_tensor(
        self, h: torch.Tensor, positions: torch.Tensor, velocities: torch.Tensor, neighbours: torch.Tensor,
        rows: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Social pooling of neighbours' hidden states on a square grid around each agent.

        Args:
            h: (B, M, H) hidden states.
            positions: (B, M, 2) metres; velocities: (B, M, 2) m/s (for the TTC filter).
            neighbours: (B, M) bool, agents whose hidden state may be pooled.
            rows: optional (B, M) bool, the agents whose pooled tensor is wanted (the rest is not
                computed).

        Returns:
            (B, M, cells * H): per cell, the sum of the hidden states of the neighbours inside it;
            with ``rows``, (n_rows, cells * H) for the selected agents in row-major order (the
            same values).
        """
        cfg = self.config
        G = cfg.social_cells
        rel = positions.unsqueeze(-3) - positions.unsqueeze(-2)  # [b, i, j] = X_j - X_i
        cell = torch.floor((rel + cfg.social_size / 2) / (cfg.social_size / G)).long()  # (B, M, M, 2)
        inside = ((cell >= 0) & (cell < G)).all(-1)
        M = positions.shape[-2]
        eye = torch.eye(M, dtype=torch.bool, device=positions.device)
        ok = inside & neighbours.unsqueeze(-2) & ~eye
        if cfg.model == "social-lstm-ttc":
            ttc = pairwise_ttc(positions, velocities, cfg.ped_d_min)
            ok = ok & interaction_mask(ttc, cfg.ped_spec())
        C = G * G
        idx = (cell[..., 0] * G + cell[..., 1]).clamp(0, C - 1)
        B, H = h.shape[0], h.shape[-1]
        if rows is not None:
            ok = ok & rows.unsqueeze(-1)
        b, i, j = ok.nonzero(as_tuple=True)  # only real neighbour pairs: sparse in practice
        if rows is None:
            out_row, n_out = b * M + i, B * M
        else:
            rank = rows.reshape(-1).cumsum(0) - 1  # position of each selected agent among the rows
            out_row, n_out = rank[b * M + i], int(rows.sum())
        pooled = torch.zeros(n_out * C, H, dtype=h.dtype, device=h.device)
        pooled = pooled.index_add(0, out_row * C + idx[b, i, j], h[b, j])
        return pooled.view(B, M, C * H) if rows is None else pooled.view(n_out, C * H)

    def step(
        self,
        state: tuple[torch.Tensor, torch.Tensor],
        disp: torch.Tensor,
        ped_grid: torch.Tensor | None,
        veh_grid: torch.Tensor | None,
        positions: torch.Tensor,
        velocities: torch.Tensor,
        active: torch.Tensor,
        neighbours: torch.Tensor,
        active_index: torch.Tensor | None = None,
        grids_per_active: bool = False,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """One frame for all agents.

        Args:
            state: (h, c), each (B, M, hidden).
            disp: (B, M, 2) metres, displacement over the frame just ended.
            ped_grid, veh_grid: (B, M, n_sectors) seconds (None if unused).
            positions, velocities: (B, M, 2) current states (Social LSTM pooling).
            active: (B, M) bool, agents whose state advances.
            neighbours: (B, M) bool, agents whose hidden states may be pooled (Social LSTM).
            active_index: optional ``active.reshape(-1).nonzero().squeeze(1)``, precomputed
                (the rollout passes it: its active set does not change over the horizon).
            grids_per_active: the grids are given only for the active agents, (n_active,
                n_sectors) in the order of ``active_index``, instead of (B, M, n_sectors).

        Returns:
            (params (B, M, 5) raw Gaussian parameters of the next displacement, new state).
        """
        cfg = self.config
        h, c = state
        B, M = disp.shape[:2]
        H = cfg.hidden
        # only active agents go through the network (padding and vehicles cost nothing)
        idx = active.reshape(-1).nonzero().squeeze(1) if active_index is None else active_index
        parts = [torch.relu(self.disp_embed(disp.reshape(B * M, 2)[idx]))]
        if cfg.uses_ped_grid:
            g = ped_grid if grids_per_active else ped_grid.reshape(B * M, -1)[idx]
            parts.append(torch.relu(self.ped_embed(g / cfg.ped_ttc_threshold)))
        if cfg.uses_veh_grid:
            g = veh_grid if grids_per_active else veh_grid.reshape(B * M, -1)[idx]
            parts.append(torch.relu(self.veh_embed(g / cfg.veh_ttc_threshold)))
        if cfg.social:
            # (n_active, cells * H)
            soc = self.social_tensor(h, positions, velocities, neighbours & active, rows=active)
            parts.append(torch.relu(self.social_embed(soc)))
        x = torch.cat(parts, -1)
        hf, cf = h.reshape(B * M, H), c.reshape(B * M, H)
        h_new, c_new = self.cell(x, (hf[idx], cf[idx]))
        h = hf.index_copy(0, idx, h_new).reshape(B, M, H)
        c = cf.index_copy(0, idx, c_new).reshape(B, M, H)
        return self.head(h), (h, c)

    def forward(
        self,
        disp: torch.Tensor,
        ped_grid: torch.Tensor | None,
        veh_grid: torch.Tensor | None,
        positions: torch.Tensor,
        velocities: torch.Tensor,
        active: torch.Tensor,
    ) -> torch.Tensor:
        """Teacher-forced pass over a sequence.

        Args:
            disp: (B, T, M, 2) metres per frame; ped_grid, veh_grid: (B, T, M, n_sectors);
            positions, velocities: (B, T, M, 2); active: (B, T, M) bool.

        Returns:
            (B, T, M, 5) raw parameters; entry t predicts the displacement of frame t+1.
        """
        B, T, M = disp.shape[:3]
        state = self.initial_state((B, M), disp.device)
        out = []
        for t in range(T):
            p, state = self.step(
                state,
                disp[:, t],
                None if ped_grid is None else ped_grid[:, t],
                None if veh_grid is None else veh_grid[:, t],
                positions[:, t],
                velocities[:, t],
                active[:, t],
                active[:, t],
            )
            out.append(p)
        return torch.stack(out, 1)


# ---------------------------------------------------------------------- bivariate Gaussian
def gaussian_params(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Split raw head outputs (..., 5) into mu_x, mu_y, sigma_x > 0, sigma_y > 0, rho in (-1, 1)."""
    mx, my = raw[..., 0], raw[..., 1]
    sx = torch.exp(raw[..., 2].clamp(-8.0, 6.0))
    sy = torch.exp(raw[..., 3].clamp(-8.0, 6.0))
    rho = torch.tanh(raw[..., 4]) * 0.999
    return mx, my, sx, sy, rho


def gaussian_cov(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean (..., 2) and covariance (..., 2, 2) of raw head outputs (..., 5)."""
    mx, my, sx, sy, rho = gaussian_params(raw)
    cxy = rho * sx * sy
    cov = torch.stack([sx * sx, cxy, cxy, sy * sy], -1).unflatten(-1, (2, 2))
    return raw[..., :2], cov


def bivariate_nll(raw: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Negative log-likelihood (nats) of ``target`` (..., 2) under raw parameters (..., 5), elementwise (...)."""
    mx, my, sx, sy, rho = gaussian_params(raw)
    zx = (target[..., 0] - mx) / sx
    zy = (target[..., 1] - my) / sy
    one_m = 1.0 - rho * rho
    z = (zx * zx + zy * zy - 2.0 * rho * zx * zy) / one_m
    return 0.5 * z + torch.log(2.0 * math.pi * sx * sy * torch.sqrt(one_m))


def sample_gaussian(raw: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """One sample (..., 2) from raw parameters (..., 5)."""
    mx, my, sx, sy, rho = gaussian_params(raw)
    # drawn on the CPU: device-independent
    e1 = torch.randn(mx.shape, generator=generator, dtype=mx.dtype).to(mx.device)
    e2 = torch.randn(mx.shape, generator=generator, dtype=mx.dtype).to(mx.device)
    x = mx + sx * e1
    y = my + sy * (rho * e1 + torch.sqrt(1.0 - rho * rho) * e2)
    return torch.stack([x, y], -1)


def position_nll(mean: torch.Tensor, cov: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """NLL (nats) of positions x (..., 2) under N(mean (..., 2), cov (..., 2, 2)), elementwise (...)."""
    d = x - mean
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    det = (a * c - b * b).clamp(min=1e-12)
    m2 = (c * d[..., 0] ** 2 - 2 * b * d[..., 0] * d[..., 1] + a * d[..., 1] ** 2) / det
    return 0.5 * m2 + 0.5 * torch.log(det) + math.log(2 * math.pi)
