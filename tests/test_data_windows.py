"""Prediction windows and splits."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.data import AgentClass, WindowConfig, WindowSet, build_windows, cached_windows, split_windows
from predictor.data.synthetic import SceneBuilder, car_passing_group, entering_and_leaving, random_plaza


def brute_force_windows(rec, cfg):
    """Slow reference: loop over windows and agents."""
    L = cfg.seq_len
    out = []
    for s in range(0, rec.num_frames - L + 1, cfg.stride):
        block = rec.present[s : s + L]
        targets = [n for n in range(rec.num_agents)
                   if block[:, n].all() and rec.agent_class[n] == AgentClass.PEDESTRIAN]
        if not targets:
            continue
        others = [n for n in range(rec.num_agents) if block[:, n].any() and n not in targets]
        out.append((s, targets, others))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_windows_match_brute_force(seed):
    rec = random_plaza(seed=seed, pedestrians=15)
    cfg = WindowConfig()
    ws = build_windows(rec, cfg)
    ref = brute_force_windows(rec, cfg)
    assert len(ws) == len(ref)
    for w, (s, targets, others) in enumerate(ref):
        assert ws.start[w] == s
        k = ws.n_targets[w]
        assert ws.agent_index[w, :k].tolist() == targets
        rest = ws.agent_index[w, k:]
        assert rest[rest >= 0].tolist() == others
        cols = ws.agent_index[w]
        valid = cols >= 0
        np.testing.assert_array_equal(ws.present[w][:, valid], rec.present[s : s + 12][:, cols[valid]])
        np.testing.assert_allclose(ws.positions[w][:, valid], rec.positions[s : s + 12][:, cols[valid]], rtol=1e-6)
        assert (ws.positions[w][~ws.present[w]] == 0).all()
        assert ws.present[w][:, :k].all()


def test_windows_need_a_full_pedestrian():
    rec = entering_and_leaving()
    ws = build_windows(rec)
    assert (ws.n_targets >= 1).all()
    assert (ws.agent_class[ws.is_target] == AgentClass.PEDESTRIAN).all()
    # vehicles and cyclists are context, never targets
    rec2 = car_passing_group()
    ws2 = build_windows(rec2)
    assert (ws2.agent_class[~ws2.is_target & ws2.valid] == AgentClass.VEHICLE).all()


def test_stride_and_lengths():
    rec = random_plaza(seed=0)
    ws = build_windows(rec, WindowConfig(obs_len=4, pred_len=3, stride=2))
    assert ws.positions.shape[1] == 7 and (ws.start % 2 == 0).all()
    assert ws.forecast_frame.tolist() == (ws.start + 3).tolist()


def test_too_short_recording_gives_empty():
    rec = SceneBuilder(5).add((0, 0), (1, 0)).build()
    ws = build_windows(rec)
    assert len(ws) == 0 and ws.positions.shape == (0, 12, 0, 2)


def test_window_config_validation():
    with pytest.raises(ValueError, match="obs_len"):
        WindowConfig(obs_len=1)
    with pytest.raises(ValueError, match="test_fraction"):
        WindowConfig(test_fraction=1.5)


def test_splits_do_not_overlap():
    rec = random_plaza(num_frames=200, pedestrians=40, seed=4)
    ws = build_windows(rec)
    sp = split_windows(ws, rec.num_frames)
    L = ws.seq_len
    frames = {name: set() for name in ("train", "val", "test")}
    for name in frames:
        for s in ws.start[getattr(sp, name)]:
            frames[name].update(range(s, s + L))
    assert not frames["train"] & frames["test"]
    assert not frames["val"] & frames["test"]
    assert not frames["train"] & frames["val"]
    assert len(sp.train) and len(sp.val) and len(sp.test)
    assert (ws.forecast_frame[sp.test] < int(0.31 * rec.num_frames)).all()
    assert "test" in sp.describe()


def test_subset_and_batches():
    ws = build_windows(random_plaza(seed=0))
    sub = ws.subset(np.array([0, 2]))
    assert len(sub) == 2 and sub.start.tolist() == ws.start[[0, 2]].tolist()
    assert sub.num_slots <= ws.num_slots
    batches = list(ws.batches(4))
    assert sum(len(b) for b in batches) == len(ws)
    shuffled = np.concatenate([b.start for b in ws.batches(4, shuffle=True, rng=np.random.default_rng(0))])
    assert sorted(shuffled.tolist()) == sorted(ws.start.tolist())


def test_cache_round_trip(tmp_path):
    rec = random_plaza(seed=5)
    a = cached_windows(rec, cache_dir=tmp_path)
    files = list(tmp_path.glob("windows-*.npz"))
    assert len(files) == 1
    b = cached_windows(rec, cache_dir=tmp_path)
    for name in ("start", "agent_index", "positions", "present", "agent_class", "n_targets"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    # other settings -> another key
    cached_windows(rec, WindowConfig(obs_len=4), cache_dir=tmp_path)
    assert len(list(tmp_path.glob("windows-*.npz"))) == 2
    # a damaged cache file is rebuilt, not trusted
    files[0].write_bytes(b"garbage")
    c = cached_windows(rec, cache_dir=tmp_path)
    np.testing.assert_array_equal(c.positions, a.positions)


def test_npz_round_trip(tmp_path):
    ws = build_windows(car_passing_group())
    ws.to_npz(tmp_path / "w.npz")
    back = WindowSet.from_npz(tmp_path / "w.npz")
    assert back.obs_len == ws.obs_len and back.dt == ws.dt and back.source == ws.source
    np.testing.assert_array_equal(back.velocities, ws.velocities)


# ------------------------------------------------------------------ many scenes
def three_scenes(mode="scene"):
    from dataclasses import replace

    from predictor.data import Dataset

    scenes = [replace(random_plaza(num_frames=n, pedestrians=p, seed=s), scene_id=sid)
              for sid, n, p, s in (("a", 80, 16, 1), ("b", 70, 14, 2), ("c", 100, 20, 3))]
    splits = {"train": ("a", "c"), "test": ("b",)} if mode == "scene" else {}
    return Dataset("three", scenes, split_mode=mode, scene_splits=splits)


def test_windows_across_scenes_are_the_scenes_windows_concatenated():
    ds = three_scenes()
    ws = build_windows(ds)
    assert ws.scene_ids.tolist() == ["a", "b", "c"] and ws.num_scenes == 3 and ws.source == "three"
    assert ws.dt == ds.dt and len(ws) == ws.scene_index.shape[0]
    offset = 0
    for i, rec in enumerate(ds.scenes):
        own = build_windows(rec)
        sel = slice(offset, offset + len(own))
        assert (ws.scene_index[sel] == i).all()
        np.testing.assert_array_equal(ws.start[sel], own.start)  # frame index within the scene
        m = own.num_slots
        np.testing.assert_array_equal(ws.agent_index[sel, :m], own.agent_index)  # column in the scene
        assert (ws.agent_index[sel, m:] == -1).all()
        np.testing.assert_array_equal(ws.positions[sel, :, :m], own.positions)
        np.testing.assert_array_equal(ws.present[sel, :, :m], own.present)
        np.testing.assert_array_equal(ws.n_targets[sel], own.n_targets)
        offset += len(own)
    assert offset == len(ws)
    assert build_windows(list(ds.scenes)).scene_ids.tolist() == ["a", "b", "c"]


def test_split_by_scene():
    ds = three_scenes()
    ws = build_windows(ds)
    sp = split_windows(ws, ds)
    ids = ws.scene_ids[ws.scene_index]
    assert set(ids[sp.train]) == {"a", "c"} and set(ids[sp.test]) == {"b"} and len(sp.val) == 0
    assert len(sp.train) + len(sp.test) == len(ws)
    assert sp.mode == "scene" and sp.scenes == {"train": ("a", "c"), "val": (), "test": ("b",)}
    text = sp.describe()
    assert "by scene" in text and f"test {len(sp.test)} windows (1 scene)" in text and "(2 scenes)" in text
    # one scene kept: it keeps its split
    one = ds.select("b")
    sp1 = split_windows(build_windows(one), one)
    assert len(sp1.test) == (ids == "b").sum() and not len(sp1.train)


def test_split_by_time_within_each_scene():
    ds = three_scenes(mode="time")
    ws = build_windows(ds)
    cfg = WindowConfig(test_fraction=0.3, val_fraction=0.3)
    sp = split_windows(ws, ds, cfg)
    for i, rec in enumerate(ds.scenes):
        own = build_windows(rec)
        ref = split_windows(own, rec.num_frames, cfg)
        mine = np.nonzero(ws.scene_index == i)[0]
        for name in ("train", "val", "test"):
            got = np.intersect1d(getattr(sp, name), mine) - mine[0]
            assert len(got)
            np.testing.assert_array_equal(got, getattr(ref, name))
        assert sp.scene_frames[rec.scene_id] == {"test": ref.test_frames, "train": ref.train_frames,
                                                 "val": ref.val_frames}
    assert "by time within each of 3 scenes" in sp.describe()


def test_short_scene_in_a_time_split_warns_with_what_to_do():
    from predictor.data import ShortSceneWarning, time_split_min_frames

    assert time_split_min_frames() == 182
    rec = random_plaza(num_frames=60, pedestrians=12, seed=1)
    ws = build_windows(rec)
    with pytest.warns(ShortSceneWarning) as record:
        sp = split_windows(ws, rec.num_frames)
    assert len(record) == 1
    msg = str(record[0].message)
    assert "\n" not in msg
    assert "has 60 frames" in msg and "needs at least 182" in msg and "val part is empty" in msg
    assert "split_mode='scene'" in msg and "val_fraction" in msg
    assert len(sp.val) == 0
    # long enough: no warning
    import warnings

    big = random_plaza(num_frames=200, pedestrians=40, seed=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ShortSceneWarning)
        split_windows(build_windows(big), big.num_frames)


def test_min_frames_matches_the_split_on_a_fully_populated_scene():
    from predictor.data import time_split_min_frames

    for cfg in (WindowConfig(), WindowConfig(obs_len=4, pred_len=4, test_fraction=0.2, val_fraction=0.2)):
        need = time_split_min_frames(cfg)
        for T, ok in ((need - 1, False), (need, True)):
            b = SceneBuilder(T)
            b.add((0.0, 0.0), (1.0, 0.0))
            rec = b.build()
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sp = split_windows(build_windows(rec, cfg), rec.num_frames, cfg)
            assert bool(len(sp.train) and len(sp.val) and len(sp.test)) == ok, (cfg, T)


def test_split_windows_checks_where_the_windows_come_from():
    ds = three_scenes()
    ws = build_windows(ds)
    with pytest.raises(ValueError, match="come from 3 scenes; pass the Dataset"):
        split_windows(ws, 100)
    with pytest.raises(ValueError, match="not from the scenes of"):
        split_windows(ws, ds.select(["a", "b"]))


def test_scene_fields_survive_npz_subset_and_cache(tmp_path):
    ds = three_scenes()
    ws = build_windows(ds)
    ws.to_npz(tmp_path / "w.npz")
    back = WindowSet.from_npz(tmp_path / "w.npz")
    np.testing.assert_array_equal(back.scene_index, ws.scene_index)
    assert back.scene_ids.tolist() == ["a", "b", "c"]
    sub = ws.subset(np.nonzero(ws.scene_index == 2)[0][:5])
    assert (sub.scene_index == 2).all() and sub.scene_ids.tolist() == ["a", "b", "c"]
    a = cached_windows(ds, cache_dir=tmp_path / "cache")
    b = cached_windows(ds, cache_dir=tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("windows-*.npz"))) == 1
    np.testing.assert_array_equal(a.scene_index, b.scene_index)
    np.testing.assert_array_equal(a.positions, ws.positions)
    # another dataset (other scenes) gets another cache entry
    cached_windows(ds.select(["a", "c"]), cache_dir=tmp_path / "cache")
    assert len(list((tmp_path / "cache").glob("windows-*.npz"))) == 2


def test_single_recording_windows_have_one_scene():
    rec = car_passing_group()
    ws = build_windows(rec)
    assert ws.scene_ids.tolist() == [rec.scene_id] and (ws.scene_index == 0).all()
