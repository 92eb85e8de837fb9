"""The driving-scenario protocol: which recorded cars become numbered scenarios, their splits, and their reach.

One definition shared by the environment (``sharedspace_env.scenarios.ScenarioSet`` builds its
scenarios from :func:`scenario_cars`) and by the predictor's env-holdout training
(``predictor.train.env_holdout_windows`` drops the windows that touch :func:`reachable_frames`),
so a checkpoint's holdout always covers what an episode of the env can read.

A scenario replaces one recorded car: the ego takes over at the car's 6th recorded frame (index 5;
frames 0-5 are the history), its goal is the car's last recorded position, and the episode lasts at
most the recorded drive plus :data:`TIMEOUT_MARGIN` seconds. At its last decision the forecasts
look :data:`FORECAST_HORIZON` frames further (the ground-truth forecaster reads them, a learned one
is judged against them), so a scenario can reach the recording's frames
``first .. last + timeout margin + horizon`` of its car.

Protocols (:data:`PROTOCOLS`):

- ``"hbs"``: the published HBS benchmark (Golchoubian et al., IEEE T-IV 2024): cars ordered by
  agent id and numbered 0, 1, ...; the last 20 dropped; 10 ids excluded (they keep their numbers);
  validation 0-48, train 49-247, test 248-310 (48 / 195 / 58 scenarios on HBS). Its list is
  fixed: no scenario is dropped for a degenerate start.
- ``"all"``: every car of every scene with at least ``HISTORY_FRAMES + 1`` frames, one split ``"all"``.
- ``"scene"``: like ``"all"``, and a scenario's split is its scene's split (the dataset's
  ``scene_splits``, e.g. DUT's published clip split).

Numbering over several scenes: scene by scene in the dataset's order, cars by agent id within a
scene, so scenario ids are unique across scenes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .datasets import Dataset, as_dataset
from .exceptions import DataError
from .recording import AgentClass, Recording

#: frames of the car's recording used as history before the ego takes over (indices 0-5)
HISTORY_FRAMES = 6
#: seconds an episode may run after the recorded drive's end (the published benchmark's 15 s)
TIMEOUT_MARGIN = 15.0
#: frames the forecasts look ahead of a decision (3 s at 2 Hz)
FORECAST_HORIZON = 6


@dataclass(frozen=True)
class ScenarioProtocol:
    """How the cars of a dataset become numbered scenarios and how the numbers are split.

    Attributes:
        name: the name used in the env config (``"scenario_protocol"``).
        drop_last: cars dropped from the end of the numbering (per scene).
        excluded: scenario ids skipped (they keep their numbers).
        splits: split name -> inclusive id range ``(lo, hi)``.
        by_scene: a scenario's split is its scene's split (``Dataset.scene_splits``).
        published: a fixed published list: no scenario is left out for a degenerate start.
    """

    name: str
    drop_last: int = 0
    excluded: frozenset[int] = frozenset()
    splits: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    by_scene: bool = False
    published: bool = False

    @property
    def split_names(self) -> tuple[str, ...]:
        return ("train", "validation", "test") if self.by_scene else tuple(self.splits)

    def split_of(self, scenario_id: int, scene_split: str | None = None) -> str | None:
        """The split of scenario ``scenario_id`` (in a scene of split ``scene_split`` for ``by_scene``)."""
        if self.by_scene:
            return scene_split
        for name, (lo, hi) in self.splits.items():
            if lo <= scenario_id <= hi:
                return name
        return None


HBS_PROTOCOL = ScenarioProtocol(
    name="hbs",
    drop_last=20,
    excluded=frozenset({23, 145, 193, 194, 220, 250, 251, 272, 273, 309}),
    splits={"validation": (0, 48), "train": (49, 247), "test": (248, 310)},
    published=True,
)
ALL_PROTOCOL = ScenarioProtocol(name="all", splits={"all": (0, 10**9)})
SCENE_PROTOCOL = ScenarioProtocol(name="scene", by_scene=True)
#: registry of scenario protocols, by the name used in the env config (``"scenario_protocol"``)
PROTOCOLS: dict[str, ScenarioProtocol] = {"hbs": HBS_PROTOCOL, "all": ALL_PROTOCOL, "scene": SCENE_PROTOCOL}


def get_protocol(protocol: "ScenarioProtocol | str") -> ScenarioProtocol:
    """A protocol object from a registered name (a ``ValueError`` naming the known ones otherwise)."""
    if isinstance(protocol, ScenarioProtocol):
        return protocol
    if protocol not in PROTOCOLS:
        from .exceptions import did_you_mean

        raise ValueError(f"unknown scenario protocol {protocol!r}{did_you_mean(str(protocol), list(PROTOCOLS))}; "
                         f"expected one of {', '.join(PROTOCOLS)}")
    return PROTOCOLS[protocol]


@dataclass(frozen=True)
class ScenarioCar:
    """One scenario's car: where it is in the dataset and which frames it spans.

    Attributes:
        scenario_id: unique over the dataset.
        scene_index: index into ``dataset.scenes``; ``scene_id`` its id.
        column: the car's column in that scene's recording; ``agent_id`` its id.
        split: the protocol's split (``None``: in no split).
        first_frame, last_frame: the car's first and last recorded frame in the scene.
    """

    scenario_id: int
    scene_index: int
    scene_id: str
    column: int
    agent_id: int
    split: str | None
    first_frame: int
    last_frame: int

    @property
    def length(self) -> int:
        return self.last_frame - self.first_frame + 1


def timeout_steps(dt: float, timeout_margin: float = TIMEOUT_MARGIN) -> int:
    """Decision steps of the timeout margin at ``dt`` seconds per frame (30 at 2 Hz)."""
    return int(round(timeout_margin / dt))


def scenario_cars(data: "Dataset | Recording", protocol: "ScenarioProtocol | str" = "hbs") -> list[ScenarioCar]:
    """Every scenario of ``data`` under ``protocol``, in id order (cars too short for a history and one
    step, fewer than ``HISTORY_FRAMES + 1`` frames, are numbered but left out)."""
    ds = as_dataset(data)
    protocol = get_protocol(protocol)
    if protocol.by_scene and ds.split_mode != "scene":
        raise DataError(ds.name, f"scenario protocol {protocol.name!r} needs a dataset split by scene, and this one "
                        "is split by time (use protocol 'hbs' or 'all')")
    cars: list[ScenarioCar] = []
    sid = 0
    for index, rec in enumerate(ds.scenes):
        cols = np.nonzero(rec.is_class(AgentClass.VEHICLE))[0]
        cols = cols[np.argsort(rec.agent_ids[cols], kind="stable")]
        if protocol.drop_last:
            cols = cols[: max(len(cols) - protocol.drop_last, 0)]
        first, last = rec.first_frame(), rec.last_frame()
        scene_split = ds.split_of(rec.scene_id) if protocol.by_scene else None
        for col in cols:
            number, sid = sid, sid + 1
            if number in protocol.excluded or last[col] - first[col] + 1 < HISTORY_FRAMES + 1:
                continue
            cars.append(ScenarioCar(
                scenario_id=number, scene_index=index, scene_id=rec.scene_id, column=int(col),
                agent_id=int(rec.agent_ids[col]), split=protocol.split_of(number, scene_split),
                first_frame=int(first[col]), last_frame=int(last[col]),
            ))
    return cars


def reach_end(car: ScenarioCar, dt: float, *, timeout_margin: float = TIMEOUT_MARGIN,
              horizon: int = FORECAST_HORIZON) -> int:
    """The last recording frame an episode of ``car`` can read: its last frame + the timeout margin's
    steps (the longest episode) + the forecast horizon (the last decision's forecasts)."""
    return car.last_frame + timeout_steps(dt, timeout_margin) + horizon


def reachable_frames(data: "Dataset | Recording", protocol: "ScenarioProtocol | str" = "hbs",
                     split: str | None = "test", *, timeout_margin: float = TIMEOUT_MARGIN,
                     horizon: int = FORECAST_HORIZON) -> list[np.ndarray]:
    """Per scene, ``(T,)`` bool: the frames some scenario of ``split`` can read.

    A scenario reads its car's frames ``first_frame .. reach_end`` (the history, the longest
    episode, the forecast horizon of its last decision), clipped to the scene. ``split=None``: every
    scenario of the protocol.
    """
    ds = as_dataset(data)
    masks = [np.zeros(rec.num_frames, dtype=bool) for rec in ds.scenes]
    for car in scenario_cars(ds, protocol):
        if split is None or car.split == split:
            masks[car.scene_index][car.first_frame : reach_end(car, ds.dt, timeout_margin=timeout_margin,
                                                               horizon=horizon) + 1] = True
    return masks


def windows_touching(masks: list[np.ndarray], start: np.ndarray, seq_len: int,
                     scene_index: np.ndarray | None = None) -> np.ndarray:
    """``(W,)`` bool: windows (``start (W,)`` frames, ``seq_len`` frames long, in scene ``scene_index (W,)``,
    default scene 0) that contain a frame of ``masks`` (from :func:`reachable_frames`)."""
    start = np.asarray(start, dtype=np.int64)
    scene = np.zeros(len(start), dtype=np.int64) if scene_index is None else np.asarray(scene_index, dtype=np.int64)
    out = np.zeros(len(start), dtype=bool)
    for k, mask in enumerate(masks):
        rows = np.nonzero(scene == k)[0]
        if len(rows) == 0 or not mask.any():
            continue
        count = np.concatenate([[0], np.cumsum(mask)])  # frames of the mask before each frame
        lo = np.clip(start[rows], 0, len(mask))
        hi = np.clip(start[rows] + seq_len, 0, len(mask))
        out[rows] = count[hi] - count[lo] > 0
    return out
