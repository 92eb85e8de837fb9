"""The set extractor: order of agents and contents of padded rows must not matter; no NaN when empty."""

import numpy as np
import pytest
import torch
from gymnasium import spaces

from agents.extractor import SharedSpaceExtractor

N, NV = 12, 4


def _space(width=16):
    box = lambda shape, lo=-1e3, hi=1e3: spaces.Box(lo, hi, shape, np.float32)  # noqa: E731
    return spaces.Dict({"ego": box((7,)), "pedestrians": box((N, width)), "pedestrians_mask": box((N,), 0, 1),
                        "vehicles": box((NV, width)), "vehicles_mask": box((NV,), 0, 1)})


def _obs(rng, batch=5, width=16, n_real=(7, 0, 12, 3, 1), nv_real=(2, 0, 4, 1, 0)):
    obs = {"ego": rng.normal(size=(batch, 7)), "pedestrians": np.zeros((batch, N, width)),
           "pedestrians_mask": np.zeros((batch, N)), "vehicles": np.zeros((batch, NV, width)),
           "vehicles_mask": np.zeros((batch, NV))}
    for b in range(batch):
        obs["pedestrians"][b, : n_real[b]] = rng.normal(size=(n_real[b], width)) * 3
        obs["pedestrians_mask"][b, : n_real[b]] = 1
        obs["vehicles"][b, : nv_real[b]] = rng.normal(size=(nv_real[b], width)) * 3
        obs["vehicles_mask"][b, : nv_real[b]] = 1
    return obs


def _run(extractor, obs):
    with torch.no_grad():
        return extractor({k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items()}).numpy()


@pytest.fixture
def extractor():
    torch.manual_seed(0)
    return SharedSpaceExtractor(_space(), embed_dim=32, n_heads=4, features_dim=48).eval()


def test_output_shape_and_features_dim(extractor, rng):
    out = _run(extractor, _obs(rng))
    assert out.shape == (5, 48) and extractor.features_dim == 48


def test_permutation_of_rows_does_not_change_the_features(extractor, rng):
    obs = _obs(rng)
    base = _run(extractor, obs)
    perm = {k: v.copy() for k, v in obs.items()}
    for b in range(5):  # permute all rows, real and padded together, differently per batch item
        p, q = rng.permutation(N), rng.permutation(NV)
        for key, mkey, order in (("pedestrians", "pedestrians_mask", p), ("vehicles", "vehicles_mask", q)):
            perm[key][b] = obs[key][b][order]
            perm[mkey][b] = obs[mkey][b][order]
    np.testing.assert_allclose(_run(extractor, perm), base, rtol=1e-5, atol=1e-6)


def test_contents_of_padded_rows_are_ignored(extractor, rng):
    obs = _obs(rng)
    base = _run(extractor, obs)
    garbage = {k: v.copy() for k, v in obs.items()}
    for key, mkey in (("pedestrians", "pedestrians_mask"), ("vehicles", "vehicles_mask")):
        pad = garbage[mkey] == 0
        garbage[key][pad] = rng.normal(size=(pad.sum(), 16)) * 100
    garbage["pedestrians"][1, 0, 0] = np.nan  # batch item 1 has no pedestrian: even NaN padding is ignored
    garbage["vehicles"][1, 0, 3] = np.inf
    np.testing.assert_allclose(_run(extractor, garbage), base, rtol=1e-5, atol=1e-6)


def test_changing_a_real_row_does_change_the_features(extractor, rng):
    # guards against an extractor that ignores the sets altogether
    obs = _obs(rng)
    moved = {k: v.copy() for k, v in obs.items()}
    moved["pedestrians"][0, 0, :2] += 5.0
    diff = np.abs(_run(extractor, moved) - _run(extractor, obs))
    assert diff[0].max() > 1e-4 and diff[1:].max() < 1e-6


def test_no_nan_and_finite_gradients_when_nothing_is_visible(extractor, rng):
    obs = _obs(rng, n_real=(0,) * 5, nv_real=(0,) * 5)
    tensors = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items()}
    extractor.train()
    out = extractor(tensors)
    assert torch.isfinite(out).all()
    out.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in extractor.parameters() if p.grad is not None)


def test_covariance_width_is_read_from_the_space(rng):
    torch.manual_seed(0)
    ext = SharedSpaceExtractor(_space(width=34), embed_dim=16, n_heads=2, features_dim=8)
    assert _run(ext, _obs(rng, width=34)).shape == (5, 8)


def test_flat_or_foreign_observations_are_rejected():
    with pytest.raises(ValueError, match="Dict observation"):
        SharedSpaceExtractor(spaces.Box(-1, 1, (10,), np.float32))
    bad = _space()
    bad.spaces.pop("vehicles_mask")
    with pytest.raises(ValueError, match="vehicles_mask"):
        SharedSpaceExtractor(bad)


@pytest.mark.parametrize("inference", ["no_grad", "inference_mode"])
def test_a_set_empty_in_the_whole_batch_gives_without_gradients_the_features_computed_with_them(
        extractor, rng, inference):
    # the rollout skips the pool of a set with no real row anywhere in the batch (its output is exactly
    # zero); the features must be bitwise those of the full computation, which the update runs
    obs = _obs(rng, nv_real=(0, 0, 0, 0, 0))
    tensors = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in obs.items()}
    with_grad = extractor(tensors)
    assert with_grad.requires_grad
    with getattr(torch, inference)():
        skipped = extractor(tensors)
    assert torch.equal(skipped, with_grad.detach())
    pool = extractor.pools["vehicles"]
    ego = extractor.ego_encoder(tensors["ego"])
    computed = pool(tensors["vehicles"], tensors["vehicles_mask"], ego)
    with torch.no_grad():
        zero = pool(tensors["vehicles"], tensors["vehicles_mask"], ego)
    assert torch.equal(zero, computed.detach()) and not zero.any() and zero.dtype == computed.dtype
    computed.sum().backward()  # with gradients the pool's parameters get (zero) gradients, as before
    assert all(p.grad is not None for p in pool.parameters())
