"""Datasets and the registry: load_dataset, register_dataset, the shared command-line options."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from predictor.data import (
    DATASETS,
    ChecksumMismatch,
    DataError,
    Dataset,
    RateMismatch,
    Recording,
    add_data_arguments,
    build_windows,
    dataset_from_args,
    default_scene_splits,
    load_dataset,
    register_dataset,
    resample,
    split_windows,
)
from predictor.data.synthetic import SceneBuilder, random_plaza, write_csv


def scene(scene_id: str, *, frames: int = 40, dt: float = 0.5, seed: int = 0) -> Recording:
    from dataclasses import replace

    b = SceneBuilder(frames, dt=dt, seed=seed)
    for i in range(3):
        b.add((float(i), 0.0), (0.0, 1.0 + 0.1 * i))
    b.add((0.0, 5.0), (3.0, 0.0), cls="vehicle", first=2, last=frames - 3)
    return replace(b.build("synthetic"), scene_id=scene_id)


def multi_scene_csv(tmp_path, ids=("c1", "c2", "c3", "c4", "c5"), name="clips.csv"):
    path = tmp_path / name
    parts = []
    for k, sid in enumerate(ids):
        p = tmp_path / f"_{sid}.csv"
        write_csv(scene(sid, seed=k), p, with_velocity=False)
        lines = p.read_text().splitlines()
        parts.append(lines if not parts else lines[1:])
    path.write_text("\n".join(sum(parts, [])) + "\n")
    return path


# ------------------------------------------------------------------ Dataset
def test_dataset_basics():
    ds = Dataset("toy", [scene("a"), scene("b", frames=30)], split_mode="scene",
                 scene_splits={"train": ("a",), "test": ("b",)})
    assert len(ds) == 2 and [r.scene_id for r in ds] == ["a", "b"] and ds.scene_ids == ("a", "b")
    assert ds.dt == 0.5 and ds.num_frames == 70
    assert ds.scene("b").num_frames == 30 and ds.scene_index("b") == 1
    assert ds.scene_splits == {"train": ("a",), "validation": (), "test": ("b",)}
    assert ds.split_of("b") == "test"
    assert "scenes=2" in repr(ds) and "vehicle=2" in repr(ds)
    with pytest.raises(DataError, match=r"no scene 'x'; scenes: a, b"):
        ds.scene("x")


def test_dataset_validation():
    with pytest.raises(DataError, match="scene id 'a' appears twice"):
        Dataset("toy", [scene("a"), scene("a")])
    with pytest.raises(DataError, match=r"unknown split_mode 'scenes' \(did you mean 'scene'\?\)"):
        Dataset("toy", [scene("a")], split_mode="scenes")
    with pytest.raises(DataError, match=r"names scene 'z'.*not in the dataset"):
        Dataset("toy", [scene("a")], split_mode="scene", scene_splits={"train": ("z",)})
    with pytest.raises(DataError, match="in both 'train' and 'test'"):
        Dataset("toy", [scene("a")], split_mode="scene", scene_splits={"train": ("a",), "test": ("a",)})
    with pytest.raises(DataError, match=r"unknown split 'val' in scene_splits \(did you mean 'validation'\?\)"):
        Dataset("toy", [scene("a")], split_mode="scene", scene_splits={"val": ("a",)})
    with pytest.raises(DataError, match="at least one scene"):
        Dataset("toy", [])


def test_dataset_scenes_must_share_a_rate():
    with pytest.raises(RateMismatch, match=r"toy scene 'fast'.*24 Hz.*2 Hz.*--resample 2"):
        Dataset("toy", [scene("a"), scene("fast", dt=1 / 24)])
    Dataset("toy", [scene("a"), scene("close", dt=0.5004)])  # within the tolerance


def test_default_scene_split_rule():
    expect = {"train": ("c", "d"), "validation": ("e",), "test": ("a", "b")}
    assert default_scene_splits(["a", "b", "c", "d", "e"]) == expect
    s = default_scene_splits([f"s{i:02d}" for i in range(26)])
    assert len(s["test"]) == 8 and len(s["validation"]) == 2 and len(s["train"]) == 16
    assert s["test"] == tuple(f"s{i:02d}" for i in range(8))  # the first scenes, as the time split's first frames
    assert default_scene_splits(["a", "b"]) == {"train": ("b",), "validation": (), "test": ("a",)}


# ------------------------------------------------------------------ load_dataset
def test_load_a_single_scene_csv_splits_by_time(tmp_path):
    p = tmp_path / "plaza.csv"
    write_csv(random_plaza(num_frames=200, pedestrians=30, seed=3), p)
    ds = load_dataset(str(p))
    assert ds.name == "plaza" and ds.split_mode == "time" and len(ds) == 1 and ds.source == str(p)
    ws = build_windows(ds)
    sp = split_windows(ws, ds)
    assert len(sp.test) and len(sp.train) and len(sp.val)


def test_load_a_third_dataset_csv_with_scenes_splits_by_scene(tmp_path):
    p = multi_scene_csv(tmp_path)
    ds = load_dataset(p)
    assert ds.split_mode == "scene" and ds.scene_ids == ("c1", "c2", "c3", "c4", "c5")
    assert ds.scene_splits == default_scene_splits(ds.scene_ids)
    one = load_dataset(p, scene="c4")
    assert one.scene_ids == ("c4",) and one.split_mode == "scene" and one.split_of("c4") == "train"
    with pytest.raises(DataError, match=r"no scene 'c04' \(did you mean 'c4'\?\); scenes: c1, c2, c3, c4, c5"):
        load_dataset(p, scene="c04")
    fast = load_dataset(p, resample_hz=4)
    assert fast.dt == 0.25 and all(r.dt == 0.25 for r in fast) and fast.scene_splits == ds.scene_splits


@pytest.fixture
def registry():
    """The registry as it was before the test, restored after it."""
    saved = dict(DATASETS)
    yield DATASETS
    DATASETS.clear()
    DATASETS.update(saved)


def test_registered_loader(registry):
    calls = []

    def loader(*, download=True):
        calls.append(download)
        return [scene("x"), scene("y"), scene("z")]

    register_dataset("Toy", loader)
    ds = load_dataset("toy", download=False)
    assert calls == [False] and ds.name == "toy" and ds.split_mode == "scene" and len(ds) == 3
    assert load_dataset("TOY", scene="y").scene_ids == ("y",)
    with pytest.raises(ValueError, match="already registered"):
        register_dataset("toy", loader)
    register_dataset("toy", lambda: Dataset("mine", [scene("q")]), overwrite=True)  # no download keyword
    assert load_dataset("toy").name == "mine"
    with pytest.raises(ValueError, match="path separators"):
        register_dataset("a/b", loader)


def test_bad_registered_loader_result(registry):
    register_dataset("broken", lambda: 42)
    with pytest.raises(TypeError, match="returned a int; expected a Dataset"):
        load_dataset("broken")


def test_unknown_names_and_missing_files(tmp_path):
    with pytest.raises(DataError, match=r"unknown dataset \(did you mean 'hbs'\?\); expected .*hbs.*a path to a CSV"):
        load_dataset("hbz")
    with pytest.raises(DataError, match="no such file"):
        load_dataset(str(tmp_path / "missing.csv"))
    with pytest.raises(DataError, match="is a directory"):
        load_dataset(tmp_path)


def test_objects_pass_through():
    rec = scene("a")
    ds = load_dataset(rec)
    assert ds.scenes[0] is rec and ds.split_mode == "time"
    assert load_dataset(ds) is ds
    assert load_dataset([scene("a"), scene("b"), scene("c")]).split_mode == "scene"


def test_hbs_checksum_only_when_hbs_is_asked_for(tmp_path, monkeypatch):
    src = tmp_path / "src"
    src.mkdir()
    p = src / "hbs.csv"
    write_csv(random_plaza(num_frames=50, seed=1), p)
    # a path is any CSV: no checksum
    assert load_dataset(str(p)).name == "hbs"
    assert load_dataset(src).scenes[0].source == str(p)  # a directory holding hbs.csv, as the old --data
    monkeypatch.setenv("SHAREDSPACE_DATA", str(src))
    with pytest.raises(ChecksumMismatch, match="is it the HBS file"):
        load_dataset("hbs")


@pytest.mark.hbs
def test_hbs_dataset_numbers_unchanged(hbs):
    ds = load_dataset("hbs", download=False)
    assert ds.name == "hbs" and ds.split_mode == "time" and ds.scenes[0] is hbs and ds.citation
    ws = build_windows(ds)
    sp = split_windows(ws, ds)
    assert (len(sp.test), len(sp.train), len(sp.val)) == (1081, 2142, 224)
    old = split_windows(build_windows(hbs), hbs.num_frames)
    for name in ("train", "val", "test"):
        np.testing.assert_array_equal(getattr(sp, name), getattr(old, name))
    assert sp.describe() == old.describe()


# ------------------------------------------------------------------ the command-line options
def parse(argv):
    parser = argparse.ArgumentParser(prog="tool")
    add_data_arguments(parser)
    return parser.parse_args(argv)


def test_data_arguments(tmp_path):
    p = multi_scene_csv(tmp_path)
    args = parse(["--data", str(p), "--scene", "c2", "--resample", "4", "--no-download"])
    assert (args.data, args.scene, args.resample, args.no_download) == (str(p), "c2", 4.0, True)
    ds = dataset_from_args(args)
    assert ds.scene_ids == ("c2",) and ds.dt == 0.25
    default = parse([])
    assert default.data == "hbs" and default.scene is None and default.resample is None and not default.no_download


@pytest.mark.parametrize("bad", ["0", "-1", "fast", "nan"])
def test_bad_resample_option_is_a_usage_error(bad, capsys):
    with pytest.raises(SystemExit):
        parse(["--resample", bad])
    assert "--resample" in capsys.readouterr().err


def test_data_arguments_help_lists_the_options():
    parser = argparse.ArgumentParser(prog="tool")
    add_data_arguments(parser)
    text = parser.format_help()
    for opt in ("--data {hbs,dut,PATH}", "--scene ID", "--resample HZ", "--no-download"):
        assert opt in text



def test_scenes_at_different_rates_can_be_resampled_to_one(tmp_path):
    from dataclasses import replace

    fast = replace(random_plaza(num_frames=200, pedestrians=8, seed=1), scene_id="fast")
    fast = Recording.from_arrays(
        np.where(fast.present[..., None], fast.positions, np.nan), agent_class=fast.agent_class, dt=0.1, scene_id="fast"
    )
    slow = scene("slow", frames=40, dt=0.5)
    with pytest.raises(RateMismatch, match="--resample 2"):
        load_dataset([slow, fast, scene("third")])
    ds = load_dataset([slow, fast, scene("third")], resample_hz=2)
    assert ds.dt == 0.5 and ds.scene_ids == ("slow", "fast", "third") and ds.split_mode == "scene"
    # the split is decided on all scenes, before --scene keeps one
    one = load_dataset([slow, fast, scene("third")], scene="fast", resample_hz=2)
    assert default_scene_splits(["slow", "fast", "third"])["train"] == ("fast",)
    assert one.scene_ids == ("fast",) and one.split_of("fast") == "train"


def test_registered_loader_that_resamples_itself(registry):
    seen = {}

    def loader(*, download=True, hz=None):
        seen["hz"] = hz
        native = scene("a", frames=100, dt=0.1)
        return Dataset("native", [native if hz is None else resample(native, hz)])

    register_dataset("native", loader)
    assert load_dataset("native").dt == 0.1 and seen["hz"] is None
    assert load_dataset("native", resample_hz=2).dt == 0.5 and seen["hz"] == 2  # resampled from the source rate
