"""The batched core and its vector envs against the single env (the short form of
``python -m sharedspace_env.equivalence``), Gymnasium / SB3 vector semantics, seeding, bad actions,
the forecast table's disk cache and a PPO smoke run."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import sharedspace_env  # noqa: F401  (registers the ids)
from predictor.data.synthetic import random_plaza
from sharedspace_env.core import CoreSpec, SharedSpaceCore
from sharedspace_env.env import HUMAN_REPLAY_CONFIG, PAPER_CONFIG, SharedSpaceEnv
from sharedspace_env.equivalence import Comparison, check_draws, check_group, protocol_jobs, run_core, run_single
from sharedspace_env.vector import SharedSpaceVecEnv, SharedSpaceVectorEnv

PLAZA = random_plaza(50, pedestrians=18, vehicles=4, cyclists=2, seed=2)
SYNTH = {"recording": PLAZA, "scenario_protocol": "all", "split": "all"}


@pytest.fixture(scope="module")
def predictor():
    import torch

    from predictor.inference import Predictor

    torch.set_num_threads(1)
    return Predictor.load(name="pv-cg-env-holdout")


def _assert_equal(comp: Comparison) -> None:
    assert comp.episodes > 0 and comp.steps > 0
    assert comp.ok, f"core differs from the single env: {comp.mismatches[:5]}; largest: {comp.max_diff}"


# ---------------------------------------------------------------------------------------------
# equivalence with the single env on HBS test scenarios
# ---------------------------------------------------------------------------------------------
@pytest.mark.hbs
@pytest.mark.parametrize(
    "rules, forecaster, policy",
    [
        ("paper", "none", "random"),
        ("paper", "constant_velocity", "scripted"),
        ("paper", "ground_truth", "random"),
        ("paper", "pcg", "scripted"),
        ("paper", "pcg_cached", "random"),
        ("bicycle", "none", "scripted"),
        ("bicycle", "constant_velocity", "random"),
        ("bicycle", "pcg", "random"),
    ],
)
def test_core_equals_single_env_on_hbs_test_scenarios(hbs, rules, forecaster, policy, table_dir):
    config = {**(PAPER_CONFIG if rules == "paper" else {}), "forecaster": forecaster, "split": "test"}
    scenarios = SharedSpaceEnv(config={**config, "forecaster": "none"}).scenarios
    jobs, _ = protocol_jobs(scenarios, "test", (5, 15), limit=3)
    _assert_equal(check_group(config, jobs, policy, forecast_cache_dir=table_dir))


@pytest.mark.hbs
def test_core_equals_single_env_with_every_observation_option(hbs):
    config = {**PAPER_CONFIG, "forecaster": "pcg", "split": "test",
              "observation": {"closest_approach": True, "goal_arc": True, "plaza_position": True,
                              "forecast_covariance": True},
              "action": {"type": "Unicycle", "allow_reverse": True, "max_reverse_speed": 1.0},
              "other_vehicles": "observe", "reward": {"speed_dependent_intrusion": True, "off_path_weight": 0.5}}
    jobs, _ = protocol_jobs(SharedSpaceEnv(config={**config, "forecaster": "none"}).scenarios, "test", (5, 10), limit=2)
    _assert_equal(check_group(config, jobs, "random"))
    flat = {**config, "observation": {**config["observation"], "flatten": True}, "forecaster": "ground_truth",
            "action": {"type": "Unicycle", "allow_reverse": False}}
    _assert_equal(check_group(flat, jobs, "random"))


@pytest.mark.dut
@pytest.mark.parametrize("rules, forecaster, policy",
                         [("paper", "pcg_cached", "random"), ("bicycle", "pcg", "scripted"),
                          ("paper", "constant_velocity", "scripted")])
def test_core_equals_single_env_on_dut_test_scenarios_each_on_its_scene(dut, rules, forecaster, policy, table_dir):
    config = {**(PAPER_CONFIG if rules == "paper" else {}), "forecaster": forecaster, "split": "test", "dataset": "dut"}
    scenarios = SharedSpaceEnv(config={**config, "forecaster": "none"}).scenarios
    jobs, _ = protocol_jobs(scenarios, "test", (5, 10))
    assert len({scenarios[s].scene_id for s, _ in jobs}) >= 5  # many scenes in one batch
    _assert_equal(check_group(config, jobs, policy, forecast_cache_dir=table_dir))


@pytest.mark.dut
def test_human_driver_table_through_the_core_is_exact_on_dut(dut):
    from sharedspace_env.equivalence import _same_summary, human_tables

    single, core = human_tables("test", dataset="dut")
    assert _same_summary(single, core) and single["episodes"] == 10


@pytest.mark.hbs
def test_human_driver_table_through_the_core_is_exact(hbs):
    from sharedspace_env.equivalence import _same_summary, human_tables
    from sharedspace_env.metrics import format_table

    single, core = human_tables("test")
    assert _same_summary(single, core)
    assert format_table(core) == format_table(single)
    assert round(core["nav_time"][0], 2) == 16.10 and round(core["path_length"][0], 2) == 45.83


def test_core_equals_single_env_on_a_synthetic_plaza_every_action_type():
    reversing_bicycle = {"action": {"type": "ContinuousAction", "speed_range": (-2.0, 5.0)}}
    intrusion_rules = {"pedestrian_overlap": "intrusion", "other_vehicles": "collide", "goal_margin": 0.5}
    for extra, policy in (({}, "random"), ({"ego_shape": "circle"}, "scripted"), (PAPER_CONFIG, "random"),
                          (HUMAN_REPLAY_CONFIG, "zero"), (reversing_bicycle, "random"), (intrusion_rules, "scripted")):
        config = {**SYNTH, "forecaster": "ground_truth", "observation": {"forecast_covariance": True}, **extra}
        jobs = [(sid, 5) for sid in SharedSpaceEnv(config={**config, "forecaster": "none"}).scenarios.ids]
        _assert_equal(check_group(config, jobs, policy))


def test_pcg_cached_table_equals_the_single_env_and_is_cached_on_disk(tmp_path, predictor, monkeypatch):
    from sharedspace_env import forecast_cache
    from sharedspace_env.forecast_cache import PCGForecastTable

    PCGForecastTable._MEMORY.clear()
    config = {**SYNTH, **PAPER_CONFIG, "forecaster": {"type": "pcg_cached", "predictor": predictor},
              "observation": {"forecast_covariance": True}}
    jobs = [(sid, 5) for sid in SharedSpaceEnv(config={**config, "forecaster": "none"}).scenarios.ids]
    single = run_single(config, jobs, "random")
    core = run_core(config, jobs, [e.actions for e in single], forecast_cache_dir=tmp_path)
    comp = Comparison()
    for k, (a, b) in enumerate(zip(single, core, strict=True)):
        comp.add(a, b, k)
    _assert_equal(comp)
    files = list(tmp_path.glob("pcg_*.npz"))
    assert len(files) == 1
    PCGForecastTable._MEMORY.clear()
    again = PCGForecastTable(PLAZA, predictor, cache_dir=tmp_path)
    assert again.source == "disk" and len(again.mean) > 0
    files[0].write_bytes(files[0].read_bytes()[: 500])  # damaged: rebuilt, with a warning
    PCGForecastTable._MEMORY.clear()
    with pytest.warns(RuntimeWarning, match="damaged or stale"):
        rebuilt = PCGForecastTable(PLAZA, predictor, cache_dir=tmp_path)
    assert rebuilt.source == "computed"
    np.testing.assert_array_equal(rebuilt.mean, again.mean)
    np.testing.assert_array_equal(rebuilt.cov, again.cov)
    PCGForecastTable._MEMORY.clear()
    assert PCGForecastTable(PLAZA, predictor, cache_dir=tmp_path).source == "disk"
    # another version of the forecasting code (e.g. the history definition): a new table, not the old one
    monkeypatch.setattr(forecast_cache, "_CODE_HASH", ["0" * 64])
    PCGForecastTable._MEMORY.clear()
    assert PCGForecastTable(PLAZA, predictor, cache_dir=tmp_path).source == "computed"
    assert len(list(tmp_path.glob("pcg_*.npz"))) == 2


def _multi_scene_dataset():
    import dataclasses

    from predictor.data import Dataset

    scenes = []
    for seed, name, shift in ((1, "north", 0.0), (2, "south", 0.0), (3, "east", 500.0)):  # east: another plaza
        rec = random_plaza(40, pedestrians=12, vehicles=3, seed=seed)
        scenes.append(dataclasses.replace(rec, scene_id=name, source=f"synthetic scene {name}",
                                          positions=rec.positions + np.array([shift, 0.0])))
    return Dataset(name="plazas", scenes=scenes, split_mode="scene",
                   scene_splits={"train": ("north",), "validation": ("east",), "test": ("south",)})


@pytest.mark.parametrize("forecaster", ["pcg_cached", "pcg", "ground_truth"])
def test_core_equals_single_env_on_a_multi_scene_dataset(tmp_path, predictor, forecaster):
    """Every scenario runs on its own scene (recording, plaza, forecasts) inside one batch."""
    config = {**PAPER_CONFIG, "dataset": _multi_scene_dataset(), "split": "all",
              "forecaster": {"type": forecaster, **({"predictor": predictor} if forecaster != "ground_truth" else {})},
              "observation": {"forecast_covariance": True, "plaza_position": True}}
    scenarios = SharedSpaceEnv(config={**config, "forecaster": "none"}).scenarios
    jobs, _ = protocol_jobs(scenarios, "all", (5, 8))
    assert {scenarios[s].scene_id for s, _ in jobs} == {"north", "south", "east"}
    single = run_single(config, jobs, "random")
    core = run_core(config, jobs, [e.actions for e in single], forecast_cache_dir=tmp_path)
    comp = Comparison()
    for k, (a, b) in enumerate(zip(single, core, strict=True)):
        comp.add(a, b, k)
    _assert_equal(comp)
    assert {i["scene_id"] for e in core for i in e.infos} == {"north", "south", "east"}
    if forecaster == "pcg_cached":
        assert len(list(tmp_path.glob("pcg_*.npz"))) == 3  # one table per scene


def test_pcg_table_rows_are_the_single_envs_memo_rows(tmp_path, predictor):
    config = {**SYNTH, **PAPER_CONFIG, "forecaster": {"type": "pcg_cached", "predictor": predictor}}
    env = SharedSpaceEnv(config=config)
    core = SharedSpaceCore(CoreSpec.from_env_config(config), 1, forecast_cache_dir=tmp_path)
    crowd, fc = core.crowd.table, core.forecaster
    compared = 0
    for i, sid in enumerate(core.scenario_table.ids[:2]):
        env.reset(options={"scenario_id": int(sid)})
        for r in range(env.start_frame, env.start_frame + env.max_steps + 1):
            peds, mean, cov = env.forecaster._row(env, r)  # the single env's memoised row (float32)
            g = crowd.offsets[i] + r
            idx = fc.row_index[g, crowd.slot_of[g, peds]]
            assert (idx >= 0).all()
            np.testing.assert_array_equal(fc.mean[idx], mean)
            np.testing.assert_array_equal(fc.cov[idx], cov)
            compared += len(peds)
    assert compared > 200


def test_batch_predictor_equals_one_call_per_scene(predictor):
    from sharedspace_env.forecast_cache import BatchPredictor

    rng = np.random.default_rng(0)
    B, M = 12, 9
    pos = rng.uniform(0, 30, (B, 6, M, 2))
    pres = rng.uniform(size=(B, 6, M)) < 0.9
    cls = rng.choice([0, 0, 0, 1, 2], size=(B, M))
    pres[:, -1] &= rng.uniform(size=(B, M)) < np.linspace(0.15, 1.0, B)[:, None]  # scenes of 0 to 9 pedestrians
    tg = pres[:, -1] & (cls == 0)
    batch = BatchPredictor(predictor)
    assert batch.batched
    mean, cov = batch.predict(pos, pres, cls, tg)
    for b in range(B):
        m, c = predictor.predict(pos[b : b + 1], pres[b : b + 1], cls[b : b + 1], tg[b : b + 1])
        np.testing.assert_array_equal(mean[b], m[0])
        np.testing.assert_array_equal(cov[b], c[0])


@pytest.mark.hbs
def test_seeded_scenario_draws_are_the_single_envs(hbs):
    config = {**PAPER_CONFIG, "forecaster": "none", "split": "validation", "random_start_frames": 8}
    assert check_draws(config, [0, 1, 2, 3, 17], resets=4) == []


# ---------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------
def test_core_reads_the_env_config_schema_nested_and_deprecated_flat():
    nested = {"observation": {"max_pedestrians": 7, "sensor_range": 9.0, "flatten": True, "goal_arc": True},
              "forecaster": {"type": "constant_velocity"}}
    spec = CoreSpec.from_env_config({**SYNTH, **nested})
    got = (spec.max_pedestrians, spec.sensor_range, spec.flatten, spec.goal_arc, spec.forecaster)
    assert got == (7, 9.0, True, True, "constant_velocity")
    assert spec.observation_space == SharedSpaceEnv(config={**SYNTH, **nested}).observation_space
    pcg = CoreSpec.from_env_config({**SYNTH, "forecaster": {"type": "pcg", "context_range": 20.0}})
    assert pcg.context_range == 20.0
    with pytest.warns(DeprecationWarning, match="is deprecated"):  # the env's own mapping
        flat = CoreSpec.from_env_config({**SYNTH, "max_pedestrians": 7, "flatten": True})
    assert (flat.max_pedestrians, flat.flatten) == (7, True)
    alias = CoreSpec.from_env_config({"dataset": PLAZA, "scenario_protocol": "all", "split": "all"})
    assert alias.recording is PLAZA and len(alias.recordings) == 1
    paper = CoreSpec.from_env_config({**SYNTH}, env="SharedSpacePaper-v0")
    assert (paper.action_type, paper.ego_shape, paper.other_vehicles) == ("Unicycle", "circle", "ignore")
    with pytest.raises(KeyError, match="contxt_range"):
        CoreSpec.from_env_config({**SYNTH, "forecaster": {"type": "pcg", "contxt_range": 3}})
    with pytest.raises(KeyError, match="sensor_rang"):  # the env's own validation
        CoreSpec.from_env_config({**SYNTH, "observation": {"sensor_rang": 3}})
    with pytest.raises(ValueError, match="unknown pedestrian model 'replya'.*did you mean 'replay'"):
        CoreSpec.from_env_config({**SYNTH, "pedestrians": "replya"})
    with pytest.raises(ValueError, match="did you mean 'SharedSpacePaper-v0'"):
        CoreSpec.from_env_config(SYNTH, env="SharedSpacePapr-v0")


# ---------------------------------------------------------------------------------------------
# the Gymnasium vector env
# ---------------------------------------------------------------------------------------------
def _sync(config, n, mode):
    from gymnasium.vector import SyncVectorEnv

    return SyncVectorEnv([lambda: gym.make("SharedSpace-v0", config=config) for _ in range(n)], autoreset_mode=mode)


def _same(a, b, path="") -> None:
    """Structure, dtypes and values (numbers to 1e-9) of two vector-env outputs."""
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys {sorted(set(a) ^ set(b))}"
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert b.dtype == object and a.shape == b.shape, path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.shape == b.shape and a.dtype == b.dtype, f"{path}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
        if a.dtype.kind in "fc":
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-9, err_msg=path)
        else:
            np.testing.assert_array_equal(b, a, err_msg=path)
    else:
        assert a == b or (a is None and b is None), f"{path}: {a!r} vs {b!r}"


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_vector_env_matches_gymnasium_sync_vector_env(mode):
    from gymnasium.vector import AutoresetMode

    config = {**SYNTH, "forecaster": "constant_velocity", "random_start_frames": 6}
    n = 4
    ours = gym.make_vec("SharedSpace-v0", num_envs=n, vectorization_mode="vector_entry_point", config=config,
                        autoreset_mode=mode)
    theirs = _sync(config, n, AutoresetMode(mode))
    assert ours.metadata["autoreset_mode"] == AutoresetMode(mode)
    assert ours.observation_space == theirs.observation_space and ours.action_space == theirs.action_space
    oa, ia = theirs.reset(seed=[3, 1, 4, 1])
    ob, ib = ours.reset(seed=[3, 1, 4, 1])
    _same(oa, ob)
    _same(ia, ib)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(120):  # long enough for several episodes to end and be reset
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        ra, rb = theirs.step(a), ours.step(a)
        for x, y in zip(ra, rb, strict=True):
            _same(x, y)
        ends += int((ra[2] | ra[3]).sum())
        assert rb[0] in ours.observation_space
    assert ends >= n
    ours.close()
    theirs.close()


def test_paper_vector_env_id_has_the_paper_rules():
    envs = gym.make_vec("SharedSpacePaper-v0", num_envs=2, vectorization_mode="vector_entry_point", config=SYNTH)
    single = gym.make("SharedSpacePaper-v0", config=SYNTH)
    assert envs.unwrapped.core.spec.action_type == "Unicycle" and envs.unwrapped.config["ego_shape"] == "circle"
    assert envs.single_observation_space == single.observation_space
    obs, info = envs.reset(seed=[4, 9])
    o1, i1 = single.reset(seed=9)
    assert info["scenario_id"][1] == i1["scenario_id"] and info["scene_id"][1] == i1["scene_id"]
    np.testing.assert_allclose(obs["ego"][1], o1["ego"], rtol=0, atol=1e-6)
    envs.close()
    single.close()


def test_vector_env_ids_options_masks_and_seeding():
    config = {**SYNTH, "forecaster": "none"}
    envs = gym.make_vec("sharedspace_env:SharedSpace-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        config=config)
    assert isinstance(envs.unwrapped, SharedSpaceVectorEnv) and envs.num_envs == 3
    obs, info = envs.reset(seed=5, options={"scenario_id": [0, 2, None], "start_frame": 6})
    assert info["scenario_id"][:2].tolist() == [0, 2] and (info["start_frame"] == 6).all()
    assert info["_scenario_id"].all()
    single = SharedSpaceEnv(config=config)
    o2, i2 = single.reset(seed=7, options={"start_frame": 6})  # env 2 was seeded with 5 + 2 and drew its scenario
    assert i2["scenario_id"] == info["scenario_id"][2]
    np.testing.assert_allclose(obs["pedestrians"][2], o2["pedestrians"], rtol=0, atol=1e-12)
    # per-env reproducibility: the same seeds give the same rollout, whatever happened before
    def rollout():
        out = [envs.reset(seed=[11, 12, 13])[0]]
        rng = np.random.default_rng(1)
        for _ in range(25):
            out.append(envs.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))[0])
        return out

    first = rollout()
    envs.reset(seed=99)
    for a, b in zip(first, rollout(), strict=True):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
    # a reset mask resets only some envs and keeps the others' observations
    before, _ = envs.reset(seed=[1, 2, 3])
    after, info = envs.reset(seed=[None, 8, None], options={"reset_mask": np.array([False, True, False])})
    assert info["_scenario_id"].tolist() == [False, True, False]
    for k in before:
        np.testing.assert_array_equal(after[k][[0, 2]], before[k][[0, 2]])
    with pytest.raises(KeyError, match="did you mean 'scenario_id'"):
        envs.reset(options={"scenario": 1})
    with pytest.raises(ValueError, match="has 2 entries for 3 envs"):
        envs.reset(options={"scenario_id": [0, 2]})
    with pytest.raises(KeyError, match="env 1: scenario id 999 does not exist"):
        envs.reset(options={"scenario_id": [0, 999, 0]})
    with pytest.raises(ValueError, match="env 0: start_frame 2 is outside"):
        envs.reset(options={"start_frame": 2})
    envs.close()


def test_vector_env_refuses_bad_actions_naming_the_env():
    envs = SharedSpaceVectorEnv(3, {**SYNTH, "forecaster": "none"})
    envs.reset(seed=0)
    bad = np.zeros((3, 2), np.float32)
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"the action of env 2 must be finite, got \[0.0, nan\]"):
        envs.step(bad)
    bad[2, 1] = np.inf
    with pytest.raises(ValueError, match="env 2 must be finite"):
        envs.step(bad)
    with pytest.raises(ValueError, match=r"shape \(3, 2\).*got \(3,\)"):
        envs.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match=r"shape \(3, 2\).*got \(2, 2\)"):
        envs.step(np.zeros((2, 2), np.float32))
    obs, *_ = envs.step(np.full((3, 2), 5.0, np.float32))  # finite values out of range are clipped
    assert obs in envs.observation_space
    with pytest.raises(ValueError, match="does not render"):
        SharedSpaceVectorEnv(1, SYNTH, render_mode="rgb_array")
    with pytest.raises(TypeError, match="did you mean 'autoreset_mode'"):
        SharedSpaceVectorEnv(1, SYNTH, autorest_mode="NextStep")


def test_vector_env_disabled_autoreset_refuses_stepping_an_ended_episode():
    envs = SharedSpaceVectorEnv(2, {**SYNTH, "forecaster": "none"}, autoreset_mode="Disabled")
    envs.reset(seed=0)
    for _ in range(200):
        _, _, term, trunc, _ = envs.step(np.array([[1.0, 1.0], [1.0, -1.0]], np.float32))
        if (term | trunc).any():
            break
    assert (term | trunc).any()
    with pytest.raises(RuntimeError, match="is over"):
        envs.step(np.zeros((2, 2), np.float32))


def test_vector_env_under_gymnasium_vector_wrappers():
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    envs = RecordEpisodeStatistics(SharedSpaceVectorEnv(4, {**SYNTH, "forecaster": "none"}))
    envs.reset(seed=0)
    episodes = 0
    for _ in range(150):
        _, _, term, trunc, info = envs.step(np.tile([[1.0, 0.6]], (4, 1)).astype(np.float32))
        if "episode" in info:
            episodes += int(info["_episode"].sum())
            assert (info["episode"]["l"][info["_episode"]] > 0).all()
    assert episodes >= 2


# ---------------------------------------------------------------------------------------------
# the SB3 VecEnv adapter
# ---------------------------------------------------------------------------------------------
def test_sb3_adapter_matches_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    config = {**SYNTH, "forecaster": "ground_truth", "random_start_frames": 4}
    n = 3
    ours = SharedSpaceVecEnv(config, n_envs=n, seed=10)
    theirs = DummyVecEnv([lambda: gym.make("SharedSpace-v0", config=config) for _ in range(n)])
    theirs.seed(10)
    _same(theirs.reset(), ours.reset())
    for a, b in zip(theirs.reset_infos, ours.reset_infos, strict=True):
        assert a.keys() == b.keys()
    rng = np.random.default_rng(2)
    dones = 0
    for _ in range(100):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        oa, ra, da, ia = theirs.step(a)
        ob, rb, db, ib = ours.step(a)
        _same(oa, ob)
        assert ra.dtype == rb.dtype == np.float32 and np.allclose(ra, rb, atol=1e-6) and (da == db).all()
        for x, y in zip(ia, ib, strict=True):
            assert x.keys() == y.keys()
            for k in x:
                if k == "terminal_observation":
                    _same(x[k], y[k])
                elif k != "rewards":
                    assert x[k] == pytest.approx(y[k], abs=1e-9) if isinstance(x[k], float) else x[k] == y[k], k
        for x, y in zip(theirs.reset_infos, ours.reset_infos, strict=True):
            assert x["scenario_id"] == y["scenario_id"] and x["start_frame"] == y["start_frame"]
        dones += int(da.sum())
    assert dones >= n
    assert ours.get_attr("render_mode") == [None] * n and ours.env_is_wrapped(object) == [False] * n
    assert ours.get_attr("data_dt") == [0.5] * n


def test_sb3_adapter_without_step_infos_gives_the_same_steps_episodes_and_ended_infos():
    from stable_baselines3.common.vec_env import VecMonitor

    config = {**SYNTH, **PAPER_CONFIG, "forecaster": "constant_velocity", "random_start_frames": 4,
              "timeout_margin": 0.0}
    n = 6
    full = VecMonitor(SharedSpaceVecEnv(config, n_envs=n, seed=4), info_keywords=("is_success",))
    lean = VecMonitor(SharedSpaceVecEnv(config, n_envs=n, seed=4, step_infos=False), info_keywords=("is_success",))
    _same(full.reset(), lean.reset())
    rng = np.random.default_rng(5)
    ended = timeouts = 0
    for _ in range(80):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        oa, ra, da, ia = full.step(a)
        ob, rb, db, ib = lean.step(a)
        _same(oa, ob)
        assert (ra == rb).all() and (da == db).all()
        for i in range(n):
            if not da[i]:
                assert ib[i] == {}
                continue
            x, y = dict(ia[i]), dict(ib[i])
            _same(x.pop("terminal_observation"), y.pop("terminal_observation"))
            x["episode"], y["episode"] = dict(x["episode"]), dict(y["episode"])
            x["episode"].pop("t"), y["episode"].pop("t")  # the monitor's wall time
            assert list(x) == list(y) and x == y  # the same entries in the same order
            ended += 1
            timeouts += y["TimeLimit.truncated"]
        for x, y in zip(full.venv.reset_infos, lean.venv.reset_infos, strict=True):
            assert x == y
    assert ended >= n and timeouts >= 1  # episodes ended, some by the time limit


def test_core_without_forecast_diagnostics_steps_the_same_episodes_without_them():
    config = {**SYNTH, **PAPER_CONFIG, "forecaster": "ground_truth", "observation": {"forecast_covariance": True},
              "random_start_frames": 4, "timeout_margin": 0.0}
    spec = CoreSpec.from_env_config(config)
    scored, lean = SharedSpaceCore(spec, 5), SharedSpaceCore(spec, 5, forecast_diagnostics=False)
    ra, rb = scored.reset(seeds=list(range(5))), lean.reset(seeds=list(range(5)))
    _same(ra.obs, rb.obs)
    rng = np.random.default_rng(3)
    ended = 0
    for _ in range(60):
        a = rng.uniform(-1, 1, (5, 2))
        x, y = scored.step(a, autoreset="same_step"), lean.step(a, autoreset="same_step")
        _same(x.obs, y.obs)
        assert (x.reward == y.reward).all() and (x.terminated == y.terminated).all()
        assert (x.truncated == y.truncated).all()
        assert "forecast_scores" not in y.info and "collision_forecast" not in y.info
        assert ("forecast_scores" in x.info) == bool((x.terminated | x.truncated).any())
        xi = {k: v for k, v in x.info.items() if k not in ("forecast_scores", "collision_forecast")}
        _same(xi, y.info)
        assert (x.reset is None) == (y.reset is None)
        if x.reset is not None:
            assert (x.reset.envs == y.reset.envs).all()
            _same(x.reset.obs, y.reset.obs)
            _same({k: v for k, v in x.reset.info.items() if k != "collision_forecast"}, y.reset.info)
            assert "collision_forecast" not in y.reset.info
        ended += int((x.terminated | x.truncated).sum())
    assert ended >= 5  # episodes ended, and the scored core scored them


def test_info_dicts_are_the_per_env_dicts_of_the_info_arrays():
    from sharedspace_env.core import INFO_KEYS, REWARD_TERMS, info_dicts

    core = SharedSpaceCore(CoreSpec.from_env_config({**SYNTH, "forecaster": "constant_velocity"}), 5)
    core.reset(None, seeds=list(range(5)))
    rng = np.random.default_rng(1)
    scored = 0
    for _ in range(60):
        res = core.step(rng.uniform(-1, 1, (5, 2)), autoreset="same_step")
        info = res.info
        for i, d in enumerate(info_dicts(info, 5)):
            want = {}
            for k in INFO_KEYS:  # the single env's order, the reward terms and forecast scores last
                if k in info and k not in ("rewards", "forecast_scores"):
                    v = info[k]
                    want[k] = {s: a.tolist()[i] for s, a in v.items()} if isinstance(v, dict) else v.tolist()[i]
            want["rewards"] = {k: info["rewards"][k].tolist()[i] for k in REWARD_TERMS if k in info["rewards"]}
            if info.get("forecast_scores") is not None and info["forecast_scores"][i] is not None:
                want["forecast_scores"] = info["forecast_scores"][i]
                scored += 1
            assert list(d) == list(want) and d == want
            assert [type(v) for v in d.values()] == [type(v) for v in want.values()]
    assert scored >= 1


def test_ppo_trains_saves_reloads_and_evaluates_on_the_sb3_adapter(tmp_path):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.normalize import MaskedVecNormalize

    torch.set_num_threads(1)
    config = {**SYNTH, **PAPER_CONFIG, "forecaster": "constant_velocity",
              "observation": {"max_pedestrians": 8, "max_vehicles": 3}}
    venv = MaskedVecNormalize(VecMonitor(SharedSpaceVecEnv(config, n_envs=4, seed=0), info_keywords=("is_success",)))
    model = PPO("MultiInputPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    path = tmp_path / "ppo.zip"
    model.save(path)
    stats = venv.stats_dict()
    eval_env = MaskedVecNormalize(VecMonitor(SharedSpaceVecEnv(config, n_envs=2, seed=1)), training=False,
                                  norm_reward=False)
    eval_env.load_stats_dict(stats)
    loaded = PPO.load(path, env=eval_env, device="cpu")
    a1, _ = model.predict(eval_env.reset(), deterministic=True)
    mean, std = evaluate_policy(loaded, eval_env, n_eval_episodes=4, deterministic=True)
    assert np.isfinite(mean) and np.isfinite(std)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obs = eval_env.reset()
    a2, _ = loaded.predict(obs, deterministic=True)
    assert a2.shape == (2, 2) and np.isfinite(a2).all() and a1.shape == a2.shape


def test_a_crowd_model_plugs_in_and_every_consumer_reads_it():
    """The core sees the crowd only through its CrowdModel: a model that keeps every agent 1 km away
    leaves no one to observe, forecast or collide with."""
    from sharedspace_env.crowd import CROWD_MODELS, ReplayCrowd

    class FarAway(ReplayCrowd):
        OPTIONS = frozenset({"offset"})

        def __init__(self, table, num_envs, substeps, spec=None, **options):
            super().__init__(table, num_envs, substeps, spec, **options)  # checks the options
            self.offset = float(options.get("offset", 1000.0))

        def _moved(self, state):
            state.positions = state.positions + self.offset
            return state

        def decision_state(self, envs=None):
            return self._moved(super().decision_state(envs))

        def advance(self, ego):
            step = super().advance(ego)
            step.tick_positions = step.tick_positions + self.offset
            step.decision = self._moved(step.decision)
            return step

        def history(self, state, obs_len):
            pos, present = super().history(state, obs_len)
            return pos + self.offset, present

    CROWD_MODELS["far_away"] = FarAway
    try:
        # a huge ego (after the scenarios were chosen, so no start is degenerate): contacts everywhere
        import dataclasses

        config = {**SYNTH, "forecaster": "ground_truth", "ego_shape": "circle"}
        huge = lambda cfg: dataclasses.replace(CoreSpec.from_env_config(cfg), ego_radius=40.0)  # noqa: E731
        near = SharedSpaceCore(huge(config), 4)
        far_config = {**config, "pedestrians": {"type": "far_away", "offset": 1000.0}}
        far = SharedSpaceCore(huge(far_config), 4)
        a, b = near.reset(seeds=[0, 1, 2, 3]), far.reset(seeds=[0, 1, 2, 3])
        assert a.obs["pedestrians_mask"].any() and a.info["collision"].any()
        assert not b.obs["pedestrians_mask"].any() and not b.info["collision"].any()
        assert (b.info["min_distance"] > 900).all()
        out = far.step(np.zeros((4, 2)), autoreset="disabled")
        assert not out.obs["pedestrians_mask"].any() and not out.info["collision"].any()
        with pytest.raises(ValueError, match="unknown options"):
            SharedSpaceCore(CoreSpec.from_env_config({**config, "pedestrians": {"type": "far_away", "ofset": 1.0}}), 1)
    finally:
        del CROWD_MODELS["far_away"]


@pytest.mark.parametrize("rules", ["paper", "bicycle"])
def test_the_replayed_crowd_leaves_out_of_the_tick_checks_only_agents_out_of_the_egos_reach(rules):
    """The broad phase of the contact checks between decision frames: every agent it leaves out stays
    farther than ``EgoTrack.reach`` from the ego at every tick, and the agents it keeps have the full
    list's tick positions."""
    import dataclasses

    config = {**(PAPER_CONFIG if rules == "paper" else {}), **SYNTH, "forecaster": "none"}
    core = SharedSpaceCore(CoreSpec.from_env_config(config), 16)
    core.reset(seeds=list(range(16)))
    crowd, advance = core.crowd, type(core.crowd).advance
    left_out, kept = [], []

    def checked_advance(ego):
        row = crowd._row.copy()
        full = advance(crowd, dataclasses.replace(ego, reach=np.inf))
        crowd._row = row
        step = advance(crowd, ego)
        spec = core.spec  # reach covers the ego's outline and the largest agent
        outline = spec.ego_radius if spec.ego_shape == "circle" else np.hypot(spec.ego_length, spec.ego_width) / 2
        assert outline + max(spec.pedestrian_radius, spec.vehicle_radius, spec.cyclist_radius) <= ego.reach < np.inf
        full_pairs = full.tick_env * 1000 + full.tick_slot
        step_pairs = step.tick_env * 1000 + step.tick_slot
        out = ~np.isin(full_pairs, step_pairs)
        rel = full.tick_positions - ego.positions[:-1][:, full.tick_env]  # (S - 1, P, 2)
        assert (np.hypot(rel[..., 0], rel[..., 1]).min(axis=0)[out] > ego.reach).all()
        where = np.searchsorted(full_pairs, step_pairs)
        np.testing.assert_array_equal(step.tick_positions, full.tick_positions[:, where])
        np.testing.assert_array_equal(step.tick_class, full.tick_class[where])
        left_out.append(int(out.sum()))
        kept.append(len(step_pairs))
        return step

    crowd.advance = checked_advance
    rng = np.random.default_rng(0)
    for _ in range(40):
        core.step(rng.uniform(-1, 1, (16, 2)), autoreset="same_step")
    assert sum(left_out) > 0 and sum(kept) > 0  # both sides of the test were exercised


def test_core_state_is_independent_per_env_and_memory_flat():
    import gc

    core = SharedSpaceCore(CoreSpec.from_env_config({**SYNTH, "forecaster": "constant_velocity"}), 8)
    core.reset(seeds=list(range(8)))
    rng = np.random.default_rng(0)
    for _ in range(300):
        core.step(rng.uniform(-1, 1, (8, 2)), autoreset="same_step")
    gc.collect()
    objects = len(gc.get_objects())
    for _ in range(1500):
        core.step(rng.uniform(-1, 1, (8, 2)), autoreset="same_step")
    gc.collect()
    assert len(gc.get_objects()) - objects < 500, "Python objects accumulate across steps"
