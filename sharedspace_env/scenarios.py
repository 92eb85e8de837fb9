"""Driving scenarios extracted from a recording: one per recorded car, the ego replaces that car.

Protocol (the published HBS driving benchmark, Golchoubian et al., IEEE T-IV 2024):

- cars are ordered by agent id and numbered 0, 1, ...; the last ``drop_last`` (20) are dropped;
- ids in ``excluded`` are skipped; the remaining ids keep their numbers (they are not renumbered);
- splits by id: validation 0-48, train 49-247, test 248-310 (48 / 195 / 58 scenarios on HBS);
- the ego starts at the car's 6th recorded frame (index 5; frames 0-5 are its history) with the
  recorded position, heading and speed; its goal is the car's last recorded position;
- an episode lasts at most ``(L - 6) + timeout_margin`` steps for a car recorded over L frames
  (the recorded drive's L - 6 steps plus 15 s = 30 steps).

Any recording loaded by the data layer yields scenarios the same way; with ``protocol="all"``
every vehicle with at least ``HISTORY_FRAMES + 1`` frames is a scenario and the only split is
"all".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from predictor.data import AgentClass, Recording

#: frames of the car's recording used as history before the ego takes over (indices 0-5)
HISTORY_FRAMES = 6


@dataclass(frozen=True)
class ScenarioProtocol:
    """How cars become numbered scenarios and how the numbers are split."""

    name: str
    drop_last: int = 0
    excluded: frozenset[int] = frozenset()
    splits: Mapping[str, tuple[int, int]] = field(default_factory=dict)  # name -> [lo, hi] inclusive

    def split_of(self, scenario_id: int) -> str | None:
        for name, (lo, hi) in self.splits.items():
            if lo <= scenario_id <= hi:
                return name
        return None


HBS_PROTOCOL = ScenarioProtocol(
    name="hbs",
    drop_last=20,
    excluded=frozenset({23, 145, 193, 194, 220, 250, 251, 272, 273, 309}),
    splits={"validation": (0, 48), "train": (49, 247), "test": (248, 310)},
)
ALL_PROTOCOL = ScenarioProtocol(name="all", splits={"all": (0, 10**9)})
#: registry of scenario protocols, by the name used in the env config ("scenario_protocol")
PROTOCOLS: dict[str, ScenarioProtocol] = {"hbs": HBS_PROTOCOL, "all": ALL_PROTOCOL}


def distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Metres from each of ``points (P, 2)`` to the polyline through ``path (L, 2)`` (L >= 1)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    path = np.asarray(path, dtype=float)
    if len(path) == 1:
        return np.hypot(*(points - path[0]).T)
    a, b = path[:-1], path[1:]  # (L-1, 2) segments
    ab = b - a
    length2 = np.maximum((ab**2).sum(-1), 1e-12)
    t = np.clip(((points[:, None, :] - a) * ab).sum(-1) / length2, 0.0, 1.0)  # (P, L-1)
    nearest = a + t[..., None] * ab
    return np.hypot(*(points[:, None, :] - nearest).transpose(2, 0, 1)).min(axis=1)


@dataclass(frozen=True, eq=False)
class Scenario:
    """One drive: the ego replaces recorded vehicle ``agent_id`` (column ``column``).

    Attributes:
        track: (L, 2) metres, the car's recorded positions over its frames (gaps interpolated).
        first_frame / last_frame: recording frame indices of the car's first / last frame.
        start_frame: ``first_frame + HISTORY_FRAMES - 1``, where the ego takes over.
        goal: (2,) metres, the car's last recorded position.
        max_steps: decision steps before truncation.
    """

    scenario_id: int
    agent_id: int
    column: int
    split: str | None
    first_frame: int
    last_frame: int
    track: np.ndarray
    max_steps: int

    @property
    def start_frame(self) -> int:
        return self.first_frame + HISTORY_FRAMES - 1

    @property
    def goal(self) -> np.ndarray:
        return self.track[-1]

    @property
    def recorded_steps(self) -> int:
        """Decision steps of the recorded drive from the start frame to the last frame."""
        return self.last_frame - self.start_frame

    def start_state(self, dt: float, start: int | None = None) -> tuple[np.ndarray, float, float]:
        """(position (2,) m, heading rad, speed m/s) at track index ``start`` (default 5), from the backward difference."""
        k = HISTORY_FRAMES - 1 if start is None else start
        d = self.track[k] - self.track[k - 1]
        return self.track[k].copy(), float(np.arctan2(d[1], d[0])), float(np.hypot(d[0], d[1]) / dt)

    def check_start(self, start: int) -> int:
        """Validate a take-over index into the track: 5 <= start <= L - 2 (history and one step needed)."""
        lo, hi = HISTORY_FRAMES - 1, len(self.track) - 2
        if not (isinstance(start, (int, np.integer)) and lo <= start <= hi):
            raise ValueError(
                f"start_frame {start!r} is outside {lo}..{hi} for scenario {self.scenario_id} "
                f"(car {self.agent_id} recorded over {len(self.track)} frames)"
            )
        return int(start)

    def steps_from(self, start: int) -> int:
        """Decision steps before truncation when the ego takes over at track index ``start``."""
        return self.max_steps - (start - (HISTORY_FRAMES - 1))


class ScenarioSet:
    """The scenarios of one recording under one protocol, addressable by scenario id."""

    def __init__(self, recording: Recording, protocol: ScenarioProtocol | str = "hbs", *, timeout_margin_steps: int = 30):
        if isinstance(protocol, str):
            if protocol not in PROTOCOLS:
                raise ValueError(f"unknown scenario protocol {protocol!r}; expected one of {sorted(PROTOCOLS)}")
            protocol = PROTOCOLS[protocol]
        self.recording = recording
        self.protocol = protocol
        cols = np.nonzero(recording.is_class(AgentClass.VEHICLE))[0]
        cols = cols[np.argsort(recording.agent_ids[cols], kind="stable")]
        if protocol.drop_last:
            cols = cols[: max(len(cols) - protocol.drop_last, 0)]
        first, last = recording.first_frame(), recording.last_frame()
        self._by_id: dict[int, Scenario] = {}
        for sid, col in enumerate(cols):
            if sid in protocol.excluded:
                continue
            f0, f1 = int(first[col]), int(last[col])
            length = f1 - f0 + 1
            if length < HISTORY_FRAMES + 1:
                continue
            self._by_id[sid] = Scenario(
                scenario_id=sid,
                agent_id=int(recording.agent_ids[col]),
                column=int(col),
                split=protocol.split_of(sid),
                first_frame=f0,
                last_frame=f1,
                track=_filled_track(recording, col, f0, f1),
                max_steps=(length - HISTORY_FRAMES) + timeout_margin_steps,
            )
        if not self._by_id:
            raise ValueError(
                f"{recording.source}: no vehicle with at least {HISTORY_FRAMES + 1} frames, so no driving scenario"
            )
        self._ids = np.array(sorted(self._by_id), dtype=np.int64)
        self._split_cache: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._by_id)

    @property
    def ids(self) -> np.ndarray:
        return self._ids.copy()

    def split_ids(self, split: str) -> np.ndarray:
        """Scenario ids of a split ("train", "validation", "test"; "all" = every scenario)."""
        if split == "all":
            return self.ids
        if split not in self.protocol.splits:
            raise ValueError(f"unknown split {split!r}; expected one of {sorted(self.protocol.splits) + ['all']}")
        if split not in self._split_cache:
            self._split_cache[split] = np.array([s for s in self._ids if self._by_id[int(s)].split == split], dtype=np.int64)
        return self._split_cache[split].copy()

    def __getitem__(self, scenario_id: int) -> Scenario:
        try:
            return self._by_id[int(scenario_id)]
        except (KeyError, ValueError, TypeError):
            excl = sorted(self.protocol.excluded)
            raise KeyError(
                f"scenario id {scenario_id!r} does not exist: valid ids are {int(self._ids[0])}..{int(self._ids[-1])}"
                + (f" except the excluded {excl}" if excl else "")
                + f" ({len(self)} scenarios, protocol {self.protocol.name!r})"
            ) from None


def _filled_track(recording: Recording, col: int, f0: int, f1: int) -> np.ndarray:
    """(L, 2) positions of one agent over [f0, f1], linear interpolation across missing frames."""
    pos = recording.positions[f0 : f1 + 1, col].copy()
    pres = recording.present[f0 : f1 + 1, col]
    if not pres.all():
        t = np.arange(len(pos))
        for d in range(2):
            pos[:, d] = np.interp(t, t[pres], pos[pres, d])
    return pos
