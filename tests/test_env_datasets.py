"""The env on any dataset: scenarios over several scenes, degenerate scenarios left out and counted, the
data-rate rule, DUT's scenario split and human drivers, the CLIs with --data, and the env-holdout against
the frames the env's own test episodes read."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from predictor.data import AgentClass, DataError, Dataset, RateMismatch, load_dataset, resample
from predictor.data.driving import (
    FORECAST_HORIZON,
    HBS_PROTOCOL,
    ScenarioProtocol,
    reach_end,
    reachable_frames,
    scenario_cars,
    windows_touching,
)
from predictor.data.synthetic import SceneBuilder, random_plaza, write_csv
from sharedspace_env.__main__ import main
from sharedspace_env.env import PAPER_CONFIG, SharedSpaceEnv, build_scenarios
from sharedspace_env.scenarios import ScenarioSet, start_check


def degenerate_scene():
    """Car 0 drives 20 m; car 1 is parked (starts on its goal); car 2 starts with a pedestrian 2.5 m ahead
    of its centre (inside the 4.5 m rectangle, clear of the 1 m circle); car 3 is recorded over 5 frames."""
    b = SceneBuilder(20)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((30.0, 10.0), (0.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((0.0, -20.0), (2.0, 0.0), cls=AgentClass.VEHICLE)  # at frame 5: (5, -20), heading +x
    b.add((7.5, -20.0), (0.0, 0.0))  # the pedestrian 2.5 m ahead of car 2 at its start
    b.add((-10.0, 15.0), (1.0, 0.0), cls=AgentClass.VEHICLE, first=3, last=7)
    b.add((10.0, 5.0), (0.0, -0.5))
    return b.build()


def test_degenerate_scenarios_are_left_out_and_counted_with_their_reason():
    rec = degenerate_scene()
    rectangle = SharedSpaceEnv(config={"dataset": rec, "scenario_protocol": "all", "split": "all",
                                       "forecaster": "none", "scenario_id": 0})
    sset = rectangle.scenarios
    assert sset.ids.tolist() == [0]  # ids keep their numbers
    reasons = {e.scenario_id: e.reason for e in sset.excluded}
    assert set(reasons) == {1, 2, 3}
    assert "inside the 2 m goal radius" in reasons[1] and "0.00 m from its goal" in reasons[1]
    assert reasons[2].startswith("starts overlapping a pedestrian")
    assert reasons[3] == "recorded over 5 frames (needs 7)"
    assert sset.excluded_counts() == {"inside the goal radius": 1, "overlapping a pedestrian": 1, "too short": 1}
    text = sset.summary()
    assert "left out: 3 (1 too short, 1 inside the goal radius, 1 overlapping a pedestrian)" in text
    with pytest.raises(KeyError, match=r"except the excluded \[1, 2, 3\]"):
        rectangle.reset(options={"scenario_id": 2})
    # the rule follows the env's ego outline: the paper's 1 m circle clears the pedestrian of car 2
    circle = SharedSpaceEnv(config={**PAPER_CONFIG, "dataset": rec, "scenario_protocol": "all", "split": "all",
                                    "forecaster": "none", "scenario_id": 2})
    assert circle.scenarios.ids.tolist() == [0, 2]
    _, info = circle.reset(options={"scenario_id": 2})
    assert not info["collision"] and info["min_distance"] == pytest.approx(2.5 - 1.0 - 0.3)
    # a published list keeps its scenarios and says which start is degenerate
    published = ScenarioProtocol(name="fixed", splits={"all": (0, 10)}, published=True)
    kept = ScenarioSet(rec, published, check_start=start_check())
    assert kept.ids.tolist() == [0, 1, 2] and [e.scenario_id for e in kept.degenerate_kept] == [1]
    assert "kept (published list): 1" in kept.summary()


def _scene(seed: int, scene_id: str, vehicles: int):
    rec = random_plaza(40, pedestrians=12, vehicles=vehicles, seed=seed)
    return dataclasses.replace(rec, scene_id=scene_id, source=f"synthetic scene {scene_id}")


def multi_scene_dataset() -> Dataset:
    scenes = [_scene(1, "north", 2), _scene(2, "south", 3), _scene(3, "east", 2)]
    scenes[2] = dataclasses.replace(scenes[2], positions=scenes[2].positions + np.array([500.0, 0.0]))
    return Dataset(name="plazas", scenes=scenes, split_mode="scene",
                   scene_splits={"train": ("north",), "validation": ("east",), "test": ("south",)})


def test_env_on_a_synthetic_multi_scene_dataset():
    ds = multi_scene_dataset()
    env = SharedSpaceEnv(config={"dataset": ds, "forecaster": "constant_velocity"})  # protocol: "scene" (default)
    sset = env.scenarios
    assert sset.protocol.name == "scene" and len(sset) + len(sset.excluded) == 7
    cars = scenario_cars(ds, "scene")
    assert [c.scenario_id for c in cars] == list(range(7))  # numbered scene by scene, unique
    assert [c.scene_id for c in cars] == ["north"] * 2 + ["south"] * 3 + ["east"] * 2
    for sid in sset.ids:
        sc = sset[sid]
        assert sc.split == ds.split_of(sc.scene_id)
        scene = ds.scene(sc.scene_id)
        assert scene.agent_ids[sc.column] == sc.agent_id
        np.testing.assert_array_equal(sc.track[0], scene.positions[sc.first_frame, sc.column])
    assert set(sset.split_ids("test")) == {c.scenario_id for c in cars if c.scene_id == "south"} & set(sset.ids)
    # an episode of the east scene (moved 500 m) runs on its own scene: recording, plaza and crowd
    east = int(next(s for s in sset.ids if sset[s].scene_id == "east"))
    obs, info = env.reset(options={"scenario_id": east})
    assert info["scene_id"] == "east" and info["split"] == "validation"
    assert env.recording is ds.scene("east") and env.plaza_bounds[0, 0] > 400
    assert set(env.replay.agent_ids) <= set(ds.scene("east").agent_ids)
    assert obs in env.observation_space
    for _ in range(5):
        obs, _, terminated, truncated, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
        assert obs in env.observation_space and not info["out_of_bounds"]
        if terminated or truncated:
            break
    # the draw without an id comes from the configured split's scenes
    env.configure({"split": "test"})
    for seed in range(4):
        _, info = env.reset(seed=seed)
        assert info["scene_id"] == "south"
    with pytest.raises(DataError, match="needs a dataset split by scene"):
        SharedSpaceEnv(config={"dataset": _scene(1, "a", 2), "scenario_protocol": "scene"})


def test_dataset_config_key_takes_every_form_and_recording_is_its_alias(tmp_path):
    rec = random_plaza(40, pedestrians=10, vehicles=2, seed=5)
    path = tmp_path / "plaza.csv"
    write_csv(rec, path)
    forms = [rec, [rec], load_dataset(rec), str(path), path]
    ids = []
    for form in forms:
        env = SharedSpaceEnv(config={"dataset": form, "scenario_protocol": "all", "forecaster": "none"})
        ids.append(env.scenarios.ids.tolist())
    assert all(i == ids[0] for i in ids)
    env = SharedSpaceEnv(config={"recording": rec, "scenario_protocol": "all", "forecaster": "none"})
    assert env.config["dataset"] is rec and "recording" not in env.config
    with pytest.raises(ValueError, match="give one of them"):
        SharedSpaceEnv(config={"recording": rec, "dataset": rec})
    with pytest.raises(ValueError, match=r"config\['dataset'\] = 3: expected 'hbs', 'dut'"):
        SharedSpaceEnv(config={"dataset": 3})
    with pytest.raises(DataError, match=r"unknown dataset \(did you mean 'dut'\?\)"):
        SharedSpaceEnv(config={"dataset": "dutt"})


def test_the_rate_rule_is_the_data_layers(tmp_path):
    # frames 0.5004 s apart: a 2 Hz recording for the loader and for the env alike
    rec = random_plaza(40, pedestrians=10, vehicles=2, seed=6)
    path = tmp_path / "slow_clock.csv"
    write_csv(rec, path)
    lines = path.read_text().splitlines()
    col = lines[0].split(",").index("timestamp")
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        row[col] = repr(float(row[col]) * 1.0008)
    path.write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    loaded = load_dataset(str(path))
    assert loaded.dt == pytest.approx(0.5004)
    env = SharedSpaceEnv(config={"dataset": str(path), "scenario_protocol": "all", "forecaster": "none"})
    assert env.data_dt == pytest.approx(0.5004)
    # 24 Hz is refused with the way to resample; resampled to 2 Hz it is accepted
    b = SceneBuilder(200, dt=1 / 24)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((5.0, 3.0), (0.0, -0.5))
    fast = b.build()
    with pytest.raises(RateMismatch, match=r"24 Hz.*SharedSpace-v0 \(policy_frequency 2 Hz.*needs 2 Hz.*--resample 2"):
        SharedSpaceEnv(config={"dataset": fast, "scenario_protocol": "all", "forecaster": "none"})
    env = SharedSpaceEnv(config={"dataset": resample(fast, 2), "scenario_protocol": "all", "forecaster": "none"})
    assert len(env.scenarios) == 1


def test_scenarios_and_human_cli_on_a_multi_scene_csv_and_one_scene(tmp_path, capsys):
    path = tmp_path / "plazas.csv"
    ds = multi_scene_dataset()
    parts = []
    for i, rec in enumerate(ds.scenes):
        part = tmp_path / f"{i}.csv"
        write_csv(rec, part)
        lines = part.read_text().splitlines()
        parts += lines if i == 0 else lines[1:]
    path.write_text("\n".join(parts) + "\n")
    assert main(["scenarios", "--data", str(path)]) == 0
    out = capsys.readouterr().out
    assert "under protocol 'scene' (3 scenes)" in out and "test:" in out
    assert main(["scenarios", "--data", str(path), "--scene", "south"]) == 0
    out = capsys.readouterr().out
    assert "(1 scene)" in out
    assert main(["human", "--data", str(path), "--scene", "south", "--split", "all", "--no-progress",
                 "--json", str(tmp_path / "h.json")]) == 0
    out = capsys.readouterr().out
    assert "plazas, protocol 'scene', split 'all'" in out and "success rate                1.00" in out
    import json

    payload = json.loads((tmp_path / "h.json").read_text())
    assert payload["command"].startswith(f"python -m sharedspace_env human --data {path} --scene south")
    with pytest.raises(SystemExit, match="no scene 'sout' .did you mean 'south'"):
        main(["scenarios", "--data", str(path), "--scene", "sout"])
    with pytest.raises(SystemExit, match=r"error: config\['scenario_protocol'\] = 'hsb' \(did you mean 'hbs'\?\)"):
        main(["scenarios", "--data", str(path), "--protocol", "hsb"])


# ---------------------------------------------------------------------------------------------- DUT
@pytest.mark.dut
def test_dut_scenarios_follow_the_published_clip_split(dut):
    from predictor.data.dut import DUT_SPLIT

    env = SharedSpaceEnv(config={**PAPER_CONFIG, "dataset": dut, "forecaster": "none", "split": "test"})
    sset = env.scenarios
    assert sset.protocol.name == "scene"
    for sid in sset.ids:
        sc = sset[sid]
        assert sc.scene_id in DUT_SPLIT[sc.split]
    counts = {split: len(sset.split_ids(split)) for split in ("train", "validation", "test")}
    assert counts == {"train": 18, "validation": 5, "test": 10}
    # DUT's parked cars start on their goal: left out, every one counted
    assert sset.excluded_counts() == {"too short": 7, "inside the goal radius": 18}
    assert len(sset) + len(sset.excluded) == int(sum((rec.agent_class == AgentClass.VEHICLE).sum() for rec in dut))
    _, info = env.reset(seed=0)
    assert info["split"] == "test" and info["scene_id"] in DUT_SPLIT["test"]


@pytest.mark.dut
def test_human_cli_on_dut_test_scenarios(dut, capsys, tmp_path):
    assert main(["human", "--data", "dut", "--no-progress", "--json", str(tmp_path / "dut.json")]) == 0
    out = capsys.readouterr().out
    assert "dut, protocol 'scene', split 'test'" in out and "episodes: 10" in out
    assert "success rate                1.00" in out and "collision rate              0.00" in out
    assert main(["scenarios", "--data", "dut", "--scene", "intersection_04"]) == 0
    out = capsys.readouterr().out
    assert "(1 scene)" in out and "test: 1 scenarios" in out and "left out: 2 (2 inside the goal radius)" in out


# ---------------------------------------------------------------------------------------------- the holdout
def _frames_read(env) -> np.ndarray:
    """Recording frames an episode of ``env`` reads at its current decision: the crowd row, the 6 history rows
    the PCG forecasters read and the 6 future rows the ground-truth forecaster reads."""
    r, frame0 = env.data_row, env.replay.frame0
    return frame0 + np.arange(r - 5, r + FORECAST_HORIZON + 1)


@pytest.mark.hbs
def test_env_holdout_covers_every_frame_a_test_episode_reads(hbs):
    from predictor.data import build_windows
    from predictor.train import env_holdout_windows

    # the longest episodes: a car that stops at once (speed 0) runs to truncation; overlaps are intrusions,
    # so no collision ends it; ground-truth forecasts read the furthest rows
    config = {**PAPER_CONFIG, "action": {"type": "Unicycle", "allow_reverse": False}, "pedestrian_overlap": "intrusion",
              "forecaster": "ground_truth", "dataset": hbs, "split": "test"}
    env = SharedSpaceEnv(config=config)
    mask = reachable_frames(hbs, "hbs", "test")[0]
    cars = {c.scenario_id: c for c in scenario_cars(hbs, HBS_PROTOCOL)}
    read = np.zeros(hbs.num_frames, dtype=bool)
    tail_beyond_old_rule = 0
    for sid in env.scenarios.split_ids("test"):
        env.reset(options={"scenario_id": int(sid)})
        frames = [_frames_read(env)]
        truncated = False
        while True:
            _, _, terminated, truncated, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
            frames.append(_frames_read(env))
            if terminated or truncated:
                break
        assert truncated and info["timeout"], f"scenario {sid} ended early"
        frames = np.concatenate(frames)
        frames = frames[frames < hbs.num_frames]
        car = cars[int(sid)]
        assert frames.max() == min(reach_end(car, hbs.dt), hbs.num_frames - 1)  # the reach is attained
        tail_beyond_old_rule += int(frames.max() > car.last_frame + 25)
        read[frames] = True
    assert read.any() and not (read & ~mask).any(), "a test episode reads a frame outside the holdout"
    ws = build_windows(hbs)
    dropped = env_holdout_windows(hbs, ws)
    touching = windows_touching([read], ws.start, ws.seq_len)
    assert not (touching & ~dropped).any(), "a kept training window overlaps frames a test episode reads"
    # the old rule (last frame + 25) was too short for these episodes
    assert tail_beyond_old_rule > 0


def test_holdout_helpers_on_a_constructed_scene():
    rec = degenerate_scene()
    cars = scenario_cars(rec, "all")
    car0 = cars[0]
    assert reach_end(car0, 0.5) == car0.last_frame + 30 + 6
    masks = reachable_frames(rec, "all", "all")
    assert masks[0].all()  # 20 frames, every car reaches past the end
    start = np.array([0, 5, 19])
    assert windows_touching([np.zeros(20, bool)], start, 12).tolist() == [False] * 3
    only_last = np.zeros(20, bool)
    only_last[19] = True
    assert windows_touching([only_last], start, 12).tolist() == [False, False, True]
    assert windows_touching([only_last], np.array([8]), 12).tolist() == [True]  # frames 8..19
    assert windows_touching([only_last], np.array([7]), 12).tolist() == [False]  # frames 7..18


def test_build_scenarios_is_what_the_env_uses():
    rec = degenerate_scene()
    config = {**SharedSpaceEnv.default_config(), "dataset": rec, "scenario_protocol": "all"}
    assert build_scenarios(config).ids.tolist() == [0]


@pytest.mark.hbs
def test_hbs_published_list_keeps_its_scenarios_and_names_a_degenerate_start(hbs):
    default = SharedSpaceEnv(config={"dataset": hbs, "forecaster": "none"}).scenarios
    assert len(default) == 301 and not default.excluded
    assert [(e.scenario_id, e.split) for e in default.degenerate_kept] == [(58, "train")]  # the 4.5 m rectangle
    paper = SharedSpaceEnv(config={**PAPER_CONFIG, "dataset": hbs, "forecaster": "none"}).scenarios
    assert len(paper) == 301 and not paper.degenerate_kept and not paper.excluded
