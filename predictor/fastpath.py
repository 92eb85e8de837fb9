"""A numpy implementation of the deterministic (mean) rollout for online use by the environment.

For small inputs (one scene of ~40 agents) per-operation overhead dominates; numpy's is a few
times lower than torch's, and only the pedestrians being rolled out go through the network
(without social pooling, other agents' LSTM states never reach the output). Same maths as
:func:`predictor.rollout.rollout` with the leak-free protocol; ``tests/test_predictor_inference.py``
checks the two agree. Models with social pooling use the torch path.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .data.recording import is_vehicle
from .history import velocity_known


def _mm(a: np.ndarray, w: torch.Tensor) -> np.ndarray:
    # torch's single-threaded matmul: low overhead and independent of numpy's BLAS threading
    return torch.mm(torch.from_numpy(np.ascontiguousarray(a)), w).numpy()


class NumpyRollout:
    """Weights of a non-social :class:`~predictor.models.TrajectoryLSTM` as numpy arrays."""

    def __init__(self, model):
        cfg = model.config
        if cfg.social:
            raise ValueError("the numpy rollout does not implement social pooling")
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in model.state_dict().items()}

        def T(a):
            return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))

        self.cfg = cfg
        self.use_p, self.use_v = cfg.uses_ped_grid, cfg.uses_veh_grid
        # the three input embeddings as one block-diagonal matmul: [disp | ped grid | veh grid]
        blocks = [(sd["disp_embed.weight"].T, sd["disp_embed.bias"])]
        if self.use_p:
            blocks.append((sd["ped_embed.weight"].T / cfg.ped_ttc_threshold, sd["ped_embed.bias"]))
        if self.use_v:
            blocks.append((sd["veh_embed.weight"].T / cfg.veh_ttc_threshold, sd["veh_embed.bias"]))
        W = np.zeros((sum(w.shape[0] for w, _ in blocks), sum(w.shape[1] for w, _ in blocks)), np.float32)
        r = c = 0
        for w, _ in blocks:
            W[r : r + w.shape[0], c : c + w.shape[1]] = w
            r, c = r + w.shape[0], c + w.shape[1]
        self.W_embed, self.b_embed = T(W), np.concatenate([b for _, b in blocks])
        # gate columns reordered from torch's (i, f, g, o) to (i, f, o, g): one sigmoid over 3H columns
        H = cfg.hidden
        order = np.concatenate([np.arange(0, 2 * H), np.arange(3 * H, 4 * H), np.arange(2 * H, 3 * H)])
        self.W_cell = T(np.concatenate([sd["cell.weight_ih"].T, sd["cell.weight_hh"].T], 0)[:, order])
        self.b = (sd["cell.bias_ih"] + sd["cell.bias_hh"])[order]
        self.W_head, self.b_head = T(sd["head.weight"].T), sd["head.bias"]
        self.H = cfg.hidden
        self.scale = np.asarray(cfg.variance_scale, dtype=np.float32)

    # ------------------------------------------------------------------ features
    def grids(self, p_i, v_i, p_j, v_j, pair, is_ped_j, is_veh_j):
        """Both polar collision grids of the rolled-out agents only (rows i), against all agents j.

        Args:
            p_i, v_i: (..., 2) position (m) and velocity (m/s) of each row's agent i.
            p_j, v_j: (..., M, 2) every agent's position and velocity.
            pair: (..., M) bool, j is a present neighbour of a present i (i itself excluded).
            is_ped_j, is_veh_j: (..., M) bool, broadcastable to ``pair``.

        Returns:
            (..., n_sectors) pedestrian and vehicle grids: per sector the max of TTC_thr - TTC.
        """
        cfg = self.cfg
        n = cfg.n_sectors
        Dx = p_i[..., None, 0] - p_j[..., 0]  # X_i - X_j, per coordinate (no reductions over size-2 axes)
        Dy = p_i[..., None, 1] - p_j[..., 1]
        Vx = v_i[..., None, 0] - v_j[..., 0]
        Vy = v_i[..., None, 1] - v_j[..., 1]
        a = Vx * Vx + Vy * Vy
        b = 2.0 * (Dx * Vx + Dy * Vy)
        dd = Dx * Dx + Dy * Dy
        moving_rel = a > 1e-9
        a_safe = np.where(moving_rel, a, 1.0)
        lead = Dx.shape[:-1]
        rows = int(np.prod(lead))
        vals, valids = [], []
        for thr, dmin, nb in ((cfg.ped_ttc_threshold, cfg.ped_d_min, is_ped_j),
                              (cfg.veh_ttc_threshold, cfg.veh_d_min, is_veh_j)):
            c = dd - dmin * dmin
            disc = b * b - 4.0 * a * c
            t1 = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a_safe)
            ttc = np.where(c <= 0, 0.0, np.where(moving_rel & (disc >= 0) & (t1 >= 0), t1, np.inf))
            valid = (ttc < thr) & pair & nb
            valids.append(valid)
            vals.append(np.where(valid, thr - np.where(valid, ttc, 0.0), 0.0).astype(np.float32))
        # sectors only where a grid gets an entry (few pairs interact); empty pairs add 0 to a
        # max over values >= 0, so skipping them leaves the grids unchanged
        r, j = np.nonzero((valids[0] | valids[1]).reshape(rows, -1))
        vi = v_i.reshape(rows, 2)[r]
        vj = np.broadcast_to(v_j, lead + v_j.shape[-2:]).reshape(rows, -1, 2)[r, j]
        los = np.arctan2(-Dy.reshape(rows, -1)[r, j], -Dx.reshape(rows, -1)[r, j])
        ai = np.where(np.hypot(vi[:, 0], vi[:, 1]) >= 0.05, np.arctan2(vi[:, 1], vi[:, 0]), los)
        aj = np.where(np.hypot(vj[:, 0], vj[:, 1]) >= 0.05, np.arctan2(vj[:, 1], vj[:, 0]), los)
        sector = np.clip(np.floor(np.mod(aj - ai, 2 * math.pi) * (n / (2 * math.pi))), 0, n - 1).astype(np.int64)
        cell = r * n + sector  # flat (row, sector) cell of every entry, for one scatter-max per grid
        out = []
        for val in vals:
            grid = np.zeros(rows * n, np.float32)
            np.maximum.at(grid, cell, val.reshape(rows, -1)[r, j])
            out.append(grid.reshape(*lead, n))
        return out[0], out[1]

    def _embed(self, disp, gp, gv):
        parts = [disp] + ([gp] if self.use_p else []) + ([gv] if self.use_v else [])
        x = np.concatenate(parts, -1).astype(np.float32) if len(parts) > 1 else disp.astype(np.float32)
        lead = x.shape[:-1]
        return np.maximum(_mm(x.reshape(-1, x.shape[-1]), self.W_embed) + self.b_embed, 0.0).reshape(*lead, -1)

    def _cell(self, x, h, c):
        z = _mm(np.concatenate([x, h], 1), self.W_cell)
        z += self.b
        H = self.H
        s = z[:, : 3 * H]  # sigmoid(x) = (tanh(x / 2) + 1) / 2, in place
        s *= 0.5
        np.tanh(s, out=s)
        s += 1.0
        s *= 0.5
        g = np.tanh(z[:, 3 * H :])
        c = z[:, H : 2 * H] * c
        g *= z[:, :H]
        c += g
        h = np.tanh(c)
        h *= z[:, 2 * H : 3 * H]
        return h, c

    # ------------------------------------------------------------------ rollout
    def __call__(self, positions, velocities, present, agent_class, pred_len: int, dt: float):
        """Mean rollout of every pedestrian present at the last observed frame.

        Args: positions, velocities (B, O, M, 2); present (B, O, M) bool; agent_class (B, M).

        Returns: (mean (B, M, P, 2), cov (B, M, P, 2, 2), rolled (B, M)).
        """
        B, O, M = present.shape
        is_ped = agent_class == 0
        is_veh = is_vehicle(agent_class)
        rolled = present[:, -1] & is_ped
        mean = np.zeros((B, M, pred_len, 2), np.float32)
        cov = np.zeros((B, M, pred_len, 2, 2), np.float32)
        bi, mi = np.nonzero(rolled)
        R = len(bi)
        if R == 0:
            return mean, cov, rolled
        need = self.use_p or self.use_v
        not_self = np.arange(M)[None, :] != mi[:, None]  # (R, M)
        if need:
            pair = present[bi] & present[bi, :, mi][..., None] & not_self[:, None, :]  # (R, O, M)
            gp_r, gv_r = self.grids(
                positions[bi, :, mi], velocities[bi, :, mi], positions[bi], velocities[bi], pair, is_ped[bi][:, None],
                is_veh[bi][:, None]
            )  # (R, O, n)
        else:
            gp_r = gv_r = None
        disp_r = velocities[bi, :, mi] * dt  # (R, O, 2)
        act = velocity_known(present)[bi, :, mi]  # (R, O): the LSTM advances where the velocity is known
        h = np.zeros((R, self.H), np.float32)
        c = np.zeros((R, self.H), np.float32)
        x_obs = self._embed(disp_r, gp_r, gv_r)  # (R, O, E): all observed frames in one matmul
        for t in range(O):
            hn, cn = self._cell(x_obs[:, t], h, c)
            a = act[:, t : t + 1]
            h, c = np.where(a, hn, h), np.where(a, cn, c)
        # vehicles at constant velocity; pedestrians not present at t0 are unknown
        veh_now = present[:, -1] & is_veh
        p0, v0 = positions[:, -1], velocities[:, -1]
        pres_k = rolled | veh_now
        pos = np.where(pres_k[..., None], p0, 0.0)
        vel = np.where(pres_k[..., None], v0, 0.0)
        acc = np.zeros((R, 2, 2), np.float32)
        cur = positions[bi, -1, mi]
        for k in range(pred_len):
            raw = _mm(h, self.W_head) + self.b_head
            sx, sy = np.exp(np.clip(raw[:, 2], -8.0, 6.0)), np.exp(np.clip(raw[:, 3], -8.0, 6.0))
            rho = np.tanh(raw[:, 4]) * 0.999
            d = raw[:, :2]
            acc = acc + np.stack([np.stack([sx * sx, rho * sx * sy], -1), np.stack([rho * sx * sy, sy * sy], -1)], -2)
            cur = cur + d
            mean[bi, mi, k] = cur
            cov[bi, mi, k] = acc * self.scale[min(k, len(self.scale) - 1)]
            if k == pred_len - 1:
                break
            pos = np.where(veh_now[..., None], p0 + v0 * (dt * (k + 1)), pos)
            pos[bi, mi] = cur
            vel[bi, mi] = d / dt
            if need:
                # (R, n)
                gpk, gvk = self.grids(cur, d / dt, pos[bi], vel[bi], pres_k[bi] & not_self, is_ped[bi], is_veh[bi])
            else:
                gpk = gvk = None
            h, c = self._cell(self._embed(d, gpk, gvk), h, c)
        return mean, cov, rolled
