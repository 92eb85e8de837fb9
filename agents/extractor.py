"""Features extractor for the SharedSpace-v0 Dict observation.

Pedestrians and vehicles are *sets*: the extractor must not care in which order the rows come nor
what padded rows contain. Each set is encoded row by row by a shared MLP that also sees the ego
embedding (so "a pedestrian 3 m ahead" is read relative to the ego's speed and goal), then pooled
by multi-head attention whose queries come from the ego embedding, plus a mean. Only the real
rows (mask 1) are gathered and encoded, so padded rows cannot influence anything and cost nothing;
an empty set pools to exactly zero (no NaN).
"""

from __future__ import annotations

import gymnasium as gym
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

#: (set key, mask key) pairs the extractor looks for in the observation space.
SET_KEYS: tuple[tuple[str, str], ...] = (("pedestrians", "pedestrians_mask"), ("vehicles", "vehicles_mask"))
EGO_KEY = "ego"


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def present_set_keys(observation_space: spaces.Dict) -> list[tuple[str, str]]:
    """The (set key, mask key) pairs present in ``observation_space``; raises if a set lacks its mask."""
    found = []
    for key, mask_key in SET_KEYS:
        if key in observation_space.spaces:
            if mask_key not in observation_space.spaces:
                raise ValueError(
                    f"observation key {key!r} needs a mask key {mask_key!r}; got keys {list(observation_space.spaces)}"
                )
            found.append((key, mask_key))
    return found


class MaskedSetPool(nn.Module):
    """Encode a padded set of rows and pool it into one vector, conditioned on a context vector.

    Input rows: (B, N, F); mask: (B, N) in {0, 1}; context: (B, C). Output: (B, out_dim) with
    out_dim = 2 * embed_dim + 1 (attention pool, masked mean, fraction of rows present).
    """

    def __init__(self, row_dim: int, context_dim: int, embed_dim: int = 64, n_heads: int = 4):
        super().__init__()
        if embed_dim % n_heads:
            raise ValueError(f"embed_dim ({embed_dim}) must be divisible by n_heads ({n_heads})")
        self.n_heads = n_heads
        self.head_dim = embed_dim // n_heads
        self.row_encoder = _mlp([row_dim + context_dim, embed_dim, embed_dim])
        self.query = nn.Linear(context_dim, embed_dim)
        self.key = nn.Linear(embed_dim, embed_dim)
        self.value = nn.Linear(embed_dim, embed_dim)
        self.out_dim = 2 * embed_dim + 1

    def forward(self, rows: th.Tensor, mask: th.Tensor, context: th.Tensor) -> th.Tensor:
        batch, n_rows, _ = rows.shape
        # Work on the real rows only, packed: padded rows are never read (so their contents, even
        # NaN, cannot matter) and the cost scales with the agents present, not with N (60).
        b_idx, n_idx = th.nonzero(mask > 0.5, as_tuple=True)  # (R,), (R,)
        if not len(b_idx) and not th.is_grad_enabled():
            # No real row in the whole batch (e.g. no vehicle in a recording): the output below is
            # exactly zero, so skip its ~20 ops in the rollout. With gradients the ops run, so that the
            # parameters get their zero gradients (the optimiser's steps stay the same).
            return th.zeros(batch, self.out_dim, dtype=self.query.weight.dtype, device=rows.device)
        packed = rows[b_idx, n_idx]  # (R, F)
        h = self.row_encoder(th.cat([packed, context[b_idx]], dim=-1))  # (R, E)
        n_real = h.shape[0]
        k = self.key(h).view(n_real, self.n_heads, self.head_dim)
        v = self.value(h).view(n_real, self.n_heads, self.head_dim)
        q = self.query(context).view(batch, self.n_heads, self.head_dim)  # (B, H, D)
        logits = (q[b_idx] * k).sum(-1) / self.head_dim**0.5  # (R, H)
        # Softmax within each batch item (segment softmax); an empty item gets all-zero output.
        seg = b_idx.unsqueeze(-1).expand(n_real, self.n_heads)
        top = th.full((batch, self.n_heads), -th.inf, dtype=h.dtype, device=h.device)
        top = top.scatter_reduce(0, seg, logits.detach(), reduce="amax", include_self=True)
        e = th.exp(logits - top[b_idx])  # (R, H)
        denom = th.zeros(batch, self.n_heads, dtype=h.dtype, device=h.device).index_add(0, b_idx, e)
        attn = e / denom[b_idx]
        attended = th.zeros(batch, self.n_heads, self.head_dim, dtype=h.dtype, device=h.device)
        attended = attended.index_add(0, b_idx, attn.unsqueeze(-1) * v).reshape(batch, -1)  # (B, E)

        count = th.zeros(batch, dtype=h.dtype, device=h.device).index_add(0, b_idx, th.ones_like(b_idx, dtype=h.dtype))
        mean = th.zeros(batch, h.shape[-1], dtype=h.dtype, device=h.device).index_add(0, b_idx, h)
        mean = mean / count.clamp_min(1.0).unsqueeze(-1)
        return th.cat([attended, mean, (count / n_rows).unsqueeze(-1)], dim=-1)


class SharedSpaceExtractor(BaseFeaturesExtractor):
    """SB3 features extractor: ego MLP + one :class:`MaskedSetPool` per agent set.

    Works with any row width (16 without, 34 with forecast covariance) and any N, read from the
    observation space. Keys other than ego, the sets and their masks are rejected.
    """

    def __init__(self, observation_space: gym.Space, embed_dim: int = 64, n_heads: int = 4, features_dim: int = 128):
        if not isinstance(observation_space, spaces.Dict) or EGO_KEY not in observation_space.spaces:
            raise ValueError(
                "SharedSpaceExtractor needs the Dict observation of SharedSpace-v0 with an 'ego' key "
                f"(do not use the env's 'flatten' option with it); got {observation_space}"
            )
        super().__init__(observation_space, features_dim)
        self.set_keys = present_set_keys(observation_space)
        known = {EGO_KEY} | {k for pair in self.set_keys for k in pair}
        unknown = sorted(set(observation_space.spaces) - known)
        if unknown:
            raise ValueError(f"SharedSpaceExtractor does not know observation keys {unknown}; known: {sorted(known)}")
        ego_dim = int(observation_space.spaces[EGO_KEY].shape[0])
        self.ego_encoder = _mlp([ego_dim, embed_dim, embed_dim])
        self.pools = nn.ModuleDict(
            {
                key: MaskedSetPool(int(observation_space.spaces[key].shape[-1]), embed_dim, embed_dim, n_heads)
                for key, _ in self.set_keys
            }
        )
        total = embed_dim + sum(pool.out_dim for pool in self.pools.values())
        self.head = nn.Sequential(nn.Linear(total, features_dim), nn.ReLU())

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        ego = self.ego_encoder(observations[EGO_KEY])
        parts = [ego]
        for key, mask_key in self.set_keys:
            parts.append(self.pools[key](observations[key], observations[mask_key], ego))
        return self.head(th.cat(parts, dim=-1))
