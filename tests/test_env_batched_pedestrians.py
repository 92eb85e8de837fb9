"""The batched core with reactive pedestrians (``config["pedestrians"]``) against the single env: the same
pedestrian model functions, every observation, reward and info value (the short form of
``python -m sharedspace_env.equivalence --pedestrians yield,social_force``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sharedspace_env  # noqa: F401  (registers the ids)
from predictor.data.synthetic import random_plaza
from sharedspace_env.env import PAPER_CONFIG, SharedSpaceEnv
from sharedspace_env.equivalence import Comparison, human_tables, protocol_jobs, run_core, run_single

PLAZA = random_plaza(50, pedestrians=18, vehicles=4, cyclists=2, seed=2)
SYNTH = {"recording": PLAZA, "scenario_protocol": "all", "split": "all"}


def _assert_equal(comp: Comparison) -> None:
    assert comp.episodes > 0 and comp.steps > 0
    assert comp.ok, f"core differs from the single env: {comp.mismatches[:5]}; largest: {comp.max_diff}"


@pytest.mark.hbs
@pytest.mark.parametrize("model", ["yield", "social_force"])
@pytest.mark.parametrize(
    "rules, forecaster, policy",
    [
        ("paper", "none", "zero"),  # the stopped car: the pedestrians walk around it or wait
        ("paper", "pcg_cached", "zero"),  # rows off the recording forecast afresh
        ("paper", "ground_truth", "scripted"),
        ("bicycle", "pcg", "random"),
    ],
)
def test_core_equals_single_env_with_reactive_pedestrians(hbs, model, rules, forecaster, policy, table_dir):
    config = {**(PAPER_CONFIG if rules == "paper" else {}), "forecaster": forecaster, "split": "test",
              "pedestrians": model}
    scenarios = SharedSpaceEnv(config={**config, "forecaster": "none"}).scenarios
    jobs, _ = protocol_jobs(scenarios, "test", (5, 15), limit=3)
    single = run_single(config, jobs, policy)
    core = run_core(config, jobs, [e.actions for e in single], forecast_cache_dir=table_dir)
    comp = Comparison()
    for k, (a, b) in enumerate(zip(single, core, strict=True)):
        comp.add(a, b, k)
    _assert_equal(comp)
    if policy == "zero":  # not vacuous: around the stopped car the crowd left its recording
        assert max(e.infos[-1]["pedestrians"]["max_deviation"] for e in single) > 0.5


@pytest.mark.hbs
def test_core_stopped_car_moves_the_crowd(hbs):
    from sharedspace_env.core import CoreSpec, SharedSpaceCore, info_dicts

    config = {**PAPER_CONFIG, "forecaster": "constant_velocity", "split": "test", "pedestrians": "social_force"}
    core = SharedSpaceCore(CoreSpec.from_env_config(config), 4)
    ids = [int(i) for i in core.spec.scenarios.split_ids("test")[:4]]
    core.reset(seeds=[0] * 4, scenario_ids=ids)
    for _ in range(30):
        out = core.step(np.zeros((4, 2)), autoreset="disabled")
        if (out.terminated | out.truncated).any():
            break
    infos = info_dicts(out.info, 4)
    assert max(i["pedestrians"]["max_deviation"] for i in infos) > 0.5
    assert all(i["pedestrians"]["model"] == "social_force" for i in infos)


@pytest.mark.hbs
def test_core_human_table_is_the_single_envs_among_reactive_pedestrians(hbs):
    single, core = human_tables("test", pedestrians="yield")
    assert core["pedestrian_deviation"] == {"mean": 0.0, "max": 0.0, "deviated_share": 0.0}
    for key in ("success", "nav_time", "path_length", "intrusion_ratio", "intrusion_min_distance", "intrusion_speed"):
        assert core[key] == single[key], key


def test_vector_env_with_reactive_pedestrians_matches_gymnasium_sync_vector_env():
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    config = {**SYNTH, "forecaster": "constant_velocity", "pedestrians": "social_force", "ego_radius": 3.0,
              "ego_shape": "circle", "pedestrian_overlap": "intrusion"}
    n = 3
    ours = gym.make_vec("SharedSpace-v0", num_envs=n, vectorization_mode="vector_entry_point", config=config,
                        autoreset_mode="NextStep")
    theirs = SyncVectorEnv([lambda: gym.make("SharedSpace-v0", config=config) for _ in range(n)],
                           autoreset_mode=AutoresetMode.NEXT_STEP)
    oa, ia = theirs.reset(seed=[5, 6, 7])
    ob, ib = ours.reset(seed=[5, 6, 7])
    rng = np.random.default_rng(1)
    moved = 0.0
    for _ in range(60):  # braking, with some steering: cars the pedestrians must walk around
        a = np.stack([np.full(n, -1.0), rng.uniform(-1, 1, n)], -1).astype(np.float32)
        (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) = theirs.step(a), ours.step(a)
        for k in oa:
            np.testing.assert_allclose(ob[k], oa[k], rtol=0, atol=1e-6, err_msg=k)
        np.testing.assert_allclose(rb, ra, rtol=0, atol=1e-9)
        assert (ta == tb).all() and (ua == ub).all()
        np.testing.assert_allclose(ib["pedestrians"]["max_deviation"], ia["pedestrians"]["max_deviation"], atol=1e-9)
        moved = max(moved, float(ia["pedestrians"]["max_deviation"].max()))
    assert moved > 0.0
    ours.close()
    theirs.close()
