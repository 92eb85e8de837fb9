"""The data model: a :class:`Recording` holds one scene of agents on a uniform clock."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Iterable, Sequence

import numpy as np


class AgentClass(enum.IntEnum):
    """Kinds of road users. Stored as small integers in :attr:`Recording.agent_class`."""

    PEDESTRIAN = 0
    VEHICLE = 1
    CYCLIST = 2

    @classmethod
    def parse(cls, value: "AgentClass | str | int") -> "AgentClass":
        """Accept an ``AgentClass``, its name (any case) or its integer code."""
        if isinstance(value, AgentClass):
            return value
        if isinstance(value, str):
            try:
                return cls[value.strip().upper()]
            except KeyError:
                valid = ", ".join(c.name.lower() for c in cls)
                raise ValueError(f"unknown agent class {value!r}; expected one of: {valid}") from None
        return cls(int(value))


def is_vehicle(agent_class):
    """Vehicle test of the interaction model: cars and cyclists (both feed the vehicle grid, VPCG).

    ``agent_class`` is an integer array or tensor of :class:`AgentClass` codes, any shape; returns a
    bool array or tensor of the same shape."""
    return (agent_class == AgentClass.VEHICLE) | (agent_class == AgentClass.CYCLIST)


@dataclass(frozen=True, eq=False)
class Recording:
    """One scene of agents sampled on a uniform clock.

    Absent agents have ``present == False``; their positions and velocities are 0 (not NaN), so
    arithmetic on whole arrays never propagates NaN. Always combine values with the mask.

    Attributes:
        times: (T,) seconds, uniform spacing ``dt``.
        frame_ids: (T,) integer frame numbers of the source.
        agent_ids: (N,) integer agent ids of the source, sorted ascending.
        agent_class: (N,) int8 codes of :class:`AgentClass`.
        labels: (N,) source labels (e.g. ``"ped"``), kept for reference.
        positions: (T, N, 2) metres, 0 where absent.
        velocities: (T, N, 2) m/s, causal backward differences ``(p[t] - p[t-1]) / dt`` where the agent
            is present at ``t`` and ``t-1`` (see :func:`backward_velocities`); 0 where unknown (the
            first frame of each presence run, see :attr:`velocity_known`) and where absent.
        present: (T, N) bool presence mask.
        source: where the data came from (file path or generator name).
        scene_id: the scene identifier in the source.
    """

    times: np.ndarray
    frame_ids: np.ndarray
    agent_ids: np.ndarray
    agent_class: np.ndarray
    labels: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    present: np.ndarray
    source: str = "<memory>"
    scene_id: str = "0"
    _dt: float = field(default=float("nan"), repr=False)
    _velocity_known: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        T, N = self.present.shape
        shapes = {
            "times": (self.times.shape, (T,)),
            "frame_ids": (self.frame_ids.shape, (T,)),
            "agent_ids": (self.agent_ids.shape, (N,)),
            "agent_class": (self.agent_class.shape, (N,)),
            "labels": (self.labels.shape, (N,)),
            "positions": (self.positions.shape, (T, N, 2)),
            "velocities": (self.velocities.shape, (T, N, 2)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"Recording.{name} has shape {got}, expected {want}")
        if np.isnan(self._dt):
            dt = float(self.times[1] - self.times[0]) if T > 1 else 1.0
            object.__setattr__(self, "_dt", dt)
        if self._velocity_known is not None and self._velocity_known.shape != (T, N):
            raise ValueError(f"Recording._velocity_known has shape {self._velocity_known.shape}, expected {(T, N)}")

    # ------------------------------------------------------------------ basic facts
    @property
    def dt(self) -> float:
        """Seconds between frames."""
        return self._dt

    @property
    def num_frames(self) -> int:
        return int(self.present.shape[0])

    @property
    def num_agents(self) -> int:
        return int(self.present.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return float(self.times[-1] - self.times[0]) if self.num_frames else 0.0

    def __len__(self) -> int:
        return self.num_frames

    def __repr__(self) -> str:
        counts = ", ".join(f"{c.name.lower()}={int((self.agent_class == c).sum())}" for c in AgentClass)
        return (
            f"Recording(source={self.source!r}, scene={self.scene_id!r}, frames={self.num_frames}, "
            f"dt={self.dt:g}s, agents={self.num_agents} [{counts}])"
        )

    def is_class(self, *classes: AgentClass | str | int) -> np.ndarray:
        """(N,) bool: agents whose class is one of ``classes``."""
        codes = [int(AgentClass.parse(c)) for c in classes]
        return np.isin(self.agent_class, codes)

    def first_frame(self) -> np.ndarray:
        """(N,) index of each agent's first present frame (-1 if never present)."""
        anyp = self.present.any(0)
        return np.where(anyp, self.present.argmax(0), -1)

    def last_frame(self) -> np.ndarray:
        """(N,) index of each agent's last present frame (-1 if never present)."""
        anyp = self.present.any(0)
        return np.where(anyp, self.num_frames - 1 - self.present[::-1].argmax(0), -1)

    def agent_column(self, agent_id: int) -> int:
        """Column index of a source agent id (raises ``KeyError`` naming the id)."""
        col = int(np.searchsorted(self.agent_ids, agent_id))
        if col >= self.num_agents or self.agent_ids[col] != agent_id:
            raise KeyError(f"agent id {agent_id} is not in {self.source}")
        return col

    @property
    def velocity_known(self) -> np.ndarray:
        """(T, N) bool: the velocity at ``t`` is a backward difference (the agent is present at ``t``
        and ``t-1``). False at the first frame of each presence run, where the velocity is unknown
        and 0. A slice (:meth:`slice_frames`) keeps the values of the recording it was cut from, so
        its first frame's velocities may be known from the frame before the slice."""
        # derived unless cut from a longer recording, so dataclasses.replace(present=...) stays right
        return velocity_known(self.present) if self._velocity_known is None else self._velocity_known

    def heading(self) -> np.ndarray:
        """(T, N) radians, direction of the velocity (0 where absent or still)."""
        return np.arctan2(self.velocities[..., 1], self.velocities[..., 0])

    def speed(self) -> np.ndarray:
        """(T, N) m/s."""
        return np.linalg.norm(self.velocities, axis=-1)

    # ------------------------------------------------------------------ slicing
    def slice_frames(self, start: int, stop: int | None = None) -> "Recording":
        """Frames ``[start, stop)`` (indices, not frame ids); agents never present in them are dropped."""
        sl = slice(start, stop)
        present = self.present[sl]
        keep = present.any(0)
        return self._take(sl, keep)

    def select_agents(self, mask_or_index: np.ndarray | Sequence[int]) -> "Recording":
        """Keep a subset of agents, given a (N,) bool mask or column indices (kept sorted by id)."""
        idx = np.asarray(mask_or_index)
        if idx.dtype == bool:
            if idx.shape != (self.num_agents,):
                raise ValueError(f"agent mask has shape {idx.shape}, expected ({self.num_agents},)")
        else:
            idx = np.sort(idx.astype(np.int64))
        return self._take(slice(None), idx)

    def of_class(self, *classes: AgentClass | str | int) -> "Recording":
        """Only the agents of the given classes."""
        return self.select_agents(self.is_class(*classes))

    def _take(self, frames: slice, agents: np.ndarray) -> "Recording":
        return replace(
            self,
            times=self.times[frames],
            frame_ids=self.frame_ids[frames],
            agent_ids=self.agent_ids[agents],
            agent_class=self.agent_class[agents],
            labels=self.labels[agents],
            positions=self.positions[frames][:, agents],
            velocities=self.velocities[frames][:, agents],
            present=self.present[frames][:, agents],
            _dt=self.dt,
            _velocity_known=(
                None if frames.start in (None, 0) and self._velocity_known is None
                else self.velocity_known[frames][:, agents]
            ),
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls,
        positions: np.ndarray,
        present: np.ndarray | None = None,
        agent_class: Iterable[AgentClass | str | int] | None = None,
        *,
        dt: float = 0.5,
        t0: float = 0.0,
        agent_ids: np.ndarray | None = None,
        velocities: np.ndarray | None = None,
        labels: Sequence[str] | None = None,
        source: str = "<memory>",
        scene_id: str = "0",
    ) -> "Recording":
        """Build a recording from dense arrays.

        Args:
            positions: (T, N, 2) metres; values where ``present`` is False are ignored.
            present: (T, N) bool; default: present wherever ``positions`` is finite.
            agent_class: N classes; default all pedestrians.
            dt: seconds between frames (> 0).
            velocities: (T, N, 2) m/s; default backward differences (see :func:`backward_velocities`).
        """
        positions = np.asarray(positions, dtype=np.float64)
        if positions.ndim != 3 or positions.shape[-1] != 2:
            raise ValueError(f"positions must have shape (T, N, 2), got {positions.shape}")
        T, N, _ = positions.shape
        if present is None:
            present = np.isfinite(positions).all(-1)
        present = np.asarray(present, dtype=bool)
        if present.shape != (T, N):
            raise ValueError(f"present must have shape {(T, N)}, got {present.shape}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0 seconds, got {dt}")
        positions = np.where(present[..., None], positions, 0.0)
        if not np.isfinite(positions).all():
            raise ValueError("positions must be finite where present")
        classes = [AgentClass.PEDESTRIAN] * N if agent_class is None else [AgentClass.parse(c) for c in agent_class]
        if len(classes) != N:
            raise ValueError(f"agent_class has {len(classes)} entries, expected {N}")
        if velocities is None:
            velocities = backward_velocities(positions, present, dt)
        else:
            velocities = np.where(present[..., None], np.asarray(velocities, dtype=np.float64), 0.0)
        ids = np.arange(N) if agent_ids is None else np.asarray(agent_ids, dtype=np.int64)
        order = np.argsort(ids, kind="stable")
        labs = np.array([c.name.lower() for c in classes] if labels is None else list(labels), dtype=object)
        return cls(
            times=t0 + dt * np.arange(T),
            frame_ids=np.arange(T, dtype=np.int64),
            agent_ids=ids[order],
            agent_class=np.array([int(c) for c in classes], dtype=np.int8)[order],
            labels=labs[order],
            positions=positions[:, order],
            velocities=velocities[:, order],
            present=present[:, order],
            source=source,
            scene_id=scene_id,
            _dt=float(dt),
        )


def velocity_known(present: np.ndarray) -> np.ndarray:
    """Where a causal backward-difference velocity exists: present at ``t`` and at ``t-1``.

    Args:
        present: (..., T, N) bool.

    Returns:
        (..., T, N) bool; always False at ``t = 0``.
    """
    present = np.asarray(present, dtype=bool)
    known = np.zeros_like(present)
    known[..., 1:, :] = present[..., 1:, :] & present[..., :-1, :]
    return known


def backward_velocities(positions: np.ndarray, present: np.ndarray, dt: float) -> np.ndarray:
    """Causal backward-difference velocities: a velocity never reads a frame after its own.

    ``v[t] = (p[t] - p[t-1]) / dt`` where the agent is present at ``t`` and ``t-1``
    (:func:`velocity_known`); elsewhere 0: at the first frame of each presence run (including
    ``t = 0`` and a run of a single frame) the velocity is unknown, and absent agents have none.

    Args:
        positions: (..., T, N, 2) metres (any leading batch axes).
        present: (..., T, N) bool.
        dt: seconds between frames.

    Returns:
        (..., T, N, 2) m/s in the dtype of ``positions``.
    """
    positions = np.asarray(positions)
    vel = np.zeros_like(positions)
    if positions.shape[-3] < 2:
        return vel
    known = velocity_known(present)[..., 1:, :, None]
    vel[..., 1:, :, :] = np.where(known, (positions[..., 1:, :, :] - positions[..., :-1, :, :]) / dt, 0.0)
    return vel
