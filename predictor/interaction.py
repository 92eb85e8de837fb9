"""Interaction features: time to collision (paper eq. 1) and polar collision grids (eq. 2).

Everything is vectorised torch over any leading batch dimensions (batch x time x agents); there
is no Python loop over agents.

Stationary agents. The grid's sector is the counter-clockwise angle from the target's velocity
to the neighbour's velocity. A velocity slower than ``stationary_speed`` has no direction, so a
stationary agent's direction is taken to be the line of sight from the target to the neighbour.
This keeps the grid invariant to translating and rotating the scene (no world axis is used).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .data.recording import is_vehicle

#: cells of every polar collision grid (the paper's n_sector).
N_SECTORS = 8


@dataclass(frozen=True)
class GridSpec:
    """Settings of one polar collision grid.

    Attributes:
        ttc_threshold: seconds; a neighbour interacts when 0 <= TTC < ttc_threshold.
        d_min: metres; a collision is when the two agents come closer than this.
        n_sectors: angular cells.
        stationary_speed: m/s below which a velocity has no direction (see module docstring).
        ignore_overlapping: reference-code protocol (c): agents already within ``d_min`` are ignored
            instead of getting TTC = 0. Off (the paper's text) by default.
    """

    ttc_threshold: float
    d_min: float
    n_sectors: int = N_SECTORS
    stationary_speed: float = 0.05
    ignore_overlapping: bool = False


#: pedestrian-pedestrian grid (PPCG): TTC_thr 9 s, d_min 0.7 m.
PED_GRID = GridSpec(ttc_threshold=9.0, d_min=0.7)
#: pedestrian-vehicle grid (VPCG): TTC_thr 8 s, d_min 1.0 m.
VEH_GRID = GridSpec(ttc_threshold=8.0, d_min=1.0)


def time_to_collision(
    rel_pos: torch.Tensor, rel_vel: torch.Tensor, d_min: float, *, eps: float = 1e-9
) -> torch.Tensor:
    """Time until two constant-velocity agents come within ``d_min`` (paper eq. 1).

    The smallest non-negative root t of |D + V t| = d_min, with D = X_i - X_j, V = V_i - V_j.

    Args:
        rel_pos: (..., 2) metres, D = X_i - X_j.
        rel_vel: (..., 2) m/s, V = V_i - V_j.
        d_min: metres.

    Returns:
        (...,) seconds: 0 when already within ``d_min`` (|D| <= d_min); ``inf`` when there is no
        collision (relative speed ~0, negative discriminant, or both roots negative).
    """
    a = (rel_vel * rel_vel).sum(-1)
    b = 2.0 * (rel_pos * rel_vel).sum(-1)
    c = (rel_pos * rel_pos).sum(-1) - d_min * d_min
    disc = b * b - 4.0 * a * c
    moving = a > eps
    ok = moving & (disc >= 0)
    sq = torch.sqrt(torch.clamp(disc, min=0.0))
    a_safe = torch.where(moving, a, torch.ones_like(a))
    t1 = (-b - sq) / (2.0 * a_safe)  # smaller root; with c > 0 both roots share its sign
    inf = torch.full_like(a, math.inf)
    ttc = torch.where(ok & (t1 >= 0), t1, inf)
    return torch.where(c <= 0, torch.zeros_like(ttc), ttc)


def pairwise_ttc(positions: torch.Tensor, velocities: torch.Tensor, d_min: float) -> torch.Tensor:
    """TTC between every ordered pair of agents.

    Args:
        positions: (..., M, 2) metres.
        velocities: (..., M, 2) m/s.

    Returns:
        (..., M, M) seconds, entry [i, j] for target i and neighbour j (symmetric).
    """
    d = positions.unsqueeze(-2) - positions.unsqueeze(-3)  # [i, j] = X_i - X_j
    v = velocities.unsqueeze(-2) - velocities.unsqueeze(-3)
    return time_to_collision(d, v, d_min)


def relative_sector(
    positions: torch.Tensor, velocities: torch.Tensor, n_sectors: int = N_SECTORS, stationary_speed: float = 0.05
) -> torch.Tensor:
    """Sector of the angle from each target's velocity to each neighbour's velocity.

    Args:
        positions: (..., M, 2) metres (used only for stationary agents, see module docstring).
        velocities: (..., M, 2) m/s.

    Returns:
        (..., M, M) int64 in [0, n_sectors): entry [i, j] for target i, neighbour j. The angle is
        counter-clockwise in [0, 2 pi); sector k covers [k, k+1) * 2 pi / n_sectors.
    """
    los = positions.unsqueeze(-3) - positions.unsqueeze(-2)  # [i, j] = X_j - X_i
    los_ang = torch.atan2(los[..., 1], los[..., 0])
    ang = torch.atan2(velocities[..., 1], velocities[..., 0])
    moving = velocities.norm(dim=-1) >= stationary_speed
    ang_i = torch.where(moving.unsqueeze(-1), ang.unsqueeze(-1), los_ang)
    ang_j = torch.where(moving.unsqueeze(-2), ang.unsqueeze(-2), los_ang)
    rel = torch.remainder(ang_j - ang_i, 2 * math.pi)
    sector = torch.floor(rel * (n_sectors / (2 * math.pi))).long()
    return torch.clamp(sector, 0, n_sectors - 1)  # remainder can round to exactly 2 pi


def interaction_mask(ttc: torch.Tensor, spec: GridSpec) -> torch.Tensor:
    """(..., M, M) bool: neighbour j interacts with target i (0 <= TTC < threshold)."""
    m = (ttc >= 0) & (ttc < spec.ttc_threshold)
    if spec.ignore_overlapping:
        m = m & (ttc > 0)
    return m


class _PairGeometry:
    """Pairwise quantities shared by both grids: targets i (positions/velocities (..., 2)) against
    neighbours j ((..., M, 2), broadcastable): D = X_i - X_j and V = V_i - V_j per coordinate,
    |V|^2, 2 D.V, |D|^2, each (..., M). Written per coordinate so that no tensor is reduced over a
    size-2 axis (same values as :func:`time_to_collision`'s sums). For a whole scene, i is
    ``positions`` (..., M, 2) and j is ``positions.unsqueeze(-3)``."""

    def __init__(self, p_i: torch.Tensor, v_i: torch.Tensor, p_j: torch.Tensor, v_j: torch.Tensor):
        self.dx = p_i[..., 0].unsqueeze(-1) - p_j[..., 0]  # [i, j] = X_i - X_j
        self.dy = p_i[..., 1].unsqueeze(-1) - p_j[..., 1]
        wx = v_i[..., 0].unsqueeze(-1) - v_j[..., 0]
        wy = v_i[..., 1].unsqueeze(-1) - v_j[..., 1]
        self.a = wx * wx + wy * wy
        self.b = 2.0 * (self.dx * wx + self.dy * wy)
        self.dd = self.dx * self.dx + self.dy * self.dy
        self.moving = self.a > 1e-9
        self.two_a = 2.0 * torch.where(self.moving, self.a, torch.ones_like(self.a))
        self.v_i, self.v_j = v_i, v_j
        self._sectors: dict = {}

    @classmethod
    def scene(cls, positions: torch.Tensor, velocities: torch.Tensor) -> "_PairGeometry":
        """Every agent of (..., M, 2) against every agent: (..., M, M) pairs."""
        return cls(positions, velocities, positions.unsqueeze(-3), velocities.unsqueeze(-3))

    def ttc(self, d_min: float) -> torch.Tensor:
        """Same as :func:`time_to_collision` (eps 1e-9)."""
        c = self.dd - d_min * d_min
        disc = self.b * self.b - 4.0 * self.a * c
        t1 = (-self.b - torch.sqrt(torch.clamp(disc, min=0.0))) / self.two_a
        ttc = torch.where(self.moving & (disc >= 0) & (t1 >= 0), t1, math.inf)
        return torch.where(c <= 0, 0.0, ttc)

    def sector(self, n_sectors: int, stationary_speed: float) -> torch.Tensor:
        """Same as :func:`relative_sector` (the line of sight X_j - X_i is -D exactly)."""
        key = (n_sectors, stationary_speed)
        if key not in self._sectors:
            vi, vj = self.v_i, self.v_j
            los_ang = torch.atan2(-self.dy, -self.dx)
            moving_i = (vi.norm(dim=-1) >= stationary_speed).unsqueeze(-1)
            moving_j = vj.norm(dim=-1) >= stationary_speed
            ang_i = torch.where(moving_i, torch.atan2(vi[..., 1], vi[..., 0]).unsqueeze(-1), los_ang)
            ang_j = torch.where(moving_j, torch.atan2(vj[..., 1], vj[..., 0]), los_ang)
            rel = torch.remainder(ang_j - ang_i, 2 * math.pi)
            sector = torch.floor(rel * (n_sectors / (2 * math.pi))).long()
            self._sectors[key] = torch.clamp(sector, 0, n_sectors - 1)
        return self._sectors[key]


def _scene_pairs(present: torch.Tensor) -> torch.Tensor:
    """(..., M, M) bool: i and j both present and i != j."""
    M = present.shape[-1]
    not_eye = ~torch.eye(M, dtype=torch.bool, device=present.device)
    return present.unsqueeze(-1) & present.unsqueeze(-2) & not_eye


def _grid(geo: _PairGeometry, pairs: torch.Tensor, neighbour_mask: torch.Tensor, spec: GridSpec) -> torch.Tensor:
    """(..., n_sectors) grid of rows i from the pairs (..., M) allowed by ``pairs`` whose neighbour j
    is in ``neighbour_mask`` (broadcastable to the pairs)."""
    ttc = geo.ttc(spec.d_min)
    sector = geo.sector(spec.n_sectors, spec.stationary_speed)
    valid = interaction_mask(ttc, spec) & pairs & neighbour_mask
    value = torch.where(valid, spec.ttc_threshold - torch.where(valid, ttc, 0.0), 0.0)
    grid = torch.zeros(value.shape[:-1] + (spec.n_sectors,), dtype=value.dtype, device=value.device)
    # values are >= 0 and empty cells are 0, so a scatter max over sectors is the grid
    return grid.scatter_reduce(-1, sector, value, reduce="amax", include_self=True)


def _class_grids(
    geo: _PairGeometry, pairs: torch.Tensor, agent_class_j: torch.Tensor, ped_spec: GridSpec, veh_spec: GridSpec,
    which: tuple[bool, bool],
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """(ped_grid, veh_grid) by the neighbours' classes ``agent_class_j`` (broadcastable to ``pairs``):
    pedestrians for PPCG, vehicles and cyclists for VPCG; a grid not asked for in ``which`` is None."""
    gp = _grid(geo, pairs, agent_class_j == 0, ped_spec) if which[0] else None
    gv = _grid(geo, pairs, is_vehicle(agent_class_j), veh_spec) if which[1] else None
    return gp, gv


def row_grids(
    p_i: torch.Tensor,
    v_i: torch.Tensor,
    p_j: torch.Tensor,
    v_j: torch.Tensor,
    pairs: torch.Tensor,
    agent_class_j: torch.Tensor,
    ped_spec: GridSpec = PED_GRID,
    veh_spec: GridSpec = VEH_GRID,
    *,
    which: tuple[bool, bool] = (True, True),
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """Both grids of selected target agents only (the rollout needs them for the agents it rolls out).

    Args:
        p_i, v_i: (R, 2) position (m) and velocity (m/s) of each target row.
        p_j, v_j: (R, M, 2) the states of every agent of the row's scene.
        pairs: (R, M) bool, j is a present neighbour of the (present) target (the target itself excluded).
        agent_class_j: (R, M) int class of j (0 ped, 1 vehicle, 2 cyclist, -1 pad).

    Returns:
        (ped_grid, veh_grid), each (R, n_sectors): the rows :func:`collision_grids` gives these
        targets (same values); a grid not asked for in ``which`` is None.
    """
    return _class_grids(_PairGeometry(p_i, v_i, p_j, v_j), pairs, agent_class_j, ped_spec, veh_spec, which)


def polar_collision_grid(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    present: torch.Tensor,
    neighbour_mask: torch.Tensor,
    spec: GridSpec,
) -> torch.Tensor:
    """Polar collision grid of every agent (paper eq. 2).

    Cell k of agent i holds max over interacting neighbours j in sector k of (TTC_thr - TTC_ij),
    0 when no neighbour is there. An agent is never its own neighbour.

    Args:
        positions: (..., M, 2) metres.
        velocities: (..., M, 2) m/s.
        present: (..., M) bool, agents present at this instant.
        neighbour_mask: (..., M) bool, agents that count as neighbours for this grid (e.g.
            pedestrians for PPCG, vehicles for VPCG); combined with ``present``.
        spec: thresholds.

    Returns:
        (..., M, n_sectors) float, seconds; rows of absent agents are 0.
    """
    return _grid(_PairGeometry.scene(positions, velocities), _scene_pairs(present), neighbour_mask.unsqueeze(-2), spec)


def collision_grids(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    present: torch.Tensor,
    agent_class: torch.Tensor,
    ped_spec: GridSpec = PED_GRID,
    veh_spec: GridSpec = VEH_GRID,
    *,
    which: tuple[bool, bool] = (True, True),
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """Both grids (PPCG from pedestrians, VPCG from vehicles and cyclists) of every agent.

    Cyclists count as vehicles: they move at vehicle speeds and are extrapolated like them. The
    pairwise geometry and the sectors are computed once for both grids.

    Args:
        positions: (..., M, 2) metres.
        velocities: (..., M, 2) m/s.
        present: (..., M) bool.
        agent_class: (..., M) int (0 ped, 1 vehicle, 2 cyclist, -1 pad), broadcastable.
        which: (pedestrian grid, vehicle grid) to compute; a grid not asked for is None.

    Returns:
        (ped_grid, veh_grid), each (..., M, n_sectors).
    """
    agent_class = agent_class.expand(present.shape)
    geo = _PairGeometry.scene(positions, velocities)
    return _class_grids(geo, _scene_pairs(present), agent_class.unsqueeze(-2), ped_spec, veh_spec, which)


def window_grids(
    windows, ped_spec: GridSpec = PED_GRID, veh_spec: GridSpec = VEH_GRID, chunk: int = 256, *, velocities=None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Teacher-forcing grids of every frame of every window, from the recorded states.

    Args:
        windows: a :class:`predictor.data.WindowSet` (W windows, L frames, M slots).
        velocities: (W, L, M, 2) m/s to use instead of ``windows.velocities`` (the predictor passes
            the window-local history velocities of :mod:`predictor.history`).

    Returns:
        (ped_grid, veh_grid), each (W, L, M, n_sectors) float32.
    """
    W = len(windows)
    vels = windows.velocities if velocities is None else velocities
    out_p, out_v = [], []
    for s in range(0, max(W, 1), chunk):
        pos = torch.from_numpy(windows.positions[s : s + chunk])
        vel = torch.from_numpy(np.ascontiguousarray(vels[s : s + chunk]))
        pres = torch.from_numpy(windows.present[s : s + chunk])
        cls = torch.from_numpy(windows.agent_class[s : s + chunk].astype("int64")).unsqueeze(1)
        gp, gv = collision_grids(pos, vel, pres, cls, ped_spec, veh_spec)
        out_p.append(gp)
        out_v.append(gv)
    return torch.cat(out_p), torch.cat(out_v)
