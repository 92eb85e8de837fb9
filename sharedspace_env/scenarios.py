"""Driving scenarios extracted from a dataset: one per recorded car, the ego replaces that car.

The protocol (which cars are scenarios, their numbers and splits, how far an episode reaches) is
defined once in :mod:`predictor.data.driving` and shared with the predictor's env-holdout training:

- ``"hbs"`` (the published HBS driving benchmark, Golchoubian et al., IEEE T-IV 2024): cars
  ordered by agent id and numbered 0, 1, ...; the last 20 dropped; 10 ids excluded (they keep
  their numbers); validation 0-48, train 49-247, test 248-310 (48 / 195 / 58 scenarios on HBS);
- ``"all"``: every car with at least ``HISTORY_FRAMES + 1`` frames, in one split ``"all"``;
- ``"scene"``: like ``"all"``, each scenario in its scene's split (DUT's published clip split).

The ego starts at the car's 6th recorded frame (index 5; frames 0-5 are its history) with the
recorded position, heading and speed; its goal is the car's last recorded position; an episode
lasts at most ``(L - 6) + timeout_margin`` steps for a car recorded over L frames (the recorded
drive's L - 6 steps plus 15 s = 30 steps). Over several scenes the scenarios are numbered scene by
scene (ids unique across scenes); each knows its scene.

Degenerate scenarios, whose ego starts inside the goal radius or overlapping a pedestrian (under the
env's ego outline), are left out of the extracted protocols and counted in
:attr:`ScenarioSet.excluded` with their reason; the published ``"hbs"`` list keeps them
(:attr:`ScenarioSet.degenerate_kept` says which).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from predictor.data import AgentClass, DataError, Dataset, Recording, as_dataset
from predictor.data.driving import (
    ALL_PROTOCOL,
    HBS_PROTOCOL,
    HISTORY_FRAMES,
    PROTOCOLS,
    SCENE_PROTOCOL,
    ScenarioProtocol,
    get_protocol,
    scenario_cars,
)

__all__ = ["ALL_PROTOCOL", "HBS_PROTOCOL", "HISTORY_FRAMES", "PROTOCOLS", "SCENE_PROTOCOL", "Excluded", "Scenario",
           "ScenarioProtocol", "ScenarioSet", "StartCheck", "distance_to_polyline"]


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
    """One drive: the ego replaces recorded vehicle ``agent_id`` (column ``column`` of scene ``scene_id``).

    Attributes:
        track: (L, 2) metres, the car's recorded positions over its frames (gaps interpolated).
        first_frame / last_frame: frame indices in its scene's recording of the car's first / last frame.
        start_frame: ``first_frame + HISTORY_FRAMES - 1``, where the ego takes over.
        goal: (2,) metres, the car's last recorded position.
        max_steps: decision steps before truncation.
        scene_index / scene_id: the scene (index into the dataset's scenes, and its id).
    """

    scenario_id: int
    agent_id: int
    column: int
    split: str | None
    first_frame: int
    last_frame: int
    track: np.ndarray
    max_steps: int
    scene_index: int = 0
    scene_id: str = "0"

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
        """(position (2,) m, heading rad, speed m/s) at track index ``start`` (default 5), from the backward
        difference."""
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


@dataclass(frozen=True)
class Excluded:
    """A scenario left out of a :class:`ScenarioSet` (``reason`` in words), or kept with a degenerate start."""

    scenario_id: int
    scene_id: str
    agent_id: int
    split: str | None
    reason: str


#: (scenario, its scene's recording) -> why its start is degenerate, or None
StartCheck = Callable[[Scenario, Recording], "str | None"]


def start_check(goal_radius: float = 2.0,
                clearance: Callable[[np.ndarray, np.ndarray, float], np.ndarray] | None = None,
                pedestrian_radius: float = 0.3) -> StartCheck:
    """The degenerate-start rule: the ego starts within ``goal_radius`` m of the goal, or overlaps a
    pedestrian present at the start frame. ``clearance(points (M, 2), ego position (2,), heading)``
    gives the ego outline's signed distance to points (default: a 1 m circle); a pedestrian overlaps
    when it is below ``pedestrian_radius``."""

    def check(scenario: Scenario, recording: Recording) -> str | None:
        pos, heading, _ = scenario.start_state(recording.dt)
        goal_distance = float(np.hypot(*(scenario.goal - pos)))
        if goal_distance <= goal_radius:
            return f"starts {goal_distance:.2f} m from its goal (inside the {goal_radius:g} m goal radius)"
        frame = scenario.start_frame
        peds = recording.present[frame] & (recording.agent_class == int(AgentClass.PEDESTRIAN))
        if peds.any():
            points = recording.positions[frame, peds]
            d = clearance(points, pos, heading) if clearance else np.hypot(*(points - pos).T) - 1.0
            gap = float(d.min()) - pedestrian_radius
            if gap < 0:
                return f"starts overlapping a pedestrian ({-gap:.2f} m)"
        return None

    return check


class ScenarioSet:
    """The scenarios of a dataset (one or many scenes) under one protocol, addressable by scenario id.

    Args:
        data: a :class:`~predictor.data.Dataset` or one :class:`~predictor.data.Recording`.
        protocol: a :class:`ScenarioProtocol` or its name in :data:`PROTOCOLS`.
        timeout_margin_steps: decision steps after the recorded drive before truncation.
        check_start: the degenerate-start rule (:func:`start_check`); ``None``: no start is checked.

    Attributes:
        dataset: the dataset; ``recording`` its first scene (the only one of a single recording).
        excluded: scenarios left out, with their reason (cars too short; degenerate starts except
            under a published protocol).
        degenerate_kept: the published protocol's scenarios whose start is degenerate (kept).
    """

    def __init__(self, data: "Dataset | Recording", protocol: ScenarioProtocol | str = "hbs", *,
                 timeout_margin_steps: int = 30, check_start: StartCheck | None = None):
        self.dataset = as_dataset(data)
        self.protocol = get_protocol(protocol)
        self.recording = self.dataset.scenes[0]
        self._by_id: dict[int, Scenario] = {}
        self.excluded: list[Excluded] = []
        self.degenerate_kept: list[Excluded] = []
        cars = scenario_cars(self.dataset, self.protocol)
        kept = {(c.scene_index, c.column) for c in cars}
        self._count_short(kept)
        for car in cars:
            rec = self.dataset.scenes[car.scene_index]
            sc = Scenario(
                scenario_id=car.scenario_id,
                agent_id=car.agent_id,
                column=car.column,
                split=car.split,
                first_frame=car.first_frame,
                last_frame=car.last_frame,
                track=_filled_track(rec, car.column, car.first_frame, car.last_frame),
                max_steps=(car.length - HISTORY_FRAMES) + timeout_margin_steps,
                scene_index=car.scene_index,
                scene_id=car.scene_id,
            )
            reason = check_start(sc, rec) if check_start is not None else None
            if reason is not None:
                note = Excluded(sc.scenario_id, sc.scene_id, sc.agent_id, sc.split, reason)
                if self.protocol.published:
                    self.degenerate_kept.append(note)
                else:
                    self.excluded.append(note)
                    continue
            self._by_id[sc.scenario_id] = sc
        if not self._by_id:
            raise DataError(
                self.dataset.name, f"no driving scenario under protocol {self.protocol.name!r} (a scenario needs a "
                f"vehicle with at least {HISTORY_FRAMES + 1} frames and a start that is not degenerate; "
                f"{len(self.excluded)} left out)"
            )
        self._ids = np.array(sorted(self._by_id), dtype=np.int64)
        self._split_cache: dict[str, np.ndarray] = {}

    def _count_short(self, kept: set) -> None:
        """Cars the protocol would number but that are too short for a history and one step."""
        if self.protocol.excluded or self.protocol.drop_last:
            return  # the published protocol's own exclusions are its definition, not a defect
        sid = 0
        for index, rec in enumerate(self.dataset.scenes):
            cols = np.nonzero(rec.is_class(AgentClass.VEHICLE))[0]
            cols = cols[np.argsort(rec.agent_ids[cols], kind="stable")]
            for col in cols:
                if (index, int(col)) not in kept:
                    frames = int(rec.last_frame()[col] - rec.first_frame()[col] + 1)
                    split = self.protocol.split_of(sid, self.dataset.split_of(rec.scene_id)
                                                   if self.protocol.by_scene else None)
                    self.excluded.append(Excluded(sid, rec.scene_id, int(rec.agent_ids[col]), split,
                                                  f"recorded over {frames} frames (needs {HISTORY_FRAMES + 1})"))
                sid += 1

    def __len__(self) -> int:
        return len(self._by_id)

    @property
    def ids(self) -> np.ndarray:
        return self._ids.copy()

    @property
    def split_names(self) -> tuple[str, ...]:
        return self.protocol.split_names

    def split_ids(self, split: str) -> np.ndarray:
        """Scenario ids of a split ("train", "validation", "test"; "all" = every scenario)."""
        if split == "all":
            return self.ids
        if split not in self.split_names:
            raise ValueError(f"unknown split {split!r}; expected one of {sorted(self.split_names) + ['all']}")
        if split not in self._split_cache:
            ids = [s for s in self._ids if self._by_id[int(s)].split == split]
            self._split_cache[split] = np.array(ids, dtype=np.int64)
        return self._split_cache[split].copy()

    def excluded_counts(self) -> dict[str, int]:
        """Left-out scenarios by kind of reason (``"degenerate: inside the goal radius"``, ...)."""
        counts: dict[str, int] = {}
        for e in self.excluded:
            kind = ("inside the goal radius" if "goal radius" in e.reason else
                    "overlapping a pedestrian" if "pedestrian" in e.reason else "too short")
            counts[kind] = counts.get(kind, 0) + 1
        return counts

    def summary(self) -> str:
        """Scenarios per split, and every left-out (or degenerate kept) scenario with its reason."""
        lines = [f"{self.dataset.name}: {len(self)} scenarios under protocol {self.protocol.name!r} "
                 f"({len(self.dataset)} scene{'s' if len(self.dataset) != 1 else ''})"]
        for split in self.split_names:
            ids = self.split_ids(split)
            lines.append(f"{split}: {len(ids)} scenarios: {ids.tolist()}")
        if self.excluded:
            counts = ", ".join(f"{n} {k}" for k, n in self.excluded_counts().items())
            lines.append(f"left out: {len(self.excluded)} ({counts})")
            lines += [f"  {e.scenario_id} (scene {e.scene_id}, car {e.agent_id}, {e.split}): {e.reason}"
                      for e in self.excluded]
        for e in self.degenerate_kept:
            lines.append(f"kept (published list): {e.scenario_id} (scene {e.scene_id}, car {e.agent_id}, {e.split}) "
                         f"{e.reason}")
        return "\n".join(lines)

    def __getitem__(self, scenario_id: int) -> Scenario:
        try:
            return self._by_id[int(scenario_id)]
        except (KeyError, ValueError, TypeError):
            excl = sorted(self.protocol.excluded | {e.scenario_id for e in self.excluded})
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
