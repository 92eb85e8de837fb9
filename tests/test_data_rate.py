"""The rate rule (check_rate, RATE_TOLERANCE) and resampling."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import (
    RATE_TOLERANCE,
    DataError,
    RateMismatch,
    Recording,
    check_rate,
    fit_uniform_grid,
    resample,
    same_rate,
)
from predictor.data.synthetic import SceneBuilder, random_plaza


def test_same_rate_within_the_relative_tolerance():
    assert RATE_TOLERANCE == pytest.approx(1e-2)
    check_rate(0.5004, 0.5, what="the model", source="x.csv")  # 1.998 Hz counts as 2 Hz
    check_rate(0.5, 0.5, what="the model", source="x.csv")
    assert same_rate(0.5 * (1 + 0.9 * RATE_TOLERANCE), 0.5)
    assert not same_rate(0.5 * (1 + 1.1 * RATE_TOLERANCE), 0.5)


def test_rate_mismatch_is_refused_with_a_one_line_message():
    with pytest.raises(RateMismatch) as e:
        check_rate(1 / 24, 0.5, what="checkpoint pv-cg", source="clips.csv")
    exc = e.value
    assert isinstance(exc, DataError) and isinstance(exc, ValueError)
    msg = str(exc)
    assert "\n" not in msg
    assert msg.startswith("clips.csv: ")
    assert "24 Hz" in msg and "2 Hz" in msg and "checkpoint pv-cg" in msg
    assert "--resample 2" in msg and "predictor.data.resample(recording, 2)" in msg
    assert exc.data_hz == pytest.approx(24) and exc.expected_hz == pytest.approx(2)


def test_fit_uniform_grid_least_squares_with_gaps():
    k = np.array([0, 1, 2, 4, 5, 9])
    t = 3.0 + 0.25 * k + np.array([0.0, 1e-3, -1e-3, 0.0, 5e-4, 0.0])
    grid = fit_uniform_grid(t)
    assert grid.slots.tolist() == k.tolist() and grid.uniform
    slope, intercept = np.polyfit(k, t, 1)
    assert grid.dt == pytest.approx(slope, rel=1e-12) and grid.t0 == pytest.approx(intercept, rel=1e-12)


def constant_velocity_scene(hz: float, seconds: float, *, first: int = 0, last: int | None = None) -> Recording:
    n = int(round(seconds * hz)) + 1
    b = SceneBuilder(n, dt=1.0 / hz)
    b.add((1.0, 2.0), (1.2, -0.4), first=first, last=last)
    b.add((-5.0, 0.0), (0.3, 0.9))
    return b.build("synthetic:cv")


def test_resample_is_exact_on_constant_velocity():
    src = constant_velocity_scene(23.98, 20.0)
    out = resample(src, 2)
    assert src.duration == pytest.approx(480 / 23.98)  # 20.017 s
    assert out.dt == 0.5 and out.num_frames == 41  # t = 0 .. 20 s, never past the last source frame
    np.testing.assert_allclose(out.times, 0.5 * np.arange(41))
    assert out.present.all()
    expect0 = np.array([1.0, 2.0]) + np.array([1.2, -0.4]) * out.times[:, None]
    expect1 = np.array([-5.0, 0.0]) + np.array([0.3, 0.9]) * out.times[:, None]
    np.testing.assert_allclose(out.positions[:, 0], expect0, atol=1e-12)
    np.testing.assert_allclose(out.positions[:, 1], expect1, atol=1e-12)
    # velocities re-derived by the causal rule at the new rate
    np.testing.assert_allclose(out.velocities[1:, 0], np.broadcast_to([1.2, -0.4], (40, 2)), atol=1e-9)
    assert (out.velocities[0] == 0).all() and not out.velocity_known[0].any()
    # frame ids: the nearest source frame
    np.testing.assert_array_equal(out.frame_ids, np.rint(out.times * 23.98).astype(int))


def test_resample_never_extrapolates():
    src = constant_velocity_scene(10, 10.0, first=13, last=57)  # present from 1.3 s to 5.7 s
    out = resample(src, 2)
    col = out.agent_column(1)
    t = out.times[out.present[:, col]]
    assert t.min() == pytest.approx(1.5) and t.max() == pytest.approx(5.5)
    assert out.present[:, col].sum() == 9


def test_resample_respects_gaps():
    hz = 10
    n = 101
    b = SceneBuilder(n, dt=1 / hz)
    b.add((0.0, 0.0), (1.0, 0.0))
    rec = b.build()
    present = rec.present.copy()
    present[31:38, 0] = False  # absent from 3.1 s to 3.7 s
    gap = Recording.from_arrays(np.where(present[..., None], rec.positions, np.nan), dt=1 / hz)
    out = resample(gap, 4)  # new times every 0.25 s
    t = out.times
    inside = (t > 3.0 + 1e-9) & (t < 3.8 - 1e-9)  # bracketed by an absent source frame
    assert not out.present[inside, 0].any()
    assert out.present[~inside, 0].all()
    np.testing.assert_allclose(out.positions[~inside, 0, 0], t[~inside], atol=1e-12)
    # the first frame after the gap has no velocity: it would bridge the gap
    after = int(np.argmax(t >= 3.8 - 1e-9))
    assert not out.velocity_known[after, 0] and (out.velocities[after, 0] == 0).all()


def test_resample_same_rate_is_identity_and_drops_nobody_present():
    rec = random_plaza(seed=2)
    out = resample(rec, 2.0)
    np.testing.assert_allclose(out.positions, rec.positions, atol=1e-12)
    np.testing.assert_array_equal(out.present, rec.present)
    np.testing.assert_array_equal(out.frame_ids, rec.frame_ids)


def test_resample_drops_agents_that_vanish_and_validates_hz():
    b = SceneBuilder(30, dt=0.1)
    b.add((0.0, 0.0), (1.0, 0.0))
    b.add((0.0, 1.0), (1.0, 0.0), first=3, last=3)  # one frame at 0.3 s: not on a 2 Hz grid
    out = resample(b.build(), 2)
    assert out.agent_ids.tolist() == [1]
    for bad in (0, -2, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="hz must be a positive number"):
            resample(b.build(), bad)
