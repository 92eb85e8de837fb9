"""Recording: construction, velocities, slicing."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import AgentClass, Recording, backward_velocities, is_vehicle, velocity_known
from predictor.data.synthetic import (
    SceneBuilder,
    car_passing_group,
    entering_and_leaving,
    random_plaza,
    straight_walkers,
)


def test_backward_velocities_convention():
    pos = np.zeros((5, 1, 2))
    pos[:, 0, 0] = [0.0, 1.0, 3.0, 6.0, 10.0]
    present = np.ones((5, 1), bool)
    v = backward_velocities(pos, present, 0.5)
    np.testing.assert_allclose(v[:, 0, 0], [0.0, 2.0, 4.0, 6.0, 8.0])  # the first frame is unknown


def test_backward_velocities_runs_and_singletons():
    pos = np.arange(12, dtype=float).reshape(6, 1, 2)
    present = np.array([[True], [False], [True], [True], [False], [True]])
    v = backward_velocities(pos, present, 1.0)
    assert v[0, 0].tolist() == [0.0, 0.0]  # a single frame has no velocity
    assert v[2, 0].tolist() == [0.0, 0.0]  # a run start is unknown, never a copy of the next frame
    assert v[3, 0].tolist() == [2.0, 2.0]
    assert v[5, 0].tolist() == [0.0, 0.0]
    assert (v[~present] == 0).all()
    assert velocity_known(present)[:, 0].tolist() == [False, False, False, True, False, False]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_velocities_never_read_the_future(seed):
    """Corrupt every frame after t (positions and presence): velocities at frames <= t are unchanged."""
    rec = random_plaza(num_frames=40, pedestrians=15, seed=seed)
    rng = np.random.default_rng(seed)
    full = backward_velocities(rec.positions, rec.present, rec.dt)
    for t in (0, 1, 7, 20, 38):
        pos = rec.positions.copy()
        pres = rec.present.copy()
        pos[t + 1 :] = rng.normal(0, 50, pos[t + 1 :].shape)
        pres[t + 1 :] = rng.random(pres[t + 1 :].shape) < 0.5
        corrupted = backward_velocities(np.where(pres[..., None], pos, 0.0), pres, rec.dt)
        np.testing.assert_array_equal(corrupted[: t + 1], full[: t + 1])
        np.testing.assert_array_equal(velocity_known(pres)[: t + 1], rec.velocity_known[: t + 1])
    first = rec.first_frame()
    np.testing.assert_array_equal(rec.velocities[first, np.arange(rec.num_agents)], 0.0)  # first frame: 0


def test_velocity_known_property_and_slices():
    rec = entering_and_leaving()
    known = rec.velocity_known
    assert known.shape == rec.present.shape and not known[0].any()
    assert (known == (rec.present & np.vstack([np.zeros((1, rec.num_agents), bool), rec.present[:-1]]))).all()
    assert (rec.velocities[~known] == 0).all()
    part = rec.slice_frames(12, 30)  # a slice keeps the velocities (and their status) of its source
    np.testing.assert_array_equal(part.velocity_known, known[12:30][:, part.agent_ids - 1])
    assert part.velocity_known[0].any()


def test_from_arrays_validates_shapes():
    with pytest.raises(ValueError, match=r"shape \(T, N, 2\)"):
        Recording.from_arrays(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="present must have shape"):
        Recording.from_arrays(np.zeros((3, 2, 2)), np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="dt must be > 0"):
        Recording.from_arrays(np.zeros((3, 2, 2)), dt=0)
    with pytest.raises(ValueError, match="unknown agent class 'tram'"):
        Recording.from_arrays(np.zeros((3, 1, 2)), agent_class=["tram"])


def test_from_arrays_nan_means_absent():
    pos = np.zeros((3, 1, 2))
    pos[1] = np.nan
    rec = Recording.from_arrays(pos)
    assert rec.present[:, 0].tolist() == [True, False, True]
    assert np.isfinite(rec.positions).all()


def test_first_last_frame_and_classes():
    rec = entering_and_leaving()
    first, last = rec.first_frame(), rec.last_frame()
    assert first.tolist() == [0, 10, 0, 8, 5]
    assert last.tolist() == [39, 39, 25, 30, 20]
    assert rec.is_class("cyclist").tolist() == [False, False, False, False, True]
    assert rec.of_class(AgentClass.PEDESTRIAN).num_agents == 4


def test_slice_frames_drops_absent_agents():
    rec = entering_and_leaving()
    part = rec.slice_frames(26, 40)
    assert part.num_frames == 14
    assert part.agent_ids.tolist() == [1, 2, 4]  # agent 3 left at 25, the cyclist at 20
    np.testing.assert_allclose(part.times, rec.times[26:40])
    assert part.dt == rec.dt


def test_select_agents_and_column():
    rec = car_passing_group()
    car = rec.agent_column(4)
    assert rec.agent_class[car] == AgentClass.VEHICLE
    sub = rec.select_agents([car, 0])
    assert sub.agent_ids.tolist() == [1, 4]
    with pytest.raises(KeyError, match="agent id 99"):
        rec.agent_column(99)


def test_synthetic_geometry_is_known():
    rec = straight_walkers(n=3, num_frames=10, speed=1.5)
    np.testing.assert_allclose(rec.positions[4, :, 0], 1.5 * 4 * 0.5)
    np.testing.assert_allclose(rec.positions[:, 2, 1], 4.0)
    np.testing.assert_allclose(rec.speed()[1:], 1.5)
    assert (rec.speed()[0] == 0).all()  # the first frame's velocity is unknown
    np.testing.assert_allclose(rec.heading(), 0.0)


def test_synthetic_is_seeded():
    a, b, c = random_plaza(seed=1), random_plaza(seed=1), random_plaza(seed=2)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.positions.shape != c.positions.shape or not np.array_equal(a.positions, c.positions)


def test_scene_builder_rejects_bad_presence():
    with pytest.raises(ValueError, match="first <= last"):
        SceneBuilder(10).add((0, 0), (1, 0), first=5, last=3)


def test_repr_mentions_counts():
    assert "pedestrian=3" in repr(car_passing_group()) and "vehicle=1" in repr(car_passing_group())


def test_is_vehicle_means_cars_and_cyclists_for_arrays_and_tensors():
    import torch

    codes = [AgentClass.PEDESTRIAN, AgentClass.VEHICLE, AgentClass.CYCLIST, AgentClass.PEDESTRIAN]
    expected = [False, True, True, False]
    assert is_vehicle(np.array(codes, np.int8)).tolist() == expected
    assert is_vehicle(torch.tensor(codes, dtype=torch.int8)).tolist() == expected
    assert is_vehicle(torch.tensor([codes, codes]).long()).shape == (2, 4)


def test_velocity_known_follows_a_replaced_presence():
    from dataclasses import replace

    rec = straight_walkers(n=2, num_frames=8)
    present = rec.present.copy()
    present[3:, 1] = False
    other = replace(rec, present=present)
    assert not other.velocity_known[3:, 1].any() and other.velocity_known[1:3, 1].all()
    part = rec.slice_frames(2, 8).slice_frames(0, 4)  # a slice of a slice keeps its source's status
    assert part.velocity_known[0].all()
