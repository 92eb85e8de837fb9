"""DUT: pedestrians and cars negotiating without right of way on a university campus, as a dataset.

Yang, Li, Redmill, Ozguner, "Top-view Trajectories: A Pedestrian Dataset of Vehicle-Crowd
Interaction from Controlled Experiments and Crowded Campus", IEEE IV 2019 (arXiv:1902.00487).
Filmed by a hovering drone at two locations of Dalian University of Technology: an unsignalised
crosswalk (``intersection_01`` .. ``_17``) and a shared space (``roundabout_01`` .. ``_11``).

What :func:`load_dut` reads: the authors' Kalman-filtered files exactly as published
(``data/trajectories_filtered/<clip>_traj_{ped,veh}_filtered.csv`` at the pinned commit
:data:`DUT_COMMIT`), 26 of the 28 clips (the pedestrian files of ``roundabout_03`` and
``roundabout_05`` are not available in verifiable form, so both clips are left out). Every file's
sha256 is in the package (``dut.sha256``); the data itself is never shipped.

What it makes of them (one stated convention, used everywhere):

* **one scene per clip**, ``scene_id`` = the clip name, split by scene (:data:`DUT_SPLIT`);
* **clock**: the ``frame`` column is the video frame at :data:`DUT_VIDEO_FPS` = 24000 / 1001 =
  23.976 frames per second (the upstream README rounds it to 23.98; the authors' filter script
  uses 23.976), ``t = frame / DUT_VIDEO_FPS`` seconds; each clip is resampled to 2 Hz from its
  first frame by linear interpolation (:func:`~predictor.data.resample`: never across a gap,
  never extrapolated);
* **axes**: the files are image-aligned (x right, y down in the video); the recording is the
  right-handed plane x right, y up: ``(x, y) = (x_est, -y_est)`` metres, so counter-clockwise
  angles mean what they mean on HBS;
* **agents**: pedestrians (label ``ped``) keep the file's id; cars (label ``veh``, class vehicle)
  get ``DUT_VEHICLE_ID_OFFSET + id`` (the two files number their agents separately);
* **velocities**: the files' ``vx_est, vy_est`` and ``psi_est, vel_est`` are checked to be numbers
  and not used: velocities come from the 2 Hz positions by the causal rule of
  :func:`~predictor.data.backward_velocities`.

Resolution of each file, in order: an explicit ``path``; ``$SHAREDSPACE_DATA/dut/trajectories_filtered/``;
the user cache (``~/.cache/sharedspace/dut/trajectories_filtered/``); a download from
:data:`DUT_URL` into the cache (atomic, sha256 checked).
"""

from __future__ import annotations

import csv
import os
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np

from .datasets import Dataset
from .exceptions import DataError, did_you_mean
from .hbs import DATA_ENV_VAR, ChecksumMismatch, DatasetNotFound, cache_dir, download_file, sha256_of
from .io import _floats, _integers
from .rate import resample
from .recording import AgentClass, Recording

DUT_COMMIT = "80b8c746833664cd1e5244fccad79c7f2a7cbe31"
DUT_REPOSITORY = "https://github.com/dongfang-steven-yang/vci-dataset-dut"
DUT_URL = (
    f"https://raw.githubusercontent.com/dongfang-steven-yang/vci-dataset-dut/{DUT_COMMIT}/data/trajectories_filtered/"
)
DUT_FOLDER = Path("dut") / "trajectories_filtered"
#: video frames per second (NTSC film rate; "23.98" in the upstream README)
DUT_VIDEO_FPS = 24000 / 1001
#: the rate :func:`load_dut` resamples to, frames per second
DUT_HZ = 2.0
#: cars' agent ids are this plus the id in the car file (pedestrians keep theirs)
DUT_VEHICLE_ID_OFFSET = 1000
DUT_CITATION = (
    "D. Yang, L. Li, K. Redmill, U. Ozguner, 'Top-view Trajectories: A Pedestrian Dataset of Vehicle-Crowd "
    "Interaction from Controlled Experiments and Crowded Campus', IEEE Intelligent Vehicles Symposium (IV), 2019, "
    "arXiv:1902.00487."
)
#: clips of the dataset that are not available in verifiable form
DUT_MISSING_CLIPS = ("roundabout_03", "roundabout_05")

_COLUMNS = {
    "ped": ("id", "frame", "label", "x_est", "y_est", "vx_est", "vy_est"),
    "veh": ("id", "frame", "label", "x_est", "y_est", "psi_est", "vel_est"),
}

#: The published clip split, fixed before any model was evaluated on DUT. Rule: stratified by
#: location; within each location (intersection, roundabout) the clips are ranked by their number
#: of pedestrian tracks (most first, ties by name) and dealt in the repeating pattern train, test,
#: train, train, test, validation. Why: both locations and the whole range of crowd sizes appear in
#: every split, the busiest clip of each location trains, and the rule is a plain function of the
#: published files (:func:`dut_split_rule` recomputes it; a test checks they agree).
DUT_SPLIT: dict[str, tuple[str, ...]] = {
    "train": (
        "intersection_03", "intersection_05", "intersection_07", "intersection_08", "intersection_10",
        "intersection_11", "intersection_14", "intersection_16", "intersection_17",
        "roundabout_01", "roundabout_04", "roundabout_06", "roundabout_07", "roundabout_08",
    ),
    "validation": ("intersection_01", "intersection_09", "roundabout_11"),
    "test": (
        "intersection_02", "intersection_04", "intersection_06", "intersection_12", "intersection_13",
        "intersection_15", "roundabout_02", "roundabout_09", "roundabout_10",
    ),
}
_PATTERN = ("train", "test", "train", "train", "test", "validation")


def dut_checksums() -> dict[str, str]:
    """File name -> sha256 of every published file :func:`load_dut` reads (package data)."""
    text = resources.files("predictor.data").joinpath("dut.sha256").read_text(encoding="utf-8")
    out = {}
    for line in text.splitlines():
        if line.strip():
            digest, name = line.split()
            out[name] = digest
    return out


def dut_clips() -> tuple[str, ...]:
    """The 26 clip names, sorted."""
    names = dut_checksums()
    return tuple(sorted({n.split("_traj_")[0] for n in names}))


def _file_name(clip: str, kind: str) -> str:
    return f"{clip}_traj_{kind}_filtered.csv"


def _how_to_supply() -> str:
    return (
        f"put the DUT files (from {DUT_REPOSITORY} at commit {DUT_COMMIT}, folder data/trajectories_filtered/, "
        f"sha256 listed in predictor/data/dut.sha256) in $SHAREDSPACE_DATA/{DUT_FOLDER.as_posix()}/ or "
        f"{cache_dir() / DUT_FOLDER}/, or pass load_dut(path=...)"
    )


def _local_folder(path: str | os.PathLike | None) -> tuple[Path | None, str]:
    """The folder to read from and how it was chosen; None: the cache (downloading if allowed)."""
    if path is not None:
        p = Path(path).expanduser()
        for candidate in (p / DUT_FOLDER, p / "trajectories_filtered", p):
            if candidate.is_dir():
                return candidate, "the given path"
        raise DatasetNotFound(
            f"DUT not found at the given path {p}: no folder {DUT_FOLDER.as_posix()}; {_how_to_supply()}"
        )
    env = os.environ.get(DATA_ENV_VAR)
    if env and (Path(env).expanduser() / DUT_FOLDER).is_dir():
        return Path(env).expanduser() / DUT_FOLDER, f"{DATA_ENV_VAR}={env}"
    return None, "the cache"


def dut_files(
    path: str | os.PathLike | None = None,
    *,
    download: bool = True,
    verify: bool = True,
    clips: Sequence[str] | None = None,
) -> dict[str, tuple[Path, Path]]:
    """Locate (downloading if needed) and verify the files of the given clips.

    Returns:
        clip -> (pedestrian file, car file).

    Raises:
        DataError: an unknown clip name ("did you mean", with the list of clips).
        DatasetNotFound: a file is missing locally and cannot be downloaded (names the file).
        ChecksumMismatch: a file's sha256 differs from the published one (names the file).
    """
    sums = dut_checksums()
    known = dut_clips()
    wanted = list(known) if clips is None else [str(c) for c in clips]
    for clip in wanted:
        if clip not in known:
            hint = did_you_mean(clip, [c for c in known])
            missing = " (not available upstream in verifiable form)" if clip in DUT_MISSING_CLIPS else ""
            raise DataError("dut", f"no clip {clip!r}{hint}{missing}; clips: {', '.join(known)}", column="scene_id")
    folder, how = _local_folder(path)
    out: dict[str, tuple[Path, Path]] = {}
    for clip in wanted:
        pair = []
        for kind in ("ped", "veh"):
            name = _file_name(clip, kind)
            if folder is not None:
                f = folder / name
                if not f.is_file():
                    raise DatasetNotFound(f"DUT file {name} is missing from {folder} ({how}); {_how_to_supply()}")
            else:
                f = cache_dir() / DUT_FOLDER / name
                if not f.is_file():
                    if not download:
                        raise DatasetNotFound(
                            f"DUT file {name} is not in the cache ({f.parent}) and downloading is disabled; "
                            + _how_to_supply()
                        )
                    download_file(DUT_URL + name, f, sums[name], how_to_supply=_how_to_supply())
            if verify:
                digest = sha256_of(f)
                if digest != sums[name]:
                    raise ChecksumMismatch(
                        f"DUT file {f} has sha256 {digest}, expected {sums[name]} (the file published at commit "
                        f"{DUT_COMMIT[:12]}); replace it, or pass verify=False to read an altered copy"
                    )
            pair.append(f)
        out[clip] = (pair[0], pair[1])
    return out


def _read_tracks(path: Path, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ids, frames, xy (R, 2) in the image-aligned plane) of one published file, strictly checked."""
    expected = _COLUMNS[kind]
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise DataError(path, f"the file is empty; expected the header {','.join(expected)}")
        names = [h.strip() for h in header]
        for col in expected:
            if col not in names:
                raise DataError(path, f"missing column '{col}'; the header has: {', '.join(names)}", line=1)
        rows, lines = [], []
        for row in reader:
            if not row or not any(c.strip() for c in row):
                continue
            if len(row) != len(names):
                raise DataError(path, f"expected {len(names)} fields, found {len(row)}", line=reader.line_num)
            rows.append(row)
            lines.append(reader.line_num)
    if not rows:
        raise DataError(path, "the file has a header but no data rows")
    table = np.array(rows, dtype=object)
    line_no = np.asarray(lines, dtype=np.int64)
    col = {n: i for i, n in enumerate(names)}
    ids = _integers(path, table[:, col["id"]], line_no, "id")
    frames = _integers(path, table[:, col["frame"]], line_no, "frame")
    x = _floats(path, table[:, col["x_est"]], line_no, "x_est")
    y = _floats(path, table[:, col["y_est"]], line_no, "y_est")
    for extra in expected[5:]:  # checked to be numbers, not used (velocities come from positions)
        _floats(path, table[:, col[extra]], line_no, extra)
    labels = np.array([s.strip() for s in table[:, col["label"]]], dtype=object)
    bad = labels != kind
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(path, f"expected label {kind!r}, found {labels[i]!r}", line=int(line_no[i]), column="label")
    if (ids < 0).any():
        i = int(np.argmax(ids < 0))
        raise DataError(path, f"expected an id >= 0, found {ids[i]}", line=int(line_no[i]), column="id")
    if kind == "ped" and (ids >= DUT_VEHICLE_ID_OFFSET).any():
        i = int(np.argmax(ids >= DUT_VEHICLE_ID_OFFSET))
        raise DataError(
            path, f"pedestrian id {ids[i]} >= {DUT_VEHICLE_ID_OFFSET} would clash with car ids",
            line=int(line_no[i]), column="id",
        )
    order = np.lexsort((frames, ids))
    dup = np.nonzero((ids[order][1:] == ids[order][:-1]) & (frames[order][1:] == frames[order][:-1]))[0]
    if dup.size:
        k = order[dup[0] + 1]
        raise DataError(path, f"duplicate row for id {ids[k]}, frame {frames[k]}", line=int(line_no[k]), column="frame")
    return ids, frames, np.stack([x, y], axis=1)


def read_dut_clip(ped_file: Path, veh_file: Path, *, clip: str, hz: float | None = DUT_HZ) -> Recording:
    """One clip as a :class:`Recording` in the stated convention (module docstring).

    Args:
        ped_file, veh_file: the clip's published pedestrian and car files.
        clip: the scene id.
        hz: resample to this rate (default 2 Hz); None keeps the video rate (23.976 Hz).
    """
    p_ids, p_frames, p_xy = _read_tracks(ped_file, "ped")
    v_ids, v_frames, v_xy = _read_tracks(veh_file, "veh")
    ids = np.concatenate([p_ids, v_ids + DUT_VEHICLE_ID_OFFSET])
    frames = np.concatenate([p_frames, v_frames])
    xy = np.concatenate([p_xy, v_xy]) * np.array([1.0, -1.0])  # image-aligned (y down) -> y up
    agents, col = np.unique(ids, return_inverse=True)
    f0, f1 = int(frames.min()), int(frames.max())
    T, N = f1 - f0 + 1, len(agents)
    positions = np.zeros((T, N, 2))
    present = np.zeros((T, N), dtype=bool)
    positions[frames - f0, col] = xy
    present[frames - f0, col] = True
    is_car = agents >= DUT_VEHICLE_ID_OFFSET
    dt = 1.0 / DUT_VIDEO_FPS
    from .recording import backward_velocities

    native = Recording(
        times=np.arange(f0, f1 + 1) * dt,
        frame_ids=np.arange(f0, f1 + 1, dtype=np.int64),
        agent_ids=agents.astype(np.int64),
        agent_class=np.where(is_car, int(AgentClass.VEHICLE), int(AgentClass.PEDESTRIAN)).astype(np.int8),
        labels=np.where(is_car, "veh", "ped").astype(object),
        positions=positions,
        velocities=backward_velocities(positions, present, dt),
        present=present,
        source="dut",
        scene_id=clip,
        _dt=dt,
    )
    return native if hz is None else resample(native, hz)


@lru_cache(maxsize=8)
def _load(files: tuple[tuple[str, str, str, float, float], ...], hz: float | None) -> tuple[Recording, ...]:
    return tuple(read_dut_clip(Path(p), Path(v), clip=c, hz=hz) for c, p, v, _, _ in files)


def load_dut(
    path: str | os.PathLike | None = None,
    *,
    download: bool = True,
    verify: bool = True,
    clips: Sequence[str] | None = None,
    hz: float | None = DUT_HZ,
) -> Dataset:
    """The DUT dataset: one scene per clip, 2 Hz, x right / y up metres, split by :data:`DUT_SPLIT`.

    Args:
        path: a folder holding the published files (or ``trajectories_filtered/`` or
            ``dut/trajectories_filtered/``); otherwise ``$SHAREDSPACE_DATA``, the cache, a download.
        download: allow downloading files missing from the cache.
        verify: check every file's sha256 against the published one.
        clips: only these clips (default: all 26).
        hz: the rate to resample to (default 2 Hz); None keeps the video rate.

    Raises:
        DatasetNotFound / ChecksumMismatch: a missing or altered file, named.
        DataError: a malformed row (file, line, column), or an unknown clip.

    Results are memoised per set of files (recordings are immutable by convention).
    """
    located = dut_files(path, download=download, verify=verify, clips=clips)
    key = tuple(
        (clip, str(p.resolve()), str(v.resolve()), p.stat().st_mtime, v.stat().st_mtime)
        for clip, (p, v) in located.items()
    )
    scenes = list(_load(key, None if hz is None else float(hz)))
    kept = {rec.scene_id for rec in scenes}
    splits = {k: tuple(c for c in v if c in kept) for k, v in DUT_SPLIT.items()}
    return Dataset(
        name="dut",
        scenes=scenes,
        split_mode="scene",
        scene_splits=splits,
        source=f"{DUT_REPOSITORY} @ {DUT_COMMIT[:12]} (data/trajectories_filtered)",
        citation=DUT_CITATION,
    )


def dut_split_rule(dataset: Dataset) -> dict[str, tuple[str, ...]]:
    """Recompute the rule behind :data:`DUT_SPLIT` (see its comment) from the clips of
    ``load_dut(hz=None)``, whose pedestrians are exactly the tracks of the published files."""
    out: dict[str, list[str]] = {"train": [], "validation": [], "test": []}
    for location in ("intersection", "roundabout"):
        recs = [r for r in dataset.scenes if r.scene_id.startswith(location)]
        ranked = sorted(recs, key=lambda r: (-int(r.is_class(AgentClass.PEDESTRIAN).sum()), r.scene_id))
        for rank, rec in enumerate(ranked):
            out[_PATTERN[rank % len(_PATTERN)]].append(rec.scene_id)
    return {k: tuple(sorted(v)) for k, v in out.items()}


def split_table(path: str | os.PathLike | None = None, *, download: bool = True) -> str:
    """The derivation of :data:`DUT_SPLIT` as a table: every clip's location, pedestrian tracks in
    the published file, rank within its location and split, and whether the rule reproduces the
    constant."""
    native = load_dut(path, download=download, hz=None)
    rule = dut_split_rule(native)
    split_of = {c: k for k, ids in DUT_SPLIT.items() for c in ids}
    lines = [
        "DUT clip split: stratified by location; within a location, clips ranked by pedestrian tracks in the",
        f"published file (most first, ties by name), dealt as {', '.join(_PATTERN)}, repeating.",
        "",
        f"{'location':<14}{'rank':>4}  {'clip':<17}{'tracks':>7}{'cars':>6}{'seconds':>9}  split",
    ]
    for location in ("intersection", "roundabout"):
        recs = [r for r in native.scenes if r.scene_id.startswith(location)]
        ranked = sorted(recs, key=lambda r: (-int(r.is_class(AgentClass.PEDESTRIAN).sum()), r.scene_id))
        for rank, rec in enumerate(ranked):
            lines.append(
                f"{location:<14}{rank:>4}  {rec.scene_id:<17}{int(rec.is_class(AgentClass.PEDESTRIAN).sum()):>7}"
                f"{int(rec.is_class(AgentClass.VEHICLE).sum()):>6}{rec.duration:>9.1f}  "
                f"{split_of.get(rec.scene_id, '-')}"
            )
    totals = {
        k: (len(ids), sum(int(native.scene(c).is_class(AgentClass.PEDESTRIAN).sum()) for c in ids))
        for k, ids in DUT_SPLIT.items()
    }
    lines.append("")
    lines.append("   ".join(f"{k}: {n} clips, {p} tracks" for k, (n, p) in totals.items()))
    lines.append(f"the rule reproduces DUT_SPLIT: {'yes' if rule == DUT_SPLIT else 'NO'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m predictor.data.dut``: print how the published clip split follows from its rule."""
    import argparse

    from .errors import user_errors

    parser = argparse.ArgumentParser(
        prog="python -m predictor.data.dut", description="Print the DUT clip split and the rule it follows from."
    )
    parser.add_argument(
        "--path", default=None, help="a folder holding the published files (default: SHAREDSPACE_DATA, the cache)"
    )
    parser.add_argument("--no-download", action="store_true", help="never download")
    args = parser.parse_args(argv)
    with user_errors():
        print(split_table(args.path, download=not args.no_download))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
