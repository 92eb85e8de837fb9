"""DUT as a built-in dataset: the published files read as published, one stated convention, checksums.

Tests on the real data use the ``dut`` fixture or the shared folder (SHAREDSPACE_DATA); they fail,
never skip, when it is missing. Tests that alter or remove files work on temporary copies.
"""

from __future__ import annotations

import csv
import hashlib
import http.server
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest

from predictor.data import (
    AgentClass,
    ChecksumMismatch,
    DataError,
    DatasetNotFound,
    build_windows,
    load_dataset,
    split_windows,
)
from predictor.data import dut as dut_module
from predictor.data.dut import (
    DUT_MISSING_CLIPS,
    DUT_SPLIT,
    DUT_VEHICLE_ID_OFFSET,
    DUT_VIDEO_FPS,
    dut_checksums,
    dut_clips,
    dut_split_rule,
    load_dut,
)

pytestmark = pytest.mark.dut

CLIP = "intersection_02"  # a small clip: 4 pedestrians, 3 cars, 191 video frames


def shared_folder() -> Path:
    root = os.environ.get("SHAREDSPACE_DATA")
    folder = Path(root or "/nonexistent") / "dut" / "trajectories_filtered"
    if not folder.is_dir():
        pytest.fail(f"the DUT dataset is required for this test: set SHAREDSPACE_DATA (no {folder})", pytrace=False)
    return folder


def copy_clip(tmp_path: Path, clip: str = CLIP) -> Path:
    """A writable copy of one clip's two files in <tmp>/dut/trajectories_filtered/."""
    dest = tmp_path / "dut" / "trajectories_filtered"
    dest.mkdir(parents=True)
    for kind in ("ped", "veh"):
        name = f"{clip}_traj_{kind}_filtered.csv"
        shutil.copyfile(shared_folder() / name, dest / name)
    return dest


def read_file(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


# ------------------------------------------------------------------ the package's checksum list
def test_checksum_list_is_package_data_and_matches_the_shared_copy():
    sums = dut_checksums()
    assert len(sums) == 52 and len(dut_clips()) == 26
    assert not set(DUT_MISSING_CLIPS) & set(dut_clips())
    shared = (shared_folder().parent / "SHA256SUMS").read_text().split()
    assert dict(zip(shared[1::2], shared[::2], strict=True)) == sums


# ------------------------------------------------------------------ the real data
def test_one_scene_per_clip_at_2_hz(dut):
    assert dut.name == "dut" and len(dut) == 26 and dut.scene_ids == dut_clips()
    assert dut.dt == 0.5 and all(rec.dt == 0.5 for rec in dut)
    assert dut.split_mode == "scene" and dut.scene_splits == DUT_SPLIT
    assert "arXiv:1902.00487" in dut.citation and "80b8c746833" in dut.source
    counts = {c: sum(int(rec.is_class(c).sum()) for rec in dut) for c in AgentClass}
    assert counts == {AgentClass.PEDESTRIAN: 1186, AgentClass.VEHICLE: 58, AgentClass.CYCLIST: 0}
    for rec in dut:
        assert len(np.unique(rec.agent_ids)) == rec.num_agents
        assert 12 <= rec.num_frames <= 52  # 6 - 26 s clips
        assert np.isfinite(rec.positions).all()


def test_ids_classes_and_labels(dut):
    rec = dut.scene(CLIP)
    peds = read_file(shared_folder() / f"{CLIP}_traj_ped_filtered.csv")
    cars = read_file(shared_folder() / f"{CLIP}_traj_veh_filtered.csv")
    ped_ids = sorted(set(peds["id"].astype(int)))
    car_ids = sorted(DUT_VEHICLE_ID_OFFSET + i for i in set(cars["id"].astype(int)))
    assert rec.agent_ids.tolist() == ped_ids + car_ids
    assert rec.labels.tolist() == ["ped"] * len(ped_ids) + ["veh"] * len(car_ids)
    assert rec.agent_class.tolist() == [AgentClass.PEDESTRIAN] * len(ped_ids) + [AgentClass.VEHICLE] * len(car_ids)


def test_native_rate_columns_and_axis_flip():
    native = load_dut(shared_folder(), clips=[CLIP], hz=None).scenes[0]
    assert native.dt == pytest.approx(1 / 23.976, rel=1e-5) and DUT_VIDEO_FPS == pytest.approx(23.976, abs=1e-3)
    peds = read_file(shared_folder() / f"{CLIP}_traj_ped_filtered.csv")
    frame, pid = peds["frame"].astype(int), peds["id"].astype(int)
    x, y = peds["x_est"].astype(float), peds["y_est"].astype(float)
    t = frame - native.frame_ids[0]
    cols = np.searchsorted(native.agent_ids, pid)
    np.testing.assert_array_equal(native.frame_ids[t], frame)
    np.testing.assert_allclose(native.times[t], frame / DUT_VIDEO_FPS)
    np.testing.assert_array_equal(native.positions[t, cols, 0], x)
    np.testing.assert_array_equal(native.positions[t, cols, 1], -y)  # image y down -> plane y up
    assert native.present[t, cols].all() and native.present.sum() == len(peds["id"]) + len(
        read_file(shared_folder() / f"{CLIP}_traj_veh_filtered.csv")["id"]
    )
    # the flip is a mirror: the filter's velocities, flipped, agree in direction with ours
    vx, vy = peds["vx_est"].astype(float), peds["vy_est"].astype(float)
    ours = native.velocities[t, cols]
    known = native.velocity_known[t, cols] & (np.hypot(vx, vy) > 0.5)
    cos = (ours[known, 0] * vx[known] - ours[known, 1] * vy[known]) / (
        np.linalg.norm(ours[known], axis=1) * np.hypot(vx[known], vy[known]) + 1e-12
    )
    assert known.sum() > 100 and np.median(cos) > 0.95


def test_resampled_positions_interpolate_the_video_frames(dut):
    native = load_dut(shared_folder(), clips=[CLIP], hz=None).scenes[0]
    rec = dut.scene(CLIP)
    np.testing.assert_allclose(rec.times, native.times[0] + 0.5 * np.arange(rec.num_frames))
    assert rec.times[-1] <= native.times[-1]
    for col, agent in enumerate(rec.agent_ids):
        src = native.agent_column(int(agent))
        seen = native.present[:, src]
        t_src = native.times[seen]
        inside = (rec.times >= t_src[0] - 1e-9) & (rec.times <= t_src[-1] + 1e-9)
        assert (rec.present[:, col] == inside).all()  # no gaps in DUT tracks; no extrapolation
        for d in range(2):
            expect = np.interp(rec.times[inside], t_src, native.positions[seen, src, d])
            np.testing.assert_allclose(rec.positions[inside, col, d], expect, atol=1e-9)
    # velocities by the causal rule at 2 Hz
    known = rec.velocity_known
    np.testing.assert_allclose(
        rec.velocities[1:][known[1:]], ((rec.positions[1:] - rec.positions[:-1]) / 0.5)[known[1:]], atol=1e-12
    )


def test_published_split(dut):
    native = load_dut(shared_folder(), hz=None)
    assert dut_split_rule(native) == DUT_SPLIT  # the constant is the written-down rule
    clips = [c for ids in DUT_SPLIT.values() for c in ids]
    assert sorted(clips) == list(dut_clips())  # every clip in exactly one split
    for ids in DUT_SPLIT.values():
        assert {c.split("_")[0] for c in ids} == {"intersection", "roundabout"}
    assert (len(DUT_SPLIT["train"]), len(DUT_SPLIT["validation"]), len(DUT_SPLIT["test"])) == (14, 3, 9)


def test_windows_and_scene_split(dut):
    ws = build_windows(dut)
    sp = split_windows(ws, dut)
    assert ws.num_scenes == 26 and ws.dt == 0.5
    ids = ws.scene_ids[ws.scene_index]
    for name, key in (("train", "train"), ("val", "validation"), ("test", "test")):
        assert set(ids[getattr(sp, name)]) <= set(DUT_SPLIT[key])
    assert (len(sp.train), len(sp.val), len(sp.test)) == (209, 43, 89)
    assert len(sp.train) + len(sp.val) + len(sp.test) == len(ws)


def test_load_dataset_dut_and_one_clip(dut):
    assert load_dataset("dut", download=False).scene_ids == dut.scene_ids
    one = load_dataset("dut", scene="roundabout_08", download=False)
    assert one.scene_ids == ("roundabout_08",) and one.split_of("roundabout_08") == "train"
    with pytest.raises(DataError, match=r"no scene 'roundabout_3'.*scenes: intersection_01"):
        load_dataset("dut", scene="roundabout_3", download=False)


# ------------------------------------------------------------------ missing, altered, malformed files
def test_altered_file_is_named(tmp_path):
    folder = copy_clip(tmp_path)
    victim = folder / f"{CLIP}_traj_veh_filtered.csv"
    victim.write_text(victim.read_text().replace("veh", "veh ", 1))
    expected = dut_checksums()[victim.name]
    with pytest.raises(ChecksumMismatch, match=rf"{victim.name} has sha256 [0-9a-f]{{64}}, expected {expected}"):
        load_dut(tmp_path, clips=[CLIP])
    assert len(load_dut(tmp_path, clips=[CLIP], verify=False)) == 1  # an altered copy, on purpose


def test_missing_file_is_named(tmp_path, monkeypatch):
    folder = copy_clip(tmp_path)
    (folder / f"{CLIP}_traj_ped_filtered.csv").unlink()
    msg = rf"DUT file {CLIP}_traj_ped_filtered.csv is missing from .*the given path"
    with pytest.raises(DatasetNotFound, match=msg) as e:
        load_dut(tmp_path, clips=[CLIP])
    assert "\n" not in str(e.value)
    monkeypatch.setenv("SHAREDSPACE_DATA", str(tmp_path))
    with pytest.raises(DatasetNotFound, match=rf"{CLIP}_traj_ped_filtered.csv is missing .*SHAREDSPACE_DATA="):
        load_dut(clips=[CLIP])


def test_malformed_row_names_file_line_and_column(tmp_path):
    folder = copy_clip(tmp_path)
    victim = folder / f"{CLIP}_traj_ped_filtered.csv"
    lines = victim.read_text().splitlines()
    fields = lines[4].split(",")
    fields[3] = "abc"  # x_est of the 4th data row (line 5)
    lines[4] = ",".join(fields)
    victim.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=rf"{victim.name}, line 5, column 'x_est': expected a number, found 'abc'"):
        load_dut(tmp_path, clips=[CLIP], verify=False)
    lines[4] = lines[4].replace("abc", "1.0").replace(",ped,", ",car,")
    victim.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"line 5, column 'label': expected label 'ped', found 'car'"):
        load_dut(tmp_path, clips=[CLIP], verify=False)


def test_unknown_and_missing_clips_are_named():
    with pytest.raises(DataError, match=r"no clip 'intersection_2' \(did you mean 'intersection_02'\?\)"):
        load_dut(shared_folder(), clips=["intersection_2"])
    with pytest.raises(DataError, match="no clip 'roundabout_03'.*not available upstream"):
        load_dut(shared_folder(), clips=["roundabout_03"])


# ------------------------------------------------------------------ download on first use
@pytest.fixture
def dut_server():
    """A local stand-in for the pinned upstream commit, serving the shared files."""
    folder = shared_folder()
    served: dict[str, bytes] = {}

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802
            name = self.path.rsplit("/", 1)[-1]
            body = served.get(name)
            if body is None:
                p = folder / name
                body = p.read_bytes() if p.is_file() else None
            if body is None:
                self.send_error(404)
                return
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/data/trajectories_filtered/", served
    httpd.shutdown()
    httpd.server_close()


def test_download_into_the_cache_with_checksums(dut_server, tmp_path, monkeypatch):
    url, served = dut_server
    monkeypatch.delenv("SHAREDSPACE_DATA", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(dut_module, "DUT_URL", url)
    cache = tmp_path / "xdg" / "sharedspace" / "dut" / "trajectories_filtered"
    with pytest.raises(DatasetNotFound, match="not in the cache .* downloading is disabled"):
        load_dut(clips=[CLIP], download=False)
    ds = load_dut(clips=[CLIP], hz=None)
    assert sorted(p.name for p in cache.iterdir()) == [f"{CLIP}_traj_ped_filtered.csv", f"{CLIP}_traj_veh_filtered.csv"]
    for p in cache.iterdir():
        assert hashlib.sha256(p.read_bytes()).hexdigest() == dut_checksums()[p.name]
    assert ds.scenes[0].num_frames == 191
    # a server that answers with other bytes: refused, named, nothing left in the cache
    other = "roundabout_08"
    served[f"{other}_traj_ped_filtered.csv"] = b"id,frame,label,x_est,y_est,vx_est,vy_est\n"
    with pytest.raises(ChecksumMismatch, match=rf"downloaded from .*{other}_traj_ped_filtered.csv has sha256"):
        load_dut(clips=[other])
    assert not (cache / f"{other}_traj_ped_filtered.csv").exists()
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_split_table_command(capsys):
    from predictor.data.dut import main

    assert main(["--no-download"]) == 0
    out = capsys.readouterr().out
    assert "the rule reproduces DUT_SPLIT: yes" in out
    assert "intersection     0  intersection_08      117" in out
    assert "train: 14 clips, 707 tracks   validation: 3 clips, 115 tracks   test: 9 clips, 368 tracks" in out


def test_resample_dut_from_the_video_rate():
    four = load_dataset(shared_folder().parent, scene=CLIP, resample_hz=4)
    two = load_dut(shared_folder(), clips=[CLIP])
    assert four.dt == 0.25 and four.scene_ids == (CLIP,)
    at_2hz = two.scenes[0].present
    np.testing.assert_allclose(four.scenes[0].positions[::2][at_2hz], two.scenes[0].positions[at_2hz])
