"""Datasets: named collections of scenes with a split rule, and the registry every command reads.

A :class:`Dataset` is one or many :class:`Recording` scenes (one per clip) on one clock, plus how
its prediction windows are split:

* ``split_mode="time"``: every scene is split by time (HBS: one 30-minute scene, the paper's test
  part first; see :func:`~predictor.data.split_windows`);
* ``split_mode="scene"``: whole scenes per split, listed in ``scene_splits`` (DUT's published clip
  split; a multi-scene CSV gets :func:`default_scene_splits`).

``load_dataset(spec)`` resolves ``"hbs"``, ``"dut"``, any name added with :func:`register_dataset`,
a path to a CSV in the schema, a :class:`Recording` or a :class:`Dataset`. Command-line tools add
the same options with :func:`add_data_arguments` and read them with :func:`dataset_from_args`.
"""

from __future__ import annotations

import argparse
import inspect
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator, Mapping, Sequence, Union

from .exceptions import DataError, RateMismatch, did_you_mean
from .rate import check_rate, resample
from .recording import AgentClass, Recording

SPLIT_MODES = ("time", "scene")
SPLIT_NAMES = ("train", "validation", "test")
#: fractions of a multi-scene CSV's scenes that :func:`default_scene_splits` puts in test / validation
DEFAULT_SCENE_TEST_FRACTION = 0.31
DEFAULT_SCENE_VAL_FRACTION = 0.10


def default_scene_splits(
    scene_ids: Sequence[str],
    *,
    test_fraction: float = DEFAULT_SCENE_TEST_FRACTION,
    val_fraction: float = DEFAULT_SCENE_VAL_FRACTION,
) -> dict[str, tuple[str, ...]]:
    """The default split of a multi-scene recording, by whole scenes in the order given.

    The same rule as the time split of one long scene, applied to scenes: the first
    ``round(test_fraction * n)`` scenes (at least 1) are test, the last ``round(val_fraction * rest)``
    of the others (at least 1 when 2 or more remain) are validation, the rest train. Deterministic:
    it depends only on the order of the ids (for a CSV, the order in which scenes first appear).

    >>> default_scene_splits(["a", "b", "c", "d", "e"])
    {'train': ('c', 'd'), 'validation': ('e',), 'test': ('a', 'b')}
    """
    ids = [str(s) for s in scene_ids]
    n = len(ids)
    if n == 0:
        return {name: () for name in SPLIT_NAMES}
    n_test = min(n, max(1, int(math.floor(test_fraction * n + 0.5))))
    rest = ids[n_test:]
    n_val = max(1, int(math.floor(val_fraction * len(rest) + 0.5))) if len(rest) >= 2 else 0
    return {
        "train": tuple(rest[: len(rest) - n_val]),
        "validation": tuple(rest[len(rest) - n_val :]),
        "test": tuple(ids[:n_test]),
    }


@dataclass(frozen=True, eq=False)
class Dataset:
    """Scenes sharing one frame rate, with the rule that splits their windows.

    Attributes:
        name: short name (``"hbs"``, ``"dut"``, a file stem, a registered name).
        scenes: the :class:`Recording` of each scene, each with a unique ``scene_id``.
        split_mode: ``"time"`` (each scene split by time) or ``"scene"`` (whole scenes per split).
        scene_splits: for ``"scene"``: scene ids of ``"train"``, ``"validation"`` and ``"test"``
            (disjoint; a scene in none of them is used by no split).
        source: where the data comes from (URL or path).
        citation: how to cite it.
    """

    name: str
    scenes: list[Recording]
    split_mode: str = "time"
    scene_splits: dict[str, tuple[str, ...]] = field(default_factory=dict)
    source: str = ""
    citation: str = ""

    def __post_init__(self) -> None:
        scenes = list(self.scenes)
        object.__setattr__(self, "scenes", scenes)
        if not scenes:
            raise DataError(self.name, "a dataset needs at least one scene")
        for i, rec in enumerate(scenes):
            if not isinstance(rec, Recording):
                raise TypeError(f"dataset {self.name}: scenes[{i}] is a {type(rec).__name__}, expected a Recording")
        ids = [rec.scene_id for rec in scenes]
        seen: set[str] = set()
        for sid in ids:
            if sid in seen:
                raise DataError(
                    self.name, f"scene id {sid!r} appears twice; scene ids must be unique", column="scene_id"
                )
            seen.add(sid)
        if self.split_mode not in SPLIT_MODES:
            raise DataError(
                self.name, f"unknown split_mode {self.split_mode!r}{did_you_mean(self.split_mode, SPLIT_MODES)}; "
                f"expected one of: {', '.join(SPLIT_MODES)}"
            )
        splits = {str(k): tuple(str(s) for s in v) for k, v in dict(self.scene_splits).items()}
        for key in splits:
            if key not in SPLIT_NAMES:
                raise DataError(
                    self.name, f"unknown split {key!r} in scene_splits{did_you_mean(key, SPLIT_NAMES)}; "
                    f"expected: {', '.join(SPLIT_NAMES)}"
                )
        if self.split_mode == "scene":
            owner: dict[str, str] = {}
            for key in SPLIT_NAMES:
                for sid in splits.setdefault(key, ()):
                    if sid not in seen:
                        raise DataError(
                            self.name, f"scene_splits[{key!r}] names scene {sid!r}, which is not in the dataset"
                            f"{did_you_mean(sid, ids)}; scenes: {', '.join(ids)}"
                        )
                    if sid in owner:
                        raise DataError(self.name, f"scene {sid!r} is in both {owner[sid]!r} and {key!r}")
                    owner[sid] = key
            splits = {key: splits[key] for key in SPLIT_NAMES}
        object.__setattr__(self, "scene_splits", splits)
        timed = [rec for rec in scenes if rec.num_frames > 1]
        for rec in timed[1:]:
            check_rate(
                rec.dt, timed[0].dt, what=f"dataset {self.name} (scene {timed[0].scene_id!r})",
                source=f"{self.name} scene {rec.scene_id!r}",
            )

    # ------------------------------------------------------------------ facts
    @property
    def dt(self) -> float:
        """Seconds between frames, shared by every scene."""
        for rec in self.scenes:
            if rec.num_frames > 1:
                return rec.dt
        return self.scenes[0].dt

    @property
    def scene_ids(self) -> tuple[str, ...]:
        return tuple(rec.scene_id for rec in self.scenes)

    @property
    def num_frames(self) -> int:
        """Frames over all scenes."""
        return int(sum(rec.num_frames for rec in self.scenes))

    def __len__(self) -> int:
        return len(self.scenes)

    def __iter__(self) -> Iterator[Recording]:
        return iter(self.scenes)

    def __getitem__(self, index: int) -> Recording:
        return self.scenes[index]

    def __repr__(self) -> str:
        counts = ", ".join(
            f"{c.name.lower()}={sum(int((rec.agent_class == c).sum()) for rec in self.scenes)}" for c in AgentClass
        )
        return (
            f"Dataset(name={self.name!r}, scenes={len(self)}, frames={self.num_frames}, dt={self.dt:g}s, "
            f"split_mode={self.split_mode!r}, agents [{counts}])"
        )

    def scene_index(self, scene_id: str) -> int:
        """Index in :attr:`scenes` of ``scene_id`` (a :class:`DataError` listing the ids otherwise)."""
        sid = str(scene_id)
        for i, rec in enumerate(self.scenes):
            if rec.scene_id == sid:
                return i
        ids = self.scene_ids
        raise DataError(
            self.name, f"no scene {sid!r}{did_you_mean(sid, ids)}; scenes: {', '.join(ids)}", column="scene_id"
        )

    def scene(self, scene_id: str) -> Recording:
        """The recording of one scene (a :class:`DataError` listing the valid ids otherwise)."""
        return self.scenes[self.scene_index(scene_id)]

    def split_of(self, scene_id: str) -> str | None:
        """For ``"scene"`` mode: ``"train"``, ``"validation"`` or ``"test"`` (None if unused);
        for ``"time"`` mode: None (every scene feeds every split)."""
        self.scene_index(scene_id)
        for key, ids in self.scene_splits.items():
            if str(scene_id) in ids:
                return key
        return None

    # ------------------------------------------------------------------ derived datasets
    def select(self, scene_ids: str | Sequence[str]) -> "Dataset":
        """Only the given scenes, in the dataset's order. In ``"scene"`` mode each keeps its split."""
        wanted = [scene_ids] if isinstance(scene_ids, str) else [str(s) for s in scene_ids]
        index = sorted({self.scene_index(s) for s in wanted})
        keep = {self.scenes[i].scene_id for i in index}
        splits = {k: tuple(s for s in v if s in keep) for k, v in self.scene_splits.items()}
        return replace(self, scenes=[self.scenes[i] for i in index], scene_splits=splits)

    def resample(self, hz: float) -> "Dataset":
        """Every scene resampled to ``hz`` (see :func:`~predictor.data.resample`)."""
        return replace(self, scenes=[resample(rec, hz) for rec in self.scenes])

    def check_rate(self, dt_expected: float, *, what: str) -> None:
        """:func:`~predictor.data.check_rate` on this dataset's rate."""
        check_rate(self.dt, dt_expected, what=what, source=f"dataset {self.name}")


# ---------------------------------------------------------------------------- coercion
DatasetLike = Union[Dataset, Recording, Sequence[Recording]]


def as_dataset(data: DatasetLike, *, name: str | None = None) -> Dataset:
    """A :class:`Dataset` from a dataset, a recording (one scene, split by time) or a list of
    recordings (several scenes: split by scene with :func:`default_scene_splits`; one: by time)."""
    if isinstance(data, Dataset):
        return data
    if isinstance(data, Recording):
        return Dataset(name=name or data.source, scenes=[data], split_mode="time", source=data.source)
    scenes = list(data)
    if not scenes:
        raise DataError(name or "<memory>", "a dataset needs at least one scene")
    return _from_scenes(scenes, name=name or as_name(scenes), source=scenes[0].source, scene=None, resample_hz=None)


# ---------------------------------------------------------------------------- the registry
#: name -> loader returning a Dataset (or a Recording / list of Recordings). A loader may accept
#: a ``download`` keyword and an ``hz`` keyword (resample from the source rate), which
#: ``load_dataset(..., download=..., resample_hz=...)`` pass on.
DATASETS: dict[str, Callable[..., DatasetLike]] = {}


def register_dataset(name: str, loader: Callable[..., DatasetLike], *, overwrite: bool = False) -> None:
    """Make ``load_dataset(name)`` and ``--data NAME`` call ``loader``.

    Args:
        name: lower-case letters, digits, ``-``, ``_`` or ``.`` (no path separators).
        loader: called with the keywords it takes of ``download`` (bool) and ``hz`` (the
            ``resample_hz`` asked for, when one is); returns a :class:`Dataset`, a :class:`Recording`
            or a list of them (several: split by scene with :func:`default_scene_splits`).
        overwrite: replace an existing registration (else a ``ValueError``).
    """
    key = str(name).strip().lower()
    if not key or any(c in key for c in "/\\") or not all(c.isalnum() or c in "-_." for c in key):
        raise ValueError(f"dataset name {name!r} must be letters, digits, '-', '_' or '.', without path separators")
    if not callable(loader):
        raise TypeError(f"register_dataset({name!r}): loader must be callable, got {type(loader).__name__}")
    if key in DATASETS and not overwrite:
        raise ValueError(f"a dataset named {key!r} is already registered; pass overwrite=True to replace it")
    DATASETS[key] = loader


def _load_hbs(*, download: bool = True) -> Dataset:
    from .hbs import HBS_CITATION, HBS_URL, load_hbs

    return Dataset(
        name="hbs", scenes=[load_hbs(download=download)], split_mode="time", source=HBS_URL, citation=HBS_CITATION
    )


def _load_dut(*, download: bool = True, hz: float | None = None) -> Dataset:
    from .dut import DUT_HZ, load_dut

    return load_dut(download=download, hz=DUT_HZ if hz is None else hz)


DATASETS["hbs"] = _load_hbs
DATASETS["dut"] = _load_dut


def _call_loader(
    name: str, loader: Callable[..., DatasetLike], download: bool, hz: float | None
) -> tuple[Dataset, bool]:
    """Call a registered loader with the keywords it takes; True if it resampled to ``hz`` itself."""
    try:
        params = inspect.signature(loader).parameters
    except (TypeError, ValueError):
        params = {}
    any_kw = any(p.kind is p.VAR_KEYWORD for p in params.values())
    kwargs: dict = {}
    if "download" in params or any_kw:
        kwargs["download"] = download
    resampled = hz is not None and ("hz" in params or any_kw)
    if resampled:
        kwargs["hz"] = hz  # e.g. DUT: resample from the source rate, not from its 2 Hz default
    data = loader(**kwargs)
    if isinstance(data, Dataset):
        return data, resampled
    if isinstance(data, Recording):
        data = [data]
    if isinstance(data, Sequence) and data and all(isinstance(r, Recording) for r in data):
        source = data[0].source
        ds = _from_scenes(list(data), name=name, source=source, scene=None, resample_hz=None if resampled else hz)
        return ds, hz is not None
    raise TypeError(
        f"the loader registered as {name!r} returned a {type(data).__name__}; "
        "expected a Dataset, a Recording or a list of them"
    )


def _from_scenes(
    scenes: list[Recording], *, name: str, source: str, scene: str | None, resample_hz: float | None
) -> Dataset:
    """A dataset from loose scenes: the split is decided on all of them, then ``scene`` is kept and
    the scenes resampled (before the rate check, so scenes at different rates can be brought to one)."""
    ids = [rec.scene_id for rec in scenes]
    mode = "scene" if len(scenes) > 1 else "time"
    splits = default_scene_splits(ids) if mode == "scene" else {}
    if scene is not None:
        sid = str(scene)
        if sid not in ids:
            raise DataError(
                name, f"no scene {sid!r}{did_you_mean(sid, ids)}; scenes: {', '.join(ids)}", column="scene_id"
            )
        scenes = [scenes[ids.index(sid)]]
        splits = {k: tuple(s for s in v if s == sid) for k, v in splits.items()}
    if resample_hz is not None:
        scenes = [resample(rec, resample_hz) for rec in scenes]
    return Dataset(name=name, scenes=scenes, split_mode=mode, scene_splits=splits, source=source)


def _load_path(path: Path, label_map: Mapping | None, scene: str | None, resample_hz: float | None) -> Dataset:
    from .io import read_scenes

    if path.is_dir():
        if (path / "hbs.csv").is_file():
            path = path / "hbs.csv"
        elif (path / "trajectories_filtered").is_dir() or (path / "dut" / "trajectories_filtered").is_dir():
            from .dut import DUT_HZ, load_dut

            ds = load_dut(path, download=False, hz=DUT_HZ if resample_hz is None else resample_hz)
            return ds if scene is None else ds.select(scene)
        else:
            raise DataError(
                path, "is a directory; expected a CSV file in the sharedspace schema, a directory holding hbs.csv, "
                "or a DUT folder holding trajectories_filtered/"
            )
    if not path.is_file():
        raise DataError(path, f"no such file; --data takes {_spec_help()}")
    scenes = read_scenes(path, label_map)
    return _from_scenes(scenes, name=path.stem, source=str(path), scene=scene, resample_hz=resample_hz)


def _spec_help() -> str:
    return ", ".join(sorted(DATASETS)) + ", a registered name, or a path to a CSV in the sharedspace schema"


def load_dataset(
    spec: "str | os.PathLike | Dataset | Recording | Sequence[Recording]",
    *,
    scene: str | None = None,
    resample_hz: float | None = None,
    download: bool = True,
    label_map: Mapping | None = None,
) -> Dataset:
    """Resolve a dataset by name, path or object.

    Args:
        spec: ``"hbs"`` (checksum-verified), ``"dut"``, a name added with :func:`register_dataset`,
            a path to a CSV in the schema (no checksum; one scene: split by time; several
            ``scene_id`` values: split by scene with :func:`default_scene_splits`), a directory
            holding ``hbs.csv`` or DUT's ``trajectories_filtered/``, a :class:`Recording`, a list of
            recordings or a :class:`Dataset`.
        scene: keep only this scene (a :class:`DataError` listing the valid ids otherwise); in a
            scene-split dataset it keeps its split.
        resample_hz: resample every scene to this rate (frames per second).
        download: allow registered loaders to download missing data.
        label_map: extra CSV labels (see :func:`~predictor.data.read_scenes`).

    Raises:
        DataError: unknown name or missing file ("did you mean" for misspelt names), malformed
            file, unknown scene; :class:`RateMismatch` for scenes at different rates.
        DatasetNotFound, ChecksumMismatch: from the built-in downloaders.
    """
    if isinstance(spec, (Dataset, Recording)):
        ds = as_dataset(spec)
    elif isinstance(spec, Sequence) and not isinstance(spec, (str, bytes)) and all(
        isinstance(r, Recording) for r in spec
    ):
        scenes = list(spec)
        if not scenes:
            raise DataError("<memory>", "a dataset needs at least one scene")
        return _from_scenes(scenes, name=as_name(scenes), source=scenes[0].source, scene=scene, resample_hz=resample_hz)
    elif isinstance(spec, (str, os.PathLike)):
        text = os.fspath(spec)
        key = text.strip().lower()
        if key in DATASETS:
            ds, resampled = _call_loader(key, DATASETS[key], download, resample_hz)
            if resampled:
                resample_hz = None
        else:
            path = Path(text).expanduser()
            if path.exists() or any(c in text for c in "/\\") or text.lower().endswith(".csv"):
                return _load_path(path, label_map, scene, resample_hz)
            raise DataError(text, f"unknown dataset{did_you_mean(key, sorted(DATASETS))}; expected {_spec_help()}")
    else:
        raise TypeError(f"load_dataset: cannot make a dataset from a {type(spec).__name__}")
    if scene is not None:
        ds = ds.select(str(scene))
    if resample_hz is not None:
        ds = ds.resample(resample_hz)
    return ds


def as_name(scenes: Sequence[Recording]) -> str:
    """The name of a dataset made of loose recordings: their common source, else ``"<memory>"``."""
    return scenes[0].source if all(r.source == scenes[0].source for r in scenes) else "<memory>"


# ---------------------------------------------------------------------------- command line
def _positive_hz(text: str) -> float:
    try:
        hz = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a rate in Hz (frames per second), e.g. 2, got {text!r}") from None
    if not (math.isfinite(hz) and hz > 0):
        raise argparse.ArgumentTypeError(f"expected a positive rate in Hz, got {text!r}")
    return hz


def add_data_arguments(parser: argparse.ArgumentParser, *, default: str = "hbs") -> argparse.ArgumentParser:
    """Add the data options every command shares: ``--data``, ``--scene``, ``--resample``, ``--no-download``.

    Read them back with :func:`dataset_from_args`. Returns the parser.
    """
    group = parser.add_argument_group("data")
    group.add_argument(
        "--data", metavar="{hbs,dut,PATH}", default=default,
        help=f"dataset: hbs (checksum-verified), dut, a registered name, or a CSV in the sharedspace schema "
        f"(one or many scene_id; no checksum). Default: {default}",
    )
    group.add_argument("--scene", metavar="ID", default=None, help="keep only this scene (clip) of the dataset")
    group.add_argument(
        "--resample", metavar="HZ", type=_positive_hz, default=None,
        help="resample every scene to HZ frames per second (linear interpolation, never across gaps)",
    )
    group.add_argument(
        "--no-download", action="store_true", help="never download; use SHAREDSPACE_DATA or the cache only"
    )
    return parser


def dataset_from_args(args: argparse.Namespace) -> Dataset:
    """The :class:`Dataset` named by the options of :func:`add_data_arguments`.

    Raises the data layer's one-line errors (wrap the call in :func:`~predictor.data.user_errors`)."""
    return load_dataset(
        getattr(args, "data", "hbs") or "hbs",
        scene=getattr(args, "scene", None),
        resample_hz=getattr(args, "resample", None),
        download=not getattr(args, "no_download", False),
    )


__all__ = [
    "DATASETS",
    "Dataset",
    "RateMismatch",
    "add_data_arguments",
    "as_dataset",
    "dataset_from_args",
    "default_scene_splits",
    "load_dataset",
    "register_dataset",
]
