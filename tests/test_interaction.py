"""Time to collision and polar collision grids: hand-computed cases, symmetry, invariances and
property tests against a slow scalar reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from predictor.interaction import (
    PED_GRID,
    VEH_GRID,
    GridSpec,
    collision_grids,
    interaction_mask,
    pairwise_ttc,
    polar_collision_grid,
    relative_sector,
    time_to_collision,
    window_grids,
)


def ttc(d, v, dmin):
    return float(time_to_collision(torch.tensor(d, dtype=torch.float64), torch.tensor(v, dtype=torch.float64), dmin))


# ---------------------------------------------------------------------- hand-computed TTC
def test_head_on():
    # 10 m apart, closing at 2 m/s, d_min 0.7: contact when the gap is 0.7 -> t = 9.3 / 2
    assert ttc([10.0, 0.0], [-2.0, 0.0], 0.7) == pytest.approx(4.65)


def test_crossing():
    # i at (0,0) moving +x at 1 m/s, j at (5,-5) moving +y at 1 m/s: D = (-5, 5), V = (1, -1)
    # |D + V t|^2 = 2 (t - 5)^2 = d^2 -> t = 5 - d / sqrt(2)
    d = ttc([-5.0, 5.0], [1.0, -1.0], 1.0)
    assert d == pytest.approx(5 - 1 / math.sqrt(2))


def test_parallel_same_speed_never_collides():
    assert math.isinf(ttc([0.0, 3.0], [0.0, 0.0], 0.7))


def test_parallel_offset_passes_wide():
    # lateral offset 2 m > d_min: negative discriminant
    assert math.isinf(ttc([10.0, 2.0], [-1.0, 0.0], 0.7))


def test_diverging_both_roots_negative():
    assert math.isinf(ttc([5.0, 0.0], [1.0, 0.0], 0.7))


def test_already_overlapping_is_zero():
    assert ttc([0.3, 0.2], [1.0, 0.0], 0.7) == 0.0
    assert ttc([0.3, 0.2], [0.0, 0.0], 0.7) == 0.0  # even when not moving


def test_interaction_mask_thresholds_and_reference_switch():
    t = torch.tensor([0.0, 4.0, 8.99, 9.0, math.inf])
    assert interaction_mask(t, PED_GRID).tolist() == [True, True, True, False, False]
    ref = GridSpec(9.0, 0.7, ignore_overlapping=True)
    assert interaction_mask(t, ref).tolist() == [False, True, True, False, False]


def test_pairwise_ttc_is_symmetric(rng):
    p = torch.from_numpy(rng.uniform(-10, 10, (3, 7, 2)))
    v = torch.from_numpy(rng.uniform(-2, 2, (3, 7, 2)))
    t = pairwise_ttc(p, v, 0.7)
    assert torch.equal(torch.isinf(t), torch.isinf(t.transpose(-1, -2)))
    fin = torch.isfinite(t)
    assert torch.allclose(t[fin], t.transpose(-1, -2)[fin])
    assert torch.all(torch.diagonal(t, dim1=-2, dim2=-1) == 0)  # self is "overlapping"


# ---------------------------------------------------------------------- sectors and grids
def test_sector_of_velocity_angle():
    p = torch.tensor([[0.0, 0.0], [5.0, 0.0]])
    # target moves +x; neighbour moves +y (90 deg ccw -> sector 2 of 8), or -y (270 deg -> sector 6)
    for vj, want in (([0.0, 1.0], 2), ([0.0, -1.0], 6), ([-1.0, 0.0], 4), ([1.0, 0.1], 0)):
        v = torch.tensor([[1.0, 0.0], vj])
        assert int(relative_sector(p, v)[0, 1]) == want


def test_stationary_target_uses_line_of_sight():
    p = torch.tensor([[0.0, 0.0], [0.0, 5.0]])
    v = torch.tensor([[0.0, 0.0], [0.0, -1.0]])  # target still; neighbour walks straight at it
    # line of sight points +y, neighbour velocity -y: 180 deg -> sector 4
    assert int(relative_sector(p, v)[0, 1]) == 4


def test_grid_values_head_on_and_class_masks():
    # target 0 walks +x toward pedestrian 1 (head-on) and a car 2 crossing ahead
    p = torch.tensor([[0.0, 0.0], [10.0, 0.0], [5.0, -5.0]])
    v = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    pres = torch.tensor([True, True, True])
    cls = torch.tensor([0, 0, 1])
    gp, gv = collision_grids(p, v, pres, cls)
    t_ped = (10 - 0.7) / 2
    assert gp[0, 4] == pytest.approx(9.0 - t_ped)  # opposite velocity: sector 4
    assert gp[0].sum() == pytest.approx(9.0 - t_ped)  # the car is not in the pedestrian grid
    t_car = ttc([-5.0, 5.0], [1.0, -1.0], 1.0)
    assert gv[0, 2] == pytest.approx(8.0 - t_car)  # car velocity 90 deg ccw: sector 2
    assert gv[0].sum() == pytest.approx(8.0 - t_car)


def test_grid_keeps_max_per_cell_and_ignores_absent():
    p = torch.tensor([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [2.0, 0.0]])
    v = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    pres = torch.tensor([True, True, True, False])
    g = polar_collision_grid(p, v, pres, torch.ones(4, dtype=torch.bool), PED_GRID)
    assert g[0, 4] == pytest.approx(9.0 - (3 - 0.7) / 2)  # the nearer neighbour wins; absent one ignored
    assert torch.all(g[3] == 0)


def test_overlapping_neighbour_gets_full_value_unless_reference_switch():
    p = torch.tensor([[0.0, 0.0], [0.5, 0.0]])
    v = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    pres = torch.ones(2, dtype=torch.bool)
    g = polar_collision_grid(p, v, pres, pres, PED_GRID)
    assert g[0, 0] == pytest.approx(9.0)
    g2 = polar_collision_grid(p, v, pres, pres, GridSpec(9.0, 0.7, ignore_overlapping=True))
    assert torch.all(g2 == 0)


def _random_scene(rng, n=9):
    p = torch.from_numpy(rng.uniform(-8, 8, (n, 2)))
    v = torch.from_numpy(rng.uniform(-1.5, 1.5, (n, 2)))
    pres = torch.from_numpy(rng.random(n) < 0.85)
    cls = torch.from_numpy(rng.choice([0, 0, 0, 1, 2], n))
    return p, v, pres, cls


def test_translation_and_rotation_invariance(rng):
    p, v, pres, cls = _random_scene(rng)
    g0 = collision_grids(p, v, pres, cls)
    th = 0.7
    R = torch.tensor([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]], dtype=p.dtype)
    g1 = collision_grids(p @ R.T + torch.tensor([30.0, -12.0], dtype=p.dtype), v @ R.T, pres, cls)
    for a, b in zip(g0, g1, strict=True):
        assert torch.allclose(a, b, atol=1e-9)


def test_window_grids_shapes_and_batching():
    from predictor.data import build_windows
    from predictor.data.synthetic import SceneBuilder

    # a car and a pedestrian heading for the same point at the same time
    ws = build_windows(SceneBuilder(20).add((18.0, 0.0), (0.0, 1.1)).add((0.0, 5.0), (4.0, 0.0), cls="vehicle")
                       .add((10.0, 10.0), (0.0, -1.0)).build())
    gp, gv = window_grids(ws, chunk=3)
    W, L, M = ws.present.shape
    assert gp.shape == (W, L, M, 8) and gv.shape == (W, L, M, 8)
    assert float(gv.sum()) > 0  # the car interacts with the group
    assert torch.all(gp[~torch.from_numpy(ws.present)] == 0)


# ---------------------------------------------------------------------- property tests
def slow_ttc(d, v, dmin):
    """Scalar reference: smallest non-negative root of |d + v t| = dmin."""
    dd = d[0] ** 2 + d[1] ** 2
    if dd <= dmin**2:
        return 0.0
    a = v[0] ** 2 + v[1] ** 2
    if a <= 1e-9:
        return math.inf
    b = 2 * (d[0] * v[0] + d[1] * v[1])
    c = dd - dmin**2
    disc = b * b - 4 * a * c
    if disc < 0:
        return math.inf
    roots = sorted([(-b - math.sqrt(disc)) / (2 * a), (-b + math.sqrt(disc)) / (2 * a)])
    pos = [r for r in roots if r >= 0]
    return pos[0] if pos else math.inf


def slow_grid(p, v, pres, nb, spec):
    n = len(p)
    g = np.zeros((n, spec.n_sectors))
    for i in range(n):
        if not pres[i]:
            continue
        for j in range(n):
            if j == i or not (pres[j] and nb[j]):
                continue
            t = slow_ttc(p[i] - p[j], v[i] - v[j], spec.d_min)
            if not (0 <= t < spec.ttc_threshold):
                continue
            los = math.atan2(p[j][1] - p[i][1], p[j][0] - p[i][0])
            ai = math.atan2(v[i][1], v[i][0]) if np.hypot(*v[i]) >= spec.stationary_speed else los
            aj = math.atan2(v[j][1], v[j][0]) if np.hypot(*v[j]) >= spec.stationary_speed else los
            k = min(int((aj - ai) % (2 * math.pi) // (2 * math.pi / spec.n_sectors)), spec.n_sectors - 1)
            g[i, k] = max(g[i, k], spec.ttc_threshold - t)
    return g


coord = st.floats(-10, 10, allow_nan=False, width=32)
speed = st.floats(-2, 2, allow_nan=False, width=32)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.tuples(coord, coord), st.tuples(speed, speed), st.sampled_from([0.7, 1.0]))
def test_ttc_matches_reference(d, v, dmin):
    got = ttc(list(d), list(v), dmin)
    want = slow_ttc(np.array(d, float), np.array(v, float), dmin)
    if math.isinf(want):
        assert math.isinf(got)
    else:
        assert got == pytest.approx(want, rel=1e-6, abs=1e-9)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**31 - 1), st.sampled_from([PED_GRID, VEH_GRID]))
def test_grid_matches_reference(seed, spec):
    rng = np.random.default_rng(seed)
    p, v, pres, cls = _random_scene(rng, n=int(rng.integers(2, 9)))
    nb = cls == 0
    got = polar_collision_grid(p, v, pres, nb, spec).numpy()
    want = slow_grid(p.numpy(), v.numpy(), pres.numpy(), nb.numpy(), spec)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_row_grids_equal_the_scene_grids_of_those_rows():
    from predictor.interaction import collision_grids, row_grids

    g = torch.Generator().manual_seed(3)
    B, M = 3, 9
    pos = torch.rand(B, M, 2, generator=g) * 8
    vel = torch.randn(B, M, 2, generator=g)
    vel[0, 2] = 0.0  # a stationary agent
    pos[1, 4] = pos[1, 3] + 0.2  # an overlapping pair
    pres = torch.rand(B, M, generator=g) > 0.2
    cls = torch.randint(-1, 3, (B, M), generator=g)
    full = collision_grids(pos, vel, pres, cls)
    b, i = pres.nonzero(as_tuple=True)
    pairs = pres[b] & (torch.arange(M)[None] != i[:, None])
    rows = row_grids(pos[b, i], vel[b, i], pos[b], vel[b], pairs, cls[b])
    for f, r in zip(full, rows, strict=True):
        assert torch.equal(f[b, i], r)
    only_v = row_grids(pos[b, i], vel[b, i], pos[b], vel[b], pairs, cls[b], which=(False, True))
    assert only_v[0] is None and torch.equal(only_v[1], rows[1])
