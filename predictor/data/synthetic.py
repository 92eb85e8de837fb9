"""Small synthetic recordings with known geometry, for tests and examples.

Every generator is deterministic given its ``seed`` and returns a :class:`Recording` at
``dt = 0.5`` s unless told otherwise. Positions in metres, inside a 40 m x 40 m plaza.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .recording import AgentClass, Recording


@dataclass
class _Track:
    start: np.ndarray  # (2,) metres
    velocity: np.ndarray  # (2,) m/s
    first: int  # first frame present
    last: int  # last frame present (inclusive)
    cls: AgentClass = AgentClass.PEDESTRIAN
    noise: float = 0.0


@dataclass
class SceneBuilder:
    """Accumulates straight-line agents, then renders them into a :class:`Recording`."""

    num_frames: int
    dt: float = 0.5
    seed: int = 0
    tracks: list[_Track] = field(default_factory=list)

    def add(
        self,
        start: tuple[float, float],
        velocity: tuple[float, float],
        *,
        first: int = 0,
        last: int | None = None,
        cls: AgentClass | str = AgentClass.PEDESTRIAN,
        noise: float = 0.0,
    ) -> "SceneBuilder":
        """An agent at ``start`` (metres, at frame ``first``) moving with constant ``velocity`` (m/s)."""
        last = self.num_frames - 1 if last is None else last
        if not 0 <= first <= last < self.num_frames:
            raise ValueError(f"need 0 <= first <= last < {self.num_frames}, got first={first}, last={last}")
        self.tracks.append(_Track(np.asarray(start, float), np.asarray(velocity, float), first, last,
                                  AgentClass.parse(cls), noise))
        return self

    def build(self, source: str = "synthetic") -> Recording:
        T, N = self.num_frames, len(self.tracks)
        rng = np.random.default_rng(self.seed)
        t = np.arange(T)[:, None]
        first = np.array([tr.first for tr in self.tracks])[None, :]
        last = np.array([tr.last for tr in self.tracks])[None, :]
        p0 = np.stack([tr.start for tr in self.tracks])[None]
        v = np.stack([tr.velocity for tr in self.tracks])[None]
        noise = np.array([tr.noise for tr in self.tracks])[None, :, None]
        pos = p0 + v * ((t - first) * self.dt)[..., None] + noise * rng.standard_normal((T, N, 2))
        present = (t >= first) & (t <= last)
        return Recording.from_arrays(
            pos, present, [tr.cls for tr in self.tracks], dt=self.dt, agent_ids=np.arange(1, N + 1), source=source
        )


def straight_walkers(n: int = 4, num_frames: int = 30, *, speed: float = 1.2, seed: int = 0) -> Recording:
    """``n`` pedestrians walking in parallel along +x, 2 m apart, at ``speed`` m/s."""
    b = SceneBuilder(num_frames, seed=seed)
    for i in range(n):
        b.add((0.0, 2.0 * i), (speed, 0.0))
    return b.build("synthetic:straight_walkers")


def crossing_pair(num_frames: int = 30, *, speed: float = 1.0, seed: int = 0) -> Recording:
    """Two pedestrians on perpendicular paths that meet at (10, 10) at t = 10 / speed seconds."""
    b = SceneBuilder(num_frames, seed=seed)
    b.add((0.0, 10.0), (speed, 0.0))
    b.add((10.0, 0.0), (0.0, speed))
    return b.build("synthetic:crossing_pair")


def head_on_pair(num_frames: int = 30, *, speed: float = 1.0, gap: float = 20.0, seed: int = 0) -> Recording:
    """Two pedestrians walking towards each other along y = 0, ``gap`` metres apart at t = 0."""
    b = SceneBuilder(num_frames, seed=seed)
    b.add((0.0, 0.0), (speed, 0.0))
    b.add((gap, 0.0), (-speed, 0.0))
    return b.build("synthetic:head_on_pair")


def car_passing_group(num_frames: int = 40, *, car_speed: float = 4.0, seed: int = 0) -> Recording:
    """A group of 3 pedestrians crossing the plaza along +y while a car drives by along +x."""
    b = SceneBuilder(num_frames, seed=seed)
    for dx in (0.0, 0.8, 1.6):
        b.add((18.0 + dx, 0.0), (0.0, 1.1))
    b.add((0.0, 8.0), (car_speed, 0.0), cls=AgentClass.VEHICLE)
    return b.build("synthetic:car_passing_group")


def entering_and_leaving(num_frames: int = 40, seed: int = 0) -> Recording:
    """Agents with partial presence: one enters at frame 10, one leaves at frame 25, one does both."""
    b = SceneBuilder(num_frames, seed=seed)
    b.add((0.0, 0.0), (1.0, 0.0))
    b.add((0.0, 5.0), (1.0, 0.2), first=10)
    b.add((30.0, 10.0), (-1.0, 0.0), last=25)
    b.add((5.0, 30.0), (0.5, -1.0), first=8, last=30)
    b.add((40.0, 20.0), (-3.0, 0.0), first=5, last=20, cls=AgentClass.CYCLIST)
    return b.build("synthetic:entering_and_leaving")


def random_plaza(
    num_frames: int = 60,
    *,
    pedestrians: int = 12,
    vehicles: int = 2,
    cyclists: int = 1,
    size: float = 40.0,
    noise: float = 0.02,
    seed: int = 0,
) -> Recording:
    """A busy plaza: agents entering and leaving at random times on random straight paths."""
    rng = np.random.default_rng(seed)
    b = SceneBuilder(num_frames, seed=seed)
    specs = [(AgentClass.PEDESTRIAN, 1.3, pedestrians), (AgentClass.VEHICLE, 4.0, vehicles),
             (AgentClass.CYCLIST, 3.0, cyclists)]
    for cls, speed, count in specs:
        for _ in range(count):
            first = int(rng.integers(0, num_frames // 3))
            last = int(rng.integers(min(first + 15, num_frames - 1), num_frames))
            heading = rng.uniform(0, 2 * np.pi)
            s = speed * rng.uniform(0.6, 1.3)
            b.add(
                tuple(rng.uniform(0.2 * size, 0.8 * size, 2)),
                (s * np.cos(heading), s * np.sin(heading)),
                first=first,
                last=last,
                cls=cls,
                noise=noise,
            )
    return b.build(f"synthetic:random_plaza(seed={seed})")


def write_csv(recording: Recording, path, *, with_velocity: bool = True) -> None:
    """Write a recording in the documented CSV schema (the inverse of :func:`predictor.data.load_csv`)."""
    t_idx, n_idx = np.nonzero(recording.present)
    order = np.lexsort((t_idx, n_idx))
    t_idx, n_idx = t_idx[order], n_idx[order]
    with open(path, "w", encoding="utf-8") as fh:
        cols = ["frame_id", "agent_id", "pos_x", "pos_y", "label", "scene_id", "timestamp"]
        if with_velocity:
            cols += ["vel_x", "vel_y"]
        fh.write(",".join(cols) + "\n")
        for t, n in zip(t_idx, n_idx, strict=True):
            p = recording.positions[t, n]
            row = [
                str(recording.frame_ids[t]),
                str(recording.agent_ids[n]),
                repr(float(p[0])),
                repr(float(p[1])),
                str(recording.labels[n]),
                str(recording.scene_id),
                repr(float(recording.times[t])),
            ]
            if with_velocity:
                v = recording.velocities[t, n]
                row += [repr(float(v[0])), repr(float(v[1]))]
            fh.write(",".join(row) + "\n")
