"""Benchmark metrics: Clopper-Pearson intervals and the episode definitions."""

from __future__ import annotations

import numpy as np
import pytest

from sharedspace_env.metrics import EpisodeRecord, clopper_pearson, format_table, summarize


def test_clopper_pearson_closed_forms_and_known_values():
    n = 58
    lo, hi = clopper_pearson(0, n)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / n), abs=1e-9)
    lo, hi = clopper_pearson(n, n)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / n), abs=1e-9)
    assert clopper_pearson(5, 10) == pytest.approx((0.187086, 0.812914), abs=1e-6)
    assert clopper_pearson(1, 20) == pytest.approx((0.001265, 0.248733), abs=1e-6)
    for k in range(0, 31, 3):  # symmetry
        lo, hi = clopper_pearson(k, 30)
        lo2, hi2 = clopper_pearson(30 - k, 30)
        assert lo == pytest.approx(1 - hi2, abs=1e-9) and hi == pytest.approx(1 - lo2, abs=1e-9)
    with pytest.raises(ValueError):
        clopper_pearson(3, 2)


def info(step, d, speed, travelled=0.0, **flags):
    base = dict(scenario_id=7, step=step, is_success=False, collision=False, vehicle_collision=False,
                out_of_bounds=False, timeout=False)
    base.update(flags)
    return {**base, "min_distance": d, "intrusion": d < 1.0, "speed": speed, "distance_travelled": travelled}


def test_episode_record_definitions():
    infos = [
        info(0, 0.5, 2.0),  # reset state: an intrusion
        info(1, 3.0, 1.0, 1.0),
        info(2, 0.8, 1.5, 2.0),  # intrusion
        info(3, 0.1, 9.9, 3.0, is_success=True),  # the final state is not a decision state
    ]
    r = EpisodeRecord.from_infos(infos, dt=0.5)
    assert r.steps == 3 and r.success and r.nav_time == 1.0 and r.path_length == 3.0
    assert r.intrusion_ratio == pytest.approx(100 * 2 / 3)
    np.testing.assert_allclose(r.intrusion_distances, [0.5, 0.8])
    np.testing.assert_allclose(r.intrusion_speeds, [2.0, 1.5])
    failed = EpisodeRecord.from_infos([info(0, 5.0, 1.0), info(1, -0.1, 1.0, 0.5, collision=True)], dt=0.5)
    s = summarize([r, failed])
    assert s["success"]["rate"] == 0.5 and s["collision"]["count"] == 1
    assert s["nav_time"] == (1.0, 0.0)  # successful episodes only
    assert s["intrusion_ratio"][0] == pytest.approx((100 * 2 / 3 + 0.0) / 2)
    assert s["intrusion_min_distance"][0] == pytest.approx(0.65)
    assert "nav time (s)" in format_table(s)
    # the collision ends at 1.0 m/s (info's speed of the last step): not a standing car
    assert failed.final_speed == 1.0 and s["collision_speed"] == (1.0, 0.0) and s["collisions_standing"] == 0
    walked_into = EpisodeRecord.from_infos([info(0, 5.0, 0.0), info(1, -0.1, -0.2, 0.0, collision=True)], dt=0.5)
    s = summarize([r, failed, walked_into])
    assert s["collisions_standing"] == 1 and s["collision_speed"] == (pytest.approx(0.6), pytest.approx(0.4))
    backing = EpisodeRecord.from_infos([info(0, 5.0, -4.0), info(1, -0.1, -4.0, 2.0, collision=True)], dt=0.5)
    assert summarize([backing, walked_into])["collisions_reversing"] == 1
    assert "collisions below 0.5 m/s" in format_table(s) and "1/2" in format_table(s)
    with pytest.raises(ValueError):
        EpisodeRecord.from_infos(infos[:1], dt=0.5)
