"""Prediction windows: what the predictor trains and is tested on.

A window is ``obs_len + pred_len`` consecutive frames (default 6 + 6 at 2 Hz: 3 s observed,
3 s predicted). Its *targets* are the pedestrians present in every frame of the window; its
*context* is every agent (pedestrians, vehicles, cyclists) present in at least one of its frames,
with a per-frame mask. A window without a target is dropped. The forecast is made at the last
observed frame, ``t0 = start + obs_len - 1``.

Windows of a multi-scene :class:`~predictor.data.Dataset` are built per scene and concatenated;
``scene_index`` says which scene each came from. Splits (:func:`split_windows`) follow the
dataset's ``split_mode``: by scene (every window goes to its scene's split), or by time within each
scene, so that no window of one split overlaps another:

* **test**: windows whose forecast frame ``t0`` lies in the first ``test_fraction`` (31 %) of the
  recording's frames. On HBS this is the paper's split: 1,081 windows, the first ~9.3 minutes.
* **train / val**: windows that start after the last frame of every test window. The last
  ``val_fraction`` (10 %) of that time range is validation; training windows must end before
  the first validation window starts, so the frames at the boundary are dropped.

The paper had no validation split; ours is what model selection uses. A scene too short for
this rule (:func:`time_split_min_frames`; 182 frames by default) gets a :class:`ShortSceneWarning`
saying what to do.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import warnings
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Iterator, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .atomic import atomic_path
from .recording import AgentClass, Recording

if TYPE_CHECKING:
    from .datasets import Dataset

_CACHE_VERSION = 2  # 2: causal velocities, scene_index / scene_ids


class ShortSceneWarning(UserWarning):
    """A scene is too short for the time split to give every part a window."""


@dataclass(frozen=True)
class WindowConfig:
    """Window settings. Frames, not seconds: at 2 Hz, 6 frames = 3 s."""

    obs_len: int = 6
    pred_len: int = 6
    stride: int = 1
    test_fraction: float = 0.31
    val_fraction: float = 0.10

    def __post_init__(self) -> None:
        if self.obs_len < 2:
            raise ValueError(f"obs_len must be >= 2 frames (a velocity needs two), got {self.obs_len}")
        if self.pred_len < 1:
            raise ValueError(f"pred_len must be >= 1 frame, got {self.pred_len}")
        if self.stride < 1:
            raise ValueError(f"stride must be >= 1 frame, got {self.stride}")
        for name in ("test_fraction", "val_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {v}")

    @property
    def seq_len(self) -> int:
        return self.obs_len + self.pred_len


@dataclass(frozen=True, eq=False)
class WindowSet:
    """Padded, batched windows. W windows, L = obs_len + pred_len frames, M agent slots.

    In every window the targets come first (slots ``0 .. n_targets-1``), then the other agents.

    Attributes:
        start: (W,) index of each window's first frame in its scene's recording.
        agent_index: (W, M) column of each slot's agent in its scene's recording, -1 for padding.
        agent_class: (W, M) int8 :class:`AgentClass` code, -1 for padding.
        n_targets: (W,) number of target pedestrians.
        positions: (W, L, M, 2) float32 metres, 0 where absent.
        velocities: (W, L, M, 2) float32 m/s, the recording's causal backward differences (0 where
            absent or unknown; the first frame's may use the frame before the window).
        present: (W, L, M) bool.
        times: (W, L) seconds.
        obs_len, pred_len: frames.
        dt: seconds per frame.
        source: the recording's source (or the dataset's name).
        scene_index: (W,) index of each window's scene in ``scene_ids`` (= ``dataset.scenes``).
        scene_ids: (S,) str, the scene id of every scene the windows were built from.
    """

    start: np.ndarray
    agent_index: np.ndarray
    agent_class: np.ndarray
    n_targets: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    present: np.ndarray
    times: np.ndarray
    obs_len: int
    pred_len: int
    dt: float
    source: str = "<memory>"
    scene_index: np.ndarray | None = None
    scene_ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.scene_index is None:
            object.__setattr__(self, "scene_index", np.zeros(self.start.shape[0], np.int64))
        if self.scene_ids is None:
            object.__setattr__(self, "scene_ids", np.array(["0"]))
        object.__setattr__(self, "scene_ids", np.asarray(self.scene_ids, dtype=str).reshape(-1))
        if self.scene_index.shape != self.start.shape:
            raise ValueError(f"WindowSet.scene_index has shape {self.scene_index.shape}, expected {self.start.shape}")

    @property
    def num_scenes(self) -> int:
        return int(self.scene_ids.shape[0])

    def __len__(self) -> int:
        return int(self.start.shape[0])

    def __repr__(self) -> str:
        return (
            f"WindowSet(windows={len(self)}, frames={self.seq_len} ({self.obs_len}+{self.pred_len}), "
            f"slots={self.num_slots}, targets={int(self.n_targets.sum())}, scenes={self.num_scenes}, "
            f"source={self.source!r})"
        )

    @property
    def seq_len(self) -> int:
        return self.obs_len + self.pred_len

    @property
    def num_slots(self) -> int:
        return int(self.agent_index.shape[1])

    @property
    def forecast_frame(self) -> np.ndarray:
        """(W,) index of the last observed frame, where the forecast is made."""
        return self.start + self.obs_len - 1

    @property
    def is_target(self) -> np.ndarray:
        """(W, M) bool."""
        return np.arange(self.num_slots)[None, :] < self.n_targets[:, None]

    @property
    def valid(self) -> np.ndarray:
        """(W, M) bool: slot holds an agent."""
        return self.agent_index >= 0

    def slots_of_class(self, *classes: AgentClass | str | int) -> np.ndarray:
        """(W, M) bool: slots holding an agent of one of ``classes``."""
        codes = [int(AgentClass.parse(c)) for c in classes]
        return np.isin(self.agent_class, codes)

    def subset(self, index: np.ndarray | slice) -> "WindowSet":
        """Windows selected by index, bool mask or slice (slots trimmed to the subset's maximum)."""
        idx = np.arange(len(self))[index] if not isinstance(index, np.ndarray) or index.dtype == bool else index
        m = int((self.agent_index[idx] >= 0).sum(1).max()) if len(idx) else 0
        return WindowSet(
            start=self.start[idx],
            agent_index=self.agent_index[idx, :m],
            agent_class=self.agent_class[idx, :m],
            n_targets=self.n_targets[idx],
            positions=self.positions[idx, :, :m],
            velocities=self.velocities[idx, :, :m],
            present=self.present[idx, :, :m],
            times=self.times[idx],
            obs_len=self.obs_len,
            pred_len=self.pred_len,
            dt=self.dt,
            source=self.source,
            scene_index=self.scene_index[idx],
            scene_ids=self.scene_ids,
        )

    def batches(self, batch_size: int, *, shuffle: bool = False,
                rng: np.random.Generator | None = None) -> Iterator["WindowSet"]:
        """Iterate over sub-sets of ``batch_size`` windows (the last may be smaller)."""
        order = np.arange(len(self))
        if shuffle:
            (rng or np.random.default_rng()).shuffle(order)
        for i in range(0, len(order), batch_size):
            yield self.subset(order[i : i + batch_size])

    def to_npz(self, path: str | os.PathLike) -> None:
        """Write atomically as an ``.npz`` file."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self)}
        arrays = {k: np.asarray(v) for k, v in arrays.items()}
        _atomic_savez(Path(path), arrays)

    @classmethod
    def from_npz(cls, path: str | os.PathLike) -> "WindowSet":
        with np.load(path, allow_pickle=False) as z:
            kw = {f.name: z[f.name] for f in fields(cls) if f.name in z.files}  # older files: one scene
        for k in ("obs_len", "pred_len"):
            kw[k] = int(kw[k])
        kw["dt"] = float(kw["dt"])
        kw["source"] = str(kw["source"])
        return cls(**kw)


def build_windows(data: "Recording | Dataset | Sequence[Recording]", config: WindowConfig | None = None) -> WindowSet:
    """All prediction windows of a recording or of every scene of a dataset, vectorised over
    windows and agents.

    Args:
        data: one :class:`Recording`, a :class:`~predictor.data.Dataset` or a list of recordings
            (scenes at one rate).
        config: window settings (default :class:`WindowConfig`).

    Returns:
        One :class:`WindowSet`, ordered by scene then start frame; ``scene_index`` gives each
        window's scene, ``start`` and ``agent_index`` refer to that scene's recording.
    """
    cfg = config or WindowConfig()
    if isinstance(data, Recording):
        return _scene_windows(data, cfg)
    from .datasets import as_dataset

    ds = as_dataset(data)
    parts = [_scene_windows(rec, cfg) for rec in ds.scenes]
    ids = np.array([rec.scene_id for rec in ds.scenes], dtype=str)
    return _concatenate(parts, ids, ds.name, ds.dt, cfg)


def concatenate_windows(parts: Sequence[WindowSet]) -> WindowSet:
    """Windows of several sets (e.g. two datasets' training splits) as one set: slots padded to the
    widest, ``scene_index`` renumbered over the joined ``scene_ids`` (prefixed by each set's source
    when two sets name a scene alike). All sets must share obs_len, pred_len and the rate."""
    parts = [p for p in parts]
    if not parts:
        raise ValueError("concatenate_windows needs at least one WindowSet")
    first = parts[0]
    for p in parts[1:]:
        if ((p.obs_len, p.pred_len) != (first.obs_len, first.pred_len)
                or abs(p.dt - first.dt) > 1e-9 * max(1.0, first.dt)):
            raise ValueError(f"cannot join windows of {p.source!r} ({p.obs_len}+{p.pred_len} frames, "
                             f"dt {p.dt:g} s) with "
                             f"{first.source!r} ({first.obs_len}+{first.pred_len}, dt {first.dt:g} s)")
    names = [np.asarray(p.scene_ids, dtype=str) for p in parts]
    flat = np.concatenate(names)
    if len(set(flat.tolist())) < len(flat):
        names = [np.array([f"{p.source}/{n}" for n in ids], dtype=str) for p, ids in zip(parts, names, strict=True)]
    offsets = np.cumsum([0] + [len(n) for n in names[:-1]])
    cfg = WindowConfig(obs_len=first.obs_len, pred_len=first.pred_len)
    joined = _concatenate(parts, np.concatenate(names), "+".join(dict.fromkeys(p.source for p in parts)), first.dt, cfg)
    return dataclasses.replace(
        joined, scene_index=np.concatenate([p.scene_index + o for p, o in zip(parts, offsets, strict=True)])
    )


def _concatenate(parts: list[WindowSet], scene_ids: np.ndarray, source: str, dt: float, cfg: WindowConfig) -> WindowSet:
    M = max((p.num_slots for p in parts), default=0)

    def pad(a: np.ndarray, axis: int, fill) -> np.ndarray:
        width = [(0, 0)] * a.ndim
        width[axis] = (0, M - a.shape[axis])
        return np.pad(a, width, constant_values=fill)

    L = cfg.seq_len
    return WindowSet(
        start=np.concatenate([p.start for p in parts]).astype(np.int64),
        agent_index=np.concatenate([pad(p.agent_index, 1, -1) for p in parts]).astype(np.int64).reshape(-1, M),
        agent_class=np.concatenate([pad(p.agent_class, 1, -1) for p in parts]).astype(np.int8).reshape(-1, M),
        n_targets=np.concatenate([p.n_targets for p in parts]).astype(np.int64),
        positions=np.concatenate([pad(p.positions, 2, 0.0) for p in parts]).astype(np.float32).reshape(-1, L, M, 2),
        velocities=np.concatenate([pad(p.velocities, 2, 0.0) for p in parts]).astype(np.float32).reshape(-1, L, M, 2),
        present=np.concatenate([pad(p.present, 2, False) for p in parts]).astype(bool).reshape(-1, L, M),
        times=np.concatenate([p.times for p in parts]).reshape(-1, L),
        obs_len=cfg.obs_len,
        pred_len=cfg.pred_len,
        dt=dt,
        source=source,
        scene_index=np.concatenate([np.full(len(p), i, np.int64) for i, p in enumerate(parts)]),
        scene_ids=scene_ids,
    )


def _scene_windows(recording: Recording, cfg: WindowConfig) -> WindowSet:
    L = cfg.seq_len
    T, N = recording.present.shape
    if T < L:
        return _empty(recording, cfg)
    pres = recording.present
    stack = sliding_window_view(pres, L, axis=0)[:: cfg.stride]  # (W0, N, L)
    all_present = stack.all(-1)
    any_present = stack.any(-1)
    is_ped = recording.agent_class == int(AgentClass.PEDESTRIAN)
    target = all_present & is_ped[None, :]
    n_targets = target.sum(1)
    keep = n_targets > 0
    starts = (np.arange(stack.shape[0]) * cfg.stride)[keep]
    target, any_present, n_targets = target[keep], any_present[keep], n_targets[keep]
    if not len(starts):
        return _empty(recording, cfg)

    # targets first, then other present agents; ties by column (i.e. agent id)
    rank = np.where(target, 0, np.where(any_present, 1, 2))
    key = rank * (N + 1) + np.arange(N)[None, :]
    n_slots = int(any_present.sum(1).max())
    order = np.argsort(key, axis=1, kind="stable")[:, :n_slots]  # (W, M)
    valid = np.take_along_axis(any_present, order, 1)
    agent_index = np.where(valid, order, -1)

    frames = starts[:, None] + np.arange(L)[None, :]  # (W, L)
    cols = np.where(valid, order, 0)
    f_idx = frames[:, :, None]
    c_idx = cols[:, None, :]
    present = recording.present[f_idx, c_idx] & valid[:, None, :]
    positions = np.where(present[..., None], recording.positions[f_idx, c_idx], 0.0).astype(np.float32)
    velocities = np.where(present[..., None], recording.velocities[f_idx, c_idx], 0.0).astype(np.float32)
    agent_class = np.where(valid, recording.agent_class[cols], -1).astype(np.int8)
    return WindowSet(
        start=starts.astype(np.int64),
        agent_index=agent_index.astype(np.int64),
        agent_class=agent_class,
        n_targets=n_targets.astype(np.int64),
        positions=positions,
        velocities=velocities,
        present=present,
        times=recording.times[frames],
        obs_len=cfg.obs_len,
        pred_len=cfg.pred_len,
        dt=recording.dt,
        source=recording.source,
        scene_ids=np.array([recording.scene_id]),
    )


@dataclass(frozen=True)
class Splits:
    """Window indices of each split (see the module docstring).

    Attributes:
        train, val, test: window indices into the :class:`WindowSet`.
        test_frames, train_frames, val_frames: ``[start, stop)`` frames each split covers in a
            single-scene time split (in a multi-scene split: the first scene's; see ``scene_frames``).
        mode: ``"time"`` or ``"scene"``.
        scenes: scene ids of the scenes with windows in each split (``"train"``, ``"val"``, ``"test"``).
        scene_frames: time mode: scene id -> split -> ``[start, stop)`` frames in that scene.
    """

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    test_frames: tuple[int, int]
    train_frames: tuple[int, int]
    val_frames: tuple[int, int]
    mode: str = "time"
    scenes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    scene_frames: dict[str, dict[str, tuple[int, int]]] = field(default_factory=dict)

    def describe(self) -> str:
        def rng(r: tuple[int, int]) -> str:
            return f"frames [{r[0]}, {r[1]})"

        def n_scenes(name: str) -> str:
            k = len(self.scenes.get(name, ()))
            return f"{k} scene{'s' if k != 1 else ''}"

        if self.mode == "time" and len(self.scene_frames) <= 1:
            return (
                f"test {len(self.test)} windows ({rng(self.test_frames)}), "
                f"train {len(self.train)} ({rng(self.train_frames)}), "
                f"val {len(self.val)} ({rng(self.val_frames)})"
            )
        how = "by scene" if self.mode == "scene" else f"by time within each of {len(self.scene_frames)} scenes"
        return (
            f"{how}: test {len(self.test)} windows ({n_scenes('test')}), "
            f"train {len(self.train)} ({n_scenes('train')}), "
            f"val {len(self.val)} ({n_scenes('val')})"
        )


def time_split_min_frames(config: WindowConfig | None = None) -> int:
    """Fewest frames a scene needs for the time split to leave room for a test, a training and a
    validation window (ignoring who is present): 182 for the defaults (6 + 6 frames, 31 % / 10 %)."""
    cfg = config or WindowConfig()
    L, P = cfg.seq_len, cfg.pred_len
    T = np.arange(L, 1_000_000)
    test_cut = np.floor(cfg.test_fraction * T).astype(np.int64)
    has_test = test_cut >= cfg.obs_len  # a window with its forecast frame before the cut
    test_end = np.where(has_test, test_cut + P, 0)  # a test window ends at most here
    rest = T - test_end
    val_len = np.floor(cfg.val_fraction * rest).astype(np.int64)
    has_val = (val_len >= L) if cfg.val_fraction > 0 else np.ones_like(has_test)
    has_train = rest - np.where(cfg.val_fraction > 0, np.maximum(val_len, L), 0) >= L
    ok = has_val & has_train & (has_test | (cfg.test_fraction == 0))
    return int(T[np.argmax(ok)]) if ok.any() else int(T[-1])


def _time_split(start: np.ndarray, L: int, obs_len: int, num_frames: int, cfg: WindowConfig):
    end = start + L  # exclusive
    t0 = start + obs_len - 1
    test_cut = int(np.floor(cfg.test_fraction * num_frames))
    test = np.nonzero(t0 < test_cut)[0]
    test_end = int(end[test].max()) if len(test) else 0
    rest = np.nonzero(start >= test_end)[0]
    rest_start = int(start[rest].min()) if len(rest) else test_end
    rest_end = int(end[rest].max()) if len(rest) else test_end
    val_cut = rest_end - int(np.floor(cfg.val_fraction * (rest_end - rest_start)))
    val = rest[start[rest] >= val_cut] if cfg.val_fraction > 0 else rest[:0]
    val_start = int(start[val].min()) if len(val) else rest_end
    train = rest[end[rest] <= val_start]
    frames = {
        "test": (0, test_end),
        "train": (
            int(start[train].min()) if len(train) else test_end, int(end[train].max()) if len(train) else test_end
        ),
        "val": (val_start, int(end[val].max()) if len(val) else val_start),
    }
    return train, val, test, frames


def split_windows(
    windows: WindowSet,
    dataset_or_num_frames: "int | Recording | Dataset | Sequence[Recording]",
    config: WindowConfig | None = None,
) -> Splits:
    """Split windows without overlap, by time or by scene (see the module docstring).

    Args:
        windows: from :func:`build_windows`.
        dataset_or_num_frames: the :class:`~predictor.data.Dataset` (or recording, or list of
            recordings) the windows were built from, which gives the split mode; or, for windows
            of one scene, its number of frames (a time split).
        config: fractions of the time split (default :class:`WindowConfig`).

    Warns:
        ShortSceneWarning: in time mode, a scene shorter than :func:`time_split_min_frames`
            leaves a split without windows; the message gives its length, the length needed and
            what to do.
    """
    cfg = config or WindowConfig()
    if isinstance(dataset_or_num_frames, (int, np.integer)):
        if windows.num_scenes > 1 and len(np.unique(windows.scene_index)) > 1:
            raise ValueError(
                f"the windows come from {windows.num_scenes} scenes; pass the Dataset they were built from, "
                "not a number of frames"
            )
        sid = str(windows.scene_ids[0]) if windows.num_scenes else "0"
        return _split_by_time(windows, [int(dataset_or_num_frames)], [sid], windows.source, cfg)

    from .datasets import as_dataset

    ds = as_dataset(dataset_or_num_frames)
    ids = [rec.scene_id for rec in ds.scenes]
    if list(windows.scene_ids) != ids:
        raise ValueError(
            f"the windows were built from scenes {_short(list(windows.scene_ids))}, not from the scenes of "
            f"{ds.name} ({_short(ids)}); build them with build_windows(dataset)"
        )
    if ds.split_mode == "time":
        return _split_by_time(windows, [rec.num_frames for rec in ds.scenes], ids, ds.name, cfg)
    owner = np.full(len(ids), -1)
    for k, key in enumerate(("train", "validation", "test")):
        for sid in ds.scene_splits.get(key, ()):
            owner[ids.index(sid)] = k
    of_window = owner[windows.scene_index] if len(windows) else np.zeros(0, np.int64)
    parts = [np.nonzero(of_window == k)[0] for k in range(3)]
    scenes = {
        name: tuple(ids[i] for i in np.unique(windows.scene_index[idx]))
        for name, idx in zip(("train", "val", "test"), parts, strict=True)
    }
    return Splits(
        train=parts[0], val=parts[1], test=parts[2],
        test_frames=(0, 0), train_frames=(0, 0), val_frames=(0, 0),
        mode="scene", scenes=scenes,
    )


def _short(ids: list[str], n: int = 6) -> str:
    return ", ".join(ids[:n]) + (f", ... ({len(ids)} in all)" if len(ids) > n else "")


def _split_by_time(windows: WindowSet, num_frames: list[int], ids: list[str], name: str, cfg: WindowConfig) -> Splits:
    L, O = windows.seq_len, windows.obs_len
    parts: dict[str, list[np.ndarray]] = {"train": [], "val": [], "test": []}
    scene_frames: dict[str, dict[str, tuple[int, int]]] = {}
    need = time_split_min_frames(cfg)
    for s, (T, sid) in enumerate(zip(num_frames, ids, strict=True)):
        idx = np.nonzero(windows.scene_index == s)[0] if len(ids) > 1 else np.arange(len(windows))
        train, val, test, frames = _time_split(windows.start[idx], L, O, T, cfg)
        for key, sel in (("train", train), ("val", val), ("test", test)):
            parts[key].append(idx[sel])
        scene_frames[sid] = frames
        empty = [k for k, sel in (("test", test), ("train", train), ("val", val)) if not len(sel)]
        if cfg.val_fraction == 0:
            empty = [k for k in empty if k != "val"]
        if cfg.test_fraction == 0:
            empty = [k for k in empty if k != "test"]
        if T < need and len(idx) and empty:
            where = f"{name} scene {sid!r}" if len(ids) > 1 or sid != "0" else name
            warnings.warn(
                ShortSceneWarning(
                    f"{where} has {T} frames but a time split with test_fraction {cfg.test_fraction:g} and "
                    f"val_fraction {cfg.val_fraction:g} of {cfg.obs_len}+{cfg.pred_len}-frame windows needs at least "
                    f"{need}, so its "
                    f"{' and '.join(empty)} part{'s are' if len(empty) > 1 else ' is'} empty; split by scene "
                    f"(split_mode='scene') or use smaller fractions (WindowConfig(test_fraction=..., val_fraction=...))"
                ),
                stacklevel=3,
            )
    out = {k: np.sort(np.concatenate(v)) if v else np.zeros(0, np.int64) for k, v in parts.items()}
    first = scene_frames[ids[0]] if ids else {"test": (0, 0), "train": (0, 0), "val": (0, 0)}
    scenes = {
        key: tuple(ids[i] for i in np.unique(windows.scene_index[out[key]])) if len(ids) > 1 else
        ((ids[0],) if len(out[key]) else ())
        for key in out
    }
    return Splits(
        train=out["train"], val=out["val"], test=out["test"],
        test_frames=first["test"], train_frames=first["train"], val_frames=first["val"],
        mode="time", scenes=scenes, scene_frames=scene_frames,
    )


def recording_fingerprint(recording: Recording) -> str:
    """A sha256 over the recording's arrays: the cache key's data part."""
    h = hashlib.sha256()
    for arr in (recording.times, recording.agent_ids, recording.agent_class, recording.positions, recording.velocities,
                recording.present):
        a = np.ascontiguousarray(arr)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def cached_windows(
    data: "Recording | Dataset | Sequence[Recording]",
    config: WindowConfig | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> WindowSet:
    """:func:`build_windows`, memoised on disk under a key hashing the data and the settings.

    Args:
        data: a recording, a dataset or a list of recordings (as :func:`build_windows`).
        cache_dir: where to keep ``windows-<key>.npz`` (default: the user cache directory).
    """
    from .hbs import cache_dir as default_cache_dir

    cfg = config or WindowConfig()
    settings = {k: v for k, v in asdict(cfg).items() if k in ("obs_len", "pred_len", "stride")}
    if isinstance(data, Recording):
        fingerprint = recording_fingerprint(data) + data.scene_id
    else:
        from .datasets import as_dataset

        ds = as_dataset(data)
        fingerprint = "".join(recording_fingerprint(rec) + rec.scene_id for rec in ds.scenes) + ds.name
    text = fingerprint + repr(sorted(settings.items())) + f"v{_CACHE_VERSION}"
    key = hashlib.sha256(text.encode()).hexdigest()[:20]
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir() / "windows"
    path = directory / f"windows-{key}.npz"
    if path.is_file():
        try:
            return WindowSet.from_npz(path)
        except Exception:  # a damaged cache entry is rebuilt, never trusted
            path.unlink(missing_ok=True)
    ws = build_windows(data, cfg)
    try:
        ws.to_npz(path)
    except OSError:
        pass  # a read-only cache is not an error
    return ws


def _atomic_savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)


def _empty(recording: Recording, cfg: WindowConfig) -> WindowSet:
    L = cfg.seq_len
    return WindowSet(
        start=np.zeros(0, np.int64),
        agent_index=np.zeros((0, 0), np.int64),
        agent_class=np.zeros((0, 0), np.int8),
        n_targets=np.zeros(0, np.int64),
        positions=np.zeros((0, L, 0, 2), np.float32),
        velocities=np.zeros((0, L, 0, 2), np.float32),
        present=np.zeros((0, L, 0), bool),
        times=np.zeros((0, L)),
        obs_len=cfg.obs_len,
        pred_len=cfg.pred_len,
        dt=recording.dt,
        source=recording.source,
        scene_ids=np.array([recording.scene_id]),
    )
