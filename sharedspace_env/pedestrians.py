"""Pedestrian models: how the recorded pedestrians move when the ego is not the car that was recorded.

Chosen by the env config entry ``"pedestrians"``, a name from :data:`PEDESTRIAN_MODELS` or
``{"type": name, **options}`` (each class's ``SCHEMA`` lists its options with units):

- ``"replay"`` (the default, the published benchmark's rule): every pedestrian is where the recording
  says, whatever the ego does.
- ``"yield"``: each pedestrian keeps its recorded path and controls only its progress along it. It
  slows down or stops while the ego is *in its way ahead* (below), and once free it catches up with
  its recorded timing at a bounded speed. It never leaves its path.

Both models react to the ego only where it differs from the recorded car it replaced: the recorded
pedestrians already reacted to that car. A yielding pedestrian still on its recorded timing ignores a
conflict the recorded car posed at the same moment, and the social force is the ego's minus the
recorded car's (:class:`RecordedCar`, as :class:`~sharedspace_env.ego.ReplayEgo` drives it; gone
after its last frame). The recorded car as the ego therefore moves no pedestrian off its recording.
- ``"social_force"``: each pedestrian follows its recorded track as its desired motion (a relaxation
  towards the recorded position and velocity with time constant ``tau``), is pushed away from the
  ego by an exponential, anisotropic social force (Helbing & Molnar 1995; the anisotropy of Helbing,
  Farkas & Vicsek 2000) and, optionally, by the change that other pedestrians' deviations make to
  their mutual social force; speed and acceleration are bounded. With the ego gone it returns to its
  track.

Other cars and cyclists are always replayed. Pedestrians appear and leave when the recording says
(an agent that is lagging behind its recorded timing leaves where it is when its recorded track
ends, so a model never extrapolates past the data and never produces NaN); an agent that appears
starts on its recording.

**Geometry of "in its way ahead" (yield).** The pedestrian looks along its own recorded path ahead
of where it is now (up to :data:`LOOKAHEAD_FRAMES` data frames, sampled :data:`SAMPLES_PER_FRAME`
times per frame). A sample point at arc length ``s <= reaction_distance`` along the path is *in
conflict* when it lies closer than ``pedestrian_radius + clearance`` to the ego's outline (the env's
circle or rectangle, at the ego's heading) swept along the ego's current velocity over
``anticipation`` seconds: a corridor along the path ahead against where the ego is and is about to
be (a standing ego: its outline; a car that has passed the path is out of it). With ``g`` the arc
length to the first conflicting sample, the pedestrian's progress along its path is scaled by
``clip((g - stop_distance) / (reaction_distance - stop_distance), 0, 1)`` and never passes the last
sample before that conflict, nor steps into the ego's outline now: full speed with no conflict
within ``reaction_distance``, standing still at the conflict. A pedestrian already in the ego's way
(where it stands is in conflict) walks on to clear it rather than stop in front of the car. When free,
a lagging pedestrian walks at ``max(max_speed, recorded speed)`` until it is back on its recorded
timing, then replays it exactly. It never runs from a car driving at it along its path (that collision is the ego's).

**Social force.** With ``d`` the surface distance (m) from the ego's footprint swept along the ego's
velocity over ``anticipation`` seconds (a stretched circle or rectangle, the role of the velocity
dependent ellipse of Helbing & Molnar) to the pedestrian's disc, ``n`` the unit vector from the
footprint's nearest point to the pedestrian and ``phi`` the angle between the pedestrian's direction of
motion and the direction towards the ego, the ego's force per unit mass is
``strength * exp(-d / range) * (anisotropy + (1 - anisotropy) * (1 + cos(phi)) / 2) * n`` for
``d < cutoff`` (0 beyond). The deviation ``delta`` from the recorded position and its rate ``u`` (the
actual minus the recorded velocity) follow ``du/dt = (-delta / tau - u) / tau + f``, the recorded motion
itself being the desired one (so an undisturbed pedestrian stays exactly on its recording). The
pedestrians' mutual force is ``pedestrian_strength * exp((2 r - |x_i - x_j|) / pedestrian_range)``
along ``x_i - x_j``; the model adds only its change between the actual and the recorded positions
(the recording already shows how pedestrians avoid each other), so it acts only between pairs of which
one has deviated. ``|du/dt| <= max_acceleration``, speed ``<= max(max_speed, recorded speed)``. Integrated
with semi-implicit Euler at the simulation tick (10 Hz); a deviation below 1 mm (and 1 cm/s) with no
force acting snaps back onto the recording.

**Layout.** A model holds the state of ``N`` episodes (env rows) times ``M`` agents (the columns of
each episode's :class:`~sharedspace_env.replay.ReplayWindow`) and advances one simulation tick at a
time, vectorised over a dense ``(n, K)`` batch of *slots* (env rows ``envs (n,)``, each slot a window
column or -1): the single env calls it with ``n = 1`` and the agents present at the tick, the batched
core with every env and its crowd table's slots. The ego moves first for the ticks of a decision step;
the crowd at tick ``k`` reacts to the ego's state after its move at tick ``k``. Reading the recorded
future of the pedestrian's *own* path is the pedestrian knowing where it is going; nothing of the
ego's future is read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from .config import Number, Option, Schema

#: data frames of its own recorded path a yielding pedestrian looks ahead
LOOKAHEAD_FRAMES = 6
#: samples per data frame along that path
SAMPLES_PER_FRAME = 4
#: metres and m/s: a social-force deviation smaller than this, with no force acting, snaps to the recording
SNAP_DISTANCE = 1e-3
SNAP_SPEED = 1e-2
#: m/s: below this speed a pedestrian has no direction of motion (the anisotropy weight is 1)
STANDING = 0.05
#: m/s: an ego faster than this is passed behind by a social-force pedestrian walking around it
MOVING = 0.5
#: metres: a pedestrian farther than this from its recording at a decision state has deviated (info, tables)
DEVIATED = 0.1


# ---------------------------------------------------------------------------------------------- the ego
@dataclass(frozen=True)
class Footprint:
    """The ego's outline as the env checks collisions: a ``radius`` circle or a ``length x width``
    rectangle centred on the ego's position and turned by its heading (metres)."""

    shape: str
    length: float
    width: float
    radius: float

    @classmethod
    def from_config(cls, config: dict) -> "Footprint":
        return cls(config["ego_shape"], float(config["ego_length"]), float(config["ego_width"]),
                   float(config["ego_radius"]))

    def distance(self, rel: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Signed distance (m, negative inside) from the outline to points ``rel (..., 2)`` m from its
        centre; ``heading`` (rad) broadcast against ``rel[..., 0]``."""
        if self.shape == "circle":
            return np.hypot(rel[..., 0], rel[..., 1]) - self.radius
        c, s = np.cos(heading), np.sin(heading)
        qx = np.abs(c * rel[..., 0] + s * rel[..., 1]) - 0.5 * self.length
        qy = np.abs(-s * rel[..., 0] + c * rel[..., 1]) - 0.5 * self.width
        return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)

    def swept_distance(self, rel: np.ndarray, heading: np.ndarray, sweep: np.ndarray) -> np.ndarray:
        """Signed distance (m) from the outline swept along ``sweep (..., 2)`` m (see
        :meth:`swept_distance_normal`) to points ``rel (..., 2)`` m from its centre."""
        if self.shape == "circle":
            s2 = (sweep * sweep).sum(-1)
            t = np.clip((rel * sweep).sum(-1) / np.where(s2 > 0, s2, 1.0), 0.0, 1.0)
            diff = rel - t[..., None] * sweep
            return np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2) - self.radius
        c, s = np.cos(heading), np.sin(heading)
        ahead = c * sweep[..., 0] + s * sweep[..., 1]
        qx = np.abs(c * rel[..., 0] + s * rel[..., 1] - 0.5 * ahead) - 0.5 * (self.length + np.abs(ahead))
        qy = np.abs(-s * rel[..., 0] + c * rel[..., 1]) - 0.5 * self.width
        return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)

    def swept_distance_normal(self, rel: np.ndarray, heading: np.ndarray,
                              sweep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (m) and outward unit normal ``(..., 2)`` at points ``rel (..., 2)`` of the
        outline swept along the displacement ``sweep (..., 2)`` m: a capsule for the circle, the
        rectangle stretched along its heading by the displacement's component on it."""
        if self.shape == "circle":
            s2 = (sweep * sweep).sum(-1)
            t = np.clip((rel * sweep).sum(-1) / np.where(s2 > 0, s2, 1.0), 0.0, 1.0)
            diff = rel - t[..., None] * sweep
            norm = np.hypot(diff[..., 0], diff[..., 1])
            return norm - self.radius, _unit(diff, norm, rel)
        c, s = np.cos(heading), np.sin(heading)
        ahead = c * sweep[..., 0] + s * sweep[..., 1]  # the displacement along the heading
        x = c * rel[..., 0] + s * rel[..., 1] - 0.5 * ahead
        y = -s * rel[..., 0] + c * rel[..., 1]
        hx, hy = 0.5 * (self.length + np.abs(ahead)), 0.5 * self.width
        qx, qy = np.abs(x) - hx, np.abs(y) - hy
        ox, oy = np.maximum(qx, 0.0), np.maximum(qy, 0.0)
        out = np.hypot(ox, oy)
        d = out + np.minimum(np.maximum(qx, qy), 0.0)
        sx, sy = np.where(x < 0, -1.0, 1.0), np.where(y < 0, -1.0, 1.0)
        inside_x = qx >= qy  # inside: leave through the nearest side
        lx = np.where(out > 0, sx * ox / np.where(out > 0, out, 1.0), np.where(inside_x, sx, 0.0))
        ly = np.where(out > 0, sy * oy / np.where(out > 0, out, 1.0), np.where(inside_x, 0.0, sy))
        normal = np.stack([c * lx - s * ly, s * lx + c * ly], -1)
        return d, normal


def _unit(v: np.ndarray, norm: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """``v / norm``; where ``norm`` is 0, the direction of ``fallback``, else the x axis (never NaN)."""
    fb = np.hypot(fallback[..., 0], fallback[..., 1])
    alt = np.where((fb > 0)[..., None], fallback / np.where(fb > 0, fb, 1.0)[..., None], np.array([1.0, 0.0]))
    return np.where((norm > 0)[..., None], v / np.where(norm > 0, norm, 1.0)[..., None], alt)


@dataclass
class EgoState:
    """The ego of ``n`` env rows after its move in one tick: ``position (n, 2)`` m, ``heading (n,)`` rad,
    ``velocity (n, 2)`` m/s (world frame)."""

    position: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray


# ---------------------------------------------------------------------------------------------- the recording
class TrackSource(Protocol):
    """The recorded crowd a model reads: ``gather(envs (n,), cols (n, K), frames (n, K, F))`` ->
    positions ``(n, K, F, 2)`` m and presence ``(n, K, F)`` of window columns ``cols`` (-1 = none) at
    window rows ``frames`` (absent outside the window)."""

    def gather(self, envs: np.ndarray, cols: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ...


class WindowTracks:
    """:class:`TrackSource` of one episode's :class:`~sharedspace_env.replay.ReplayWindow` (``envs`` ignored)."""

    def __init__(self, window) -> None:
        self.window = window

    def gather(self, envs, cols, frames):
        w = self.window
        rows = w.present.shape[0]
        c = np.broadcast_to(cols[..., None], frames.shape)
        ok = (frames >= 0) & (frames < rows) & (c >= 0)
        f, cc = np.where(ok, frames, 0), np.where(ok, c, 0)
        present = ok & w.present[f, cc]
        return np.where(present[..., None], w.positions[f, cc], 0.0), present


@dataclass
class RecordedCar:
    """The recorded car the ego replaced, per env row of a model (window row = index into its track), as
    :class:`~sharedspace_env.ego.ReplayEgo` drives it.

    Attributes:
        track: (N, L, 2) m, padded with the last position.
        heading: (N, L) rad, the heading while traversing segment ``s -> s + 1`` (held over standing
            segments, from the take-over on, as the replayed car holds it).
        length: (N,) int, track rows; the car is gone after its last one.
    """

    track: np.ndarray
    heading: np.ndarray
    length: np.ndarray

    @classmethod
    def from_tracks(cls, tracks: list[np.ndarray], starts: list[int]) -> "RecordedCar":
        """From each env row's track ``(L_i, 2)`` m and take-over index (where the held heading starts)."""
        L = max(len(t) for t in tracks)
        track = np.zeros((len(tracks), L, 2))
        heading = np.zeros((len(tracks), L))
        for i, (t, start) in enumerate(zip(tracks, starts, strict=True)):  # per reset: one pass per track
            track[i, : len(t)] = t
            track[i, len(t):] = t[-1]
            heading[i] = held_headings(track[i], int(start))
        return cls(track, heading, np.array([len(t) for t in tracks], np.int64))

    def state(self, rows: np.ndarray, ticks: np.ndarray, substeps: int, data_dt: float):
        """Where the car was ``ticks (P,)`` simulation ticks after its track's first frame (``rows (P,)``:
        env rows): position ``(P, 2)`` m, heading ``(P,)`` rad, velocity ``(P, 2)`` m/s and presence
        ``(P,)`` (within its recorded frames), with :class:`~sharedspace_env.ego.ReplayEgo`'s arithmetic."""
        S = substeps
        L = self.length[rows]
        t = np.asarray(ticks, np.float64)
        row = np.floor(t / S).astype(np.int64)
        frac = (t - row * S) / S
        seg = np.maximum(np.ceil(t / S).astype(np.int64) - 1, 0)  # the segment traversed up to t
        present = (t >= 0) & (t <= (L - 1) * S)
        last = np.maximum(L - 1, 0)
        p_r = self.track[rows, np.minimum(row, last)]
        p_n = self.track[rows, np.minimum(row + 1, last)]
        position = np.where((frac == 0.0)[:, None], p_r, p_r + frac[:, None] * (p_n - p_r))
        s1 = np.minimum(seg + 1, last)
        d = self.track[rows, s1] - self.track[rows, np.minimum(seg, last)]
        speed = np.hypot(d[:, 0], d[:, 1]) / data_dt
        heading = self.heading[rows, np.minimum(seg, last)]
        velocity = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
        return position, heading, velocity, present


def held_headings(track: np.ndarray, start: int) -> np.ndarray:
    """``(L,)`` rad: each segment's direction, a standing segment from ``start`` on holding the previous
    heading (the take-over heading at ``start - 1``, the start state's backward difference)."""
    d = np.diff(track, axis=0)
    own = np.arctan2(d[:, 1], d[:, 0])
    s = np.arange(len(d))
    keep = (np.hypot(d[:, 0], d[:, 1]) > 0) | (s <= start - 1)
    source = np.maximum.accumulate(np.where(keep, s, 0))
    out = np.zeros(len(track))
    out[: len(d)] = own[source]
    if len(d):
        out[len(d):] = out[len(d) - 1]
    return out


@dataclass
class TickBatch:
    """One simulation tick of ``n`` env rows in the slot layout (see the module docstring).

    Attributes:
        envs: (n,) int, the model's env rows.
        cols: (n, K) int, the window column of each slot, -1 padding.
        moving: (n, K) bool, present at the start and at the end of the tick (a model moves these).
        is_pedestrian: (n, K) bool.
        start_ticks: (n,) int, ticks from window row 0 to the start of this tick (row * substeps + k - 1).
        recorded: (n, K, 2) m, the recorded (replayed) positions at the end of the tick.
        recorded_velocity: (n, K, 2) m/s, the recorded velocity over the tick (its data frame's step).
        ego: the ego after its move in this tick.
        car: the recorded car the ego replaced (rows: the model's env rows), or None: the recording's
            pedestrians already reacted to it, so a model reacts to the ego only where it differs from
            that car (the recorded car as the ego changes nothing).
    """

    envs: np.ndarray
    cols: np.ndarray
    moving: np.ndarray
    is_pedestrian: np.ndarray
    start_ticks: np.ndarray
    recorded: np.ndarray
    recorded_velocity: np.ndarray
    ego: EgoState
    car: RecordedCar | None = None


# ---------------------------------------------------------------------------------------------- models
class PedestrianModel:
    """Base class: the per-agent state of ``num_envs`` episodes x ``num_agents`` window columns.

    ``options``: the model's complete options (``"type"`` and every entry of its ``SCHEMA``);
    ``footprint``: the ego's outline; ``pedestrian_radius`` m; ``substeps`` ticks per data frame of
    ``data_dt`` s. :meth:`tick` returns the actual positions of a :class:`TickBatch`'s slots."""

    name = "base"
    SCHEMA = Schema("config['pedestrians']", ())
    #: False: the pedestrians are exactly the recording (the env keeps its replay fast path)
    reactive = True

    def __init__(self, options: dict | None, footprint: Footprint, pedestrian_radius: float, substeps: int,
                 data_dt: float, num_envs: int = 1, num_agents: int = 0) -> None:
        self.options = {**self.SCHEMA.defaults(), **{k: v for k, v in (options or {}).items() if k != "type"}}
        self.footprint = footprint
        self.pedestrian_radius = float(pedestrian_radius)
        self.substeps = int(substeps)
        self.data_dt = float(data_dt)
        self.tick_dt = self.data_dt / self.substeps
        self.num_envs = int(num_envs)
        self.resize(num_agents)

    def resize(self, num_agents: int) -> None:
        """Room for ``num_agents`` window columns per env (the state of every env is cleared)."""
        self.num_agents = int(num_agents)

    def reset(self, envs: np.ndarray | None = None) -> None:
        """Every agent of ``envs`` (default all) back on its recording."""

    def tick(self, batch: TickBatch, tracks: TrackSource) -> np.ndarray:
        """Positions ``(n, K, 2)`` m of the batch's slots at the end of the tick."""
        return batch.recorded


class ReplayPedestrians(PedestrianModel):
    """The recording as it is: pedestrians ignore the ego (the published benchmark's rule)."""

    name = "replay"
    reactive = False


def _positive(name: str, default: float, unit: str, doc: str, lo_open: bool = True) -> Option:
    return Option(name, default, Number(0.0, lo_open=lo_open), doc, unit)


class YieldingPedestrians(PedestrianModel):
    """Pedestrians keep their recorded path and slow down or stop while the ego is in their way ahead."""

    name = "yield"
    SCHEMA = Schema("config['pedestrians']", (
        _positive("reaction_distance", 1.0, "m", "how far along its path ahead a pedestrian heeds the ego (fitted)"),
        _positive("stop_distance", 0.2, "m", "arc length to the first conflict at which it stands still (fitted)",
                  lo_open=False),
        _positive("clearance", 0.0, "m", "a path point closer than pedestrian_radius + clearance to the ego's "
                  "footprint is in conflict (fitted)", lo_open=False),
        _positive("anticipation", 1.0, "s", "the ego's outline swept along its current velocity for this long is "
                  "in the way (0: the outline now)", lo_open=False),
        _positive("max_speed", 1.8, "m/s", "walking speed when catching up with the recorded timing"),
    ), cross_check=lambda o, where: _yield_check(o, where))

    def resize(self, num_agents: int) -> None:
        super().resize(num_agents)
        self.lag = np.zeros((self.num_envs, self.num_agents + 1))  # ticks behind the recording; last column: padding

    def reset(self, envs=None) -> None:
        self.lag[slice(None) if envs is None else envs] = 0.0

    def tick(self, batch: TickBatch, tracks: TrackSource) -> np.ndarray:
        o = self.options
        cols = np.where(batch.cols >= 0, batch.cols, self.num_agents)
        rows = batch.envs[:, None]
        lag_all = self.lag[rows, cols]
        active = batch.moving & batch.is_pedestrian
        out = batch.recorded.copy()
        new_lag = np.zeros_like(lag_all)
        # only pedestrians that lag behind or may meet the ego within reach need the path check
        ego = batch.ego
        speed = np.hypot(ego.velocity[:, 0], ego.velocity[:, 1])
        reach = (o["reaction_distance"] + o["anticipation"] * speed + 0.5 * np.hypot(self.footprint.length,
                 self.footprint.width) + self.footprint.radius + self.pedestrian_radius + o["clearance"] + 1.0)
        rel = batch.recorded - ego.position[:, None, :]
        near = np.hypot(rel[..., 0], rel[..., 1]) < reach[:, None]
        work = active & (near | (lag_all > 0))
        e, k = np.nonzero(work)
        if len(e):
            lag = lag_all[e, k]
            lag_new, pos = self._advance(lag, batch, tracks, e, cols[e, k], batch.recorded[e, k])
            new_lag[e, k] = lag_new
            out[e, k] = pos
        self.lag[rows, cols] = np.where(batch.cols >= 0, new_lag, 0.0)
        self.lag[:, self.num_agents] = 0.0
        return out

    def _advance(self, lag, batch, tracks, e, col, recorded):
        """One tick of ``P`` pedestrians (env index ``e (P,)`` into the batch, window column ``col (P,)``)."""
        o, S, fp = self.options, self.substeps, self.footprint
        F, Dn = LOOKAHEAD_FRAMES, SAMPLES_PER_FRAME
        P = len(e)
        t0 = batch.start_ticks[e].astype(np.float64)
        tau = t0 - lag  # ticks from window row 0: where on its recording the pedestrian is
        seg = np.floor((tau + 1e-9) / S).astype(np.int64)
        frac = tau - seg * S  # ticks into the data frame seg
        pos, present = tracks.gather(batch.envs[e][:, None], col[:, None], seg[:, None, None] + _FRAMES[F][None, None])
        pos, present = pos[:, 0], present[:, 0]  # (P, F + 1, 2), (P, F + 1)
        # samples along the path ahead, at the recorded pace
        offsets = _OFFSETS[(F, Dn, S)]  # (Q,) ticks of recording ahead
        t_s = frac[:, None] + offsets[None, :]
        j = np.minimum((t_s * (1.0 / S) + 1e-9).astype(np.int64), F - 1)
        f = (t_s - j * S) * (1.0 / S)
        p_i = np.arange(P)[:, None]
        pj, pj1 = pos[p_i, j], pos[p_i, j + 1]
        pts = pj + f[..., None] * (pj1 - pj)
        ok = present[p_i, j] & (present[p_i, j + 1] | (f <= 1e-9)) & (t_s <= F * S + 1e-9)
        ok = np.logical_and.accumulate(ok, axis=1)  # the path ends at the first sample it cannot reach
        step = pts[:, 1:] - pts[:, :-1]
        arc = np.zeros(t_s.shape)
        np.cumsum(np.sqrt(step[..., 0] ** 2 + step[..., 1] ** 2), axis=1, out=arc[:, 1:])
        ego = batch.ego
        # the ego's outline swept along its velocity over the anticipation: where it is and will be
        sweep = (ego.velocity[e] * o["anticipation"])[:, None, :]
        d = fp.swept_distance(pts - ego.position[e][:, None, :], ego.heading[e][:, None], sweep)
        reach = self.pedestrian_radius + o["clearance"]
        conflict = ok & (arc <= o["reaction_distance"]) & (d < reach)
        in_sync = np.zeros(P, bool)
        if batch.car is not None:
            # the recorded car's conflicts are in the recording already, for a pedestrian still on its
            # recorded timing (one held back walks its path at other times than the recording's)
            c_pos, c_heading, c_vel, c_there = batch.car.state(batch.envs[e], tau + 1.0, S, self.data_dt)
            d_car = fp.swept_distance(pts - c_pos[:, None, :], c_heading[:, None],
                                      (c_vel * o["anticipation"])[:, None, :])
            in_sync = c_there & (lag <= 0)
            conflict &= ~(in_sync[:, None] & (d_car < reach))
        # already in the ego's way: it walks on and clears it (a pedestrian does not stop in front of a car
        # coming at it), stepping into the ego's outline only never (below)
        conflict &= ~conflict[:, :1]
        has = conflict.any(1)
        first = np.argmax(conflict, axis=1)
        gap = np.where(has, arc[np.arange(P), first], np.inf)
        span = o["reaction_distance"] - o["stop_distance"]
        scale = np.minimum(np.maximum((gap - o["stop_distance"]) / span, 0.0), 1.0)
        limit = np.where(has, tau + offsets[np.maximum(first - 1, 0)], np.inf)  # not past the last free sample
        # free progress: the recorded pace, faster (up to max_speed) while behind the recorded timing
        seg_step = pos[:, 1] - pos[:, 0]
        seg_speed = np.sqrt(seg_step[:, 0] ** 2 + seg_step[:, 1] ** 2) / self.data_dt
        catch = np.maximum(1.0, o["max_speed"] / np.maximum(seg_speed, 1e-9))
        free = np.where(lag > 0, np.minimum(1.0 + lag, catch), 1.0)
        tau_new = np.minimum(np.minimum(np.minimum(tau + free * scale, (seg + 1) * S), t0 + 1.0), limit)
        moved = self._on_path(pos, seg, tau_new)
        # never a step into the ego's outline (a path grazing it would creep in between the samples)
        rel = ego.position[e]
        d_new = fp.distance(moved - rel, ego.heading[e])
        hold = (d_new < reach) & (d_new < fp.distance(pts[:, 0] - rel, ego.heading[e]))
        if batch.car is not None and hold.any():  # unless the recorded pedestrian came as close to the recorded car
            hold &= ~(in_sync & (fp.distance(moved - c_pos, c_heading) < reach))
        if hold.any():
            tau_new = np.where(hold, tau, tau_new)
            moved = np.where(hold[:, None], pts[:, 0], moved)
        lag_new = (t0 + 1.0) - tau_new
        return lag_new, np.where((lag_new <= 0)[:, None], recorded, moved)

    def _on_path(self, pos: np.ndarray, seg: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Positions ``(P, 2)`` at recording time ``tau (P,)`` ticks on the recorded frames ``pos (P, F + 1, 2)``
        from frame ``seg (P,)`` on (``tau`` within the first two of them)."""
        S = self.substeps
        seg2 = np.floor((tau + 1e-9) / S).astype(np.int64)
        j2 = np.minimum(np.maximum(seg2 - seg, 0), 1)
        f2 = np.minimum(np.maximum((tau - seg2 * S) / S, 0.0), 1.0)
        p1 = np.arange(len(tau))
        a, b = pos[p1, j2], pos[p1, j2 + 1]
        return a + f2[:, None] * (b - a)


class _Cache(dict):
    """Small constant arrays by key, made once."""

    def __init__(self, make):
        super().__init__()
        self.make = make

    def __missing__(self, key):
        value = self[key] = self.make(key)
        return value


_FRAMES = _Cache(lambda F: np.arange(F + 1))
_OFFSETS = _Cache(lambda key: np.arange(key[0] * key[1] + 1) * (key[2] / key[1]))


def _yield_check(options: dict, where: str) -> None:
    from .config import ConfigError

    if not options["stop_distance"] < options["reaction_distance"]:
        raise ConfigError(f"{where}['stop_distance'] = {options['stop_distance']!r}: expected a number in "
                          f"[0, reaction_distance = {options['reaction_distance']!r}) (metres)")


class SocialForcePedestrians(PedestrianModel):
    """Pedestrians follow their recorded track and are pushed away from the ego by a social force."""

    name = "social_force"
    SCHEMA = Schema("config['pedestrians']", (
        _positive("strength", 10.0, "m/s^2", "A: the ego's force per unit mass at contact (fitted)", lo_open=False),
        _positive("range", 0.1, "m", "B: the distance over which the ego's force falls by a factor e (fitted)"),
        Option("anisotropy", 0.3, Number(0.0, 1.0), "lambda: weight of an ego behind the pedestrian (1 ahead)"),
        Option("sidestep", 1.0, Number(0.0, 1.0), "how much of the relaxation turns to walk around the ego when it "
               "points into it (times the ego's force / max_acceleration, at most 1; fitted)"),
        _positive("tau", 0.5, "s", "relaxation time towards the recorded position and velocity"),
        _positive("anticipation", 0.5, "s", "the ego's footprint swept along its velocity for this long",
                  lo_open=False),
        _positive("cutoff", 2.0, "m", "no force from an ego farther than this (surface distance)"),
        _positive("max_speed", 2.0, "m/s", "speed limit (never below the recorded speed)"),
        _positive("max_acceleration", 5.0, "m/s^2", "limit of the relaxation's acceleration (the social "
                  "forces are not limited: they keep a pedestrian out of the ego)"),
        _positive("pedestrian_strength", 2.0, "m/s^2", "mutual force between pedestrians at contact (0: off)",
                  lo_open=False),
        _positive("pedestrian_range", 0.3, "m", "range of the mutual force"),
    ))

    def resize(self, num_agents: int) -> None:
        super().resize(num_agents)
        self.offset = np.zeros((self.num_envs, self.num_agents + 1, 2))  # actual - recorded position, m
        self.offset_velocity = np.zeros_like(self.offset)  # actual - recorded velocity, m/s

    def reset(self, envs=None) -> None:
        ix = slice(None) if envs is None else envs
        self.offset[ix] = 0.0
        self.offset_velocity[ix] = 0.0

    def tick(self, batch: TickBatch, tracks: TrackSource) -> np.ndarray:
        o, dt = self.options, self.tick_dt
        cols = np.where(batch.cols >= 0, batch.cols, self.num_agents)
        rows = batch.envs[:, None]
        active = batch.moving & batch.is_pedestrian
        delta = np.where(active[..., None], self.offset[rows, cols], 0.0)  # (n, K, 2)
        u = np.where(active[..., None], self.offset_velocity[rows, cols], 0.0)
        rec, vrec = batch.recorded, batch.recorded_velocity
        x = rec + delta
        # relaxation towards the recorded track: desired deviation velocity -delta / tau
        drive = (-delta / o["tau"] - u) / o["tau"]
        a = np.sqrt(drive[..., 0] ** 2 + drive[..., 1] ** 2)
        drive *= np.minimum(1.0, o["max_acceleration"] / np.maximum(a, 1e-12))[..., None]
        force = np.zeros_like(x)
        ego = batch.ego
        rel = x - ego.position[:, None, :]
        # the ego's force, only within reach (cutoff + the sweep + the footprint)
        speed = np.sqrt(ego.velocity[:, 0] ** 2 + ego.velocity[:, 1] ** 2)
        reach = (o["cutoff"] + o["anticipation"] * speed + 0.5 * np.hypot(self.footprint.length, self.footprint.width)
                 + self.footprint.radius + self.pedestrian_radius)
        near = active & (rel[..., 0] ** 2 + rel[..., 1] ** 2 < (reach ** 2)[:, None])
        e, k = np.nonzero(near)
        if len(e):
            force[e, k], drive[e, k] = self._ego_force(rel[e, k], ego.heading[e], ego.velocity[e],
                                                       vrec[e, k] + u[e, k], delta[e, k], drive[e, k])
        if batch.car is not None:  # minus the recorded car's force: the recording already reacted to it
            c_pos, c_heading, c_vel, c_there = batch.car.state(batch.envs, batch.start_ticks + 1.0, self.substeps,
                                                               self.data_dt)
            c_rel = rec - c_pos[:, None, :]
            c_speed = np.sqrt(c_vel[:, 0] ** 2 + c_vel[:, 1] ** 2)
            c_reach = reach - o["anticipation"] * speed + o["anticipation"] * c_speed
            near_car = active & c_there[:, None] & (c_rel[..., 0] ** 2 + c_rel[..., 1] ** 2 < (c_reach ** 2)[:, None])
            e, k = np.nonzero(near_car)
            if len(e):
                force[e, k] -= self._field(c_rel[e, k], c_heading[e], c_vel[e], vrec[e, k])[0]
        moved = (delta != 0).any(-1) & active
        if o["pedestrian_strength"] > 0 and moved.any():
            force += self._mutual(rec, x, vrec, active, moved)
        pushed = (force != 0).any(-1)
        u = u + (drive + force) * dt
        v = vrec + u
        vmax = np.maximum(o["max_speed"], np.sqrt(vrec[..., 0] ** 2 + vrec[..., 1] ** 2))
        sp = np.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2)
        v *= np.minimum(1.0, vmax / np.maximum(sp, 1e-12))[..., None]
        u = v - vrec
        delta = delta + u * dt
        small = (delta[..., 0] ** 2 + delta[..., 1] ** 2 < SNAP_DISTANCE ** 2) & (u[..., 0] ** 2 + u[..., 1] ** 2
                                                                                   < SNAP_SPEED ** 2)
        keep = active & ~(small & ~pushed)  # back on its recording: exactly the recording again
        delta = np.where(keep[..., None], delta, 0.0)
        u = np.where(keep[..., None], u, 0.0)
        valid = (batch.cols >= 0)[..., None]
        self.offset[rows, cols] = np.where(valid, delta, 0.0)
        self.offset_velocity[rows, cols] = np.where(valid, u, 0.0)
        self.offset[:, self.num_agents] = 0.0
        self.offset_velocity[:, self.num_agents] = 0.0
        return np.where(keep[..., None], rec + delta, rec)

    def _field(self, rel, heading, ego_velocity, velocity) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A car's social force per unit mass ``(P, 2)`` on ``P`` pedestrians at ``rel (P, 2)`` m from its
        centre moving at ``velocity (P, 2)`` m/s (the car turned by ``heading (P,)``, moving at
        ``ego_velocity (P, 2)`` m/s), with the surface distances ``(P,)`` m and normals ``(P, 2)``."""
        o = self.options
        d, n = self.footprint.swept_distance_normal(rel, heading, ego_velocity * o["anticipation"])
        d = d - self.pedestrian_radius
        w = _anisotropy(velocity, -n, o["anisotropy"])
        mag = np.where(d < o["cutoff"], o["strength"] * np.exp(-np.maximum(d, 0.0) / o["range"]) * w, 0.0)
        return mag[:, None] * n, d, n

    def _ego_force(self, rel, heading, ego_velocity, velocity, delta, drive) -> tuple[np.ndarray, np.ndarray]:
        """The ego's force per unit mass ``(P, 2)`` on ``P`` pedestrians at ``rel (P, 2)`` m from its centre,
        moving at ``velocity (P, 2)`` m/s, ``delta (P, 2)`` m off their recording, and their relaxation
        ``drive (P, 2)`` m/s^2 turned to walk around the ego where it points into it (the ego turned by
        ``heading (P,)``, moving at ``ego_velocity (P, 2)`` m/s)."""
        o = self.options
        force, d, n = self._field(rel, heading, ego_velocity, velocity)
        mag = np.sqrt(force[:, 0] ** 2 + force[:, 1] ** 2)
        if o["sidestep"] > 0:
            # walk around along the outline: behind a moving ego; around a standing one towards the nearer
            # end of the side it faces, else to the side its recorded position lies on, else behind it
            t = np.stack([-n[:, 1], n[:, 0]], -1)
            into = ((drive * n).sum(-1) < 0) & (d < o["cutoff"])
            along = (rel * t).sum(-1)
            target = ((rel - delta) * t).sum(-1)
            back = -(np.cos(heading) * t[:, 0] + np.sin(heading) * t[:, 1])
            side = np.where(np.abs(along) > 0.05, np.sign(along),
                            np.where(np.abs(target) > 0.05, np.sign(target), np.where(back < 0, -1.0, 1.0)))
            against = -(ego_velocity * t).sum(-1)  # > 0: t points against the ego's motion
            moving = ego_velocity[:, 0] ** 2 + ego_velocity[:, 1] ** 2 > MOVING ** 2
            side = np.where(moving & (np.abs(against) > 1e-9), np.sign(against), side)
            beta = np.where(into, o["sidestep"] * np.minimum(mag / o["max_acceleration"], 1.0), 0.0)
            size = np.sqrt(drive[:, 0] ** 2 + drive[:, 1] ** 2)
            drive = (1.0 - beta)[:, None] * drive + (beta * size * side)[:, None] * t
        return force, drive

    def _mutual(self, rec, x, vrec, active, moved) -> np.ndarray:
        """The change of the pedestrians' mutual force from their recorded to their actual positions,
        ``(n, K, 2)``: pairs within an env row of which one has deviated, within 3 m."""
        o, r2 = self.options, 2 * self.pedestrian_radius
        out = np.zeros_like(x)
        pair = active[:, :, None] & active[:, None, :] & (moved[:, :, None] | moved[:, None, :])
        e, i, j = np.nonzero(pair)
        keep = i != j
        e, i, j = e[keep], i[keep], j[keep]
        if not len(e):
            return out
        w_dir = vrec[e, i]
        total = np.zeros((len(e), 2))
        for p, sign in ((x, 1.0), (rec, -1.0)):
            diff = p[e, i] - p[e, j]  # from j to i
            dist = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)
            n = _unit(diff, dist, np.broadcast_to(np.array([1.0, 0.0]), diff.shape))
            w = _anisotropy(w_dir, -n, 1.0)
            mag = np.where(dist < 3.0, o["pedestrian_strength"] * np.exp((r2 - dist) / o["pedestrian_range"]) * w, 0.0)
            total += sign * mag[:, None] * n
        np.add.at(out, (e, i), total)
        return out


def _anisotropy(velocity: np.ndarray, towards: np.ndarray, weight_behind: float) -> np.ndarray:
    """``lambda + (1 - lambda) (1 + cos phi) / 2`` with ``phi`` between ``velocity (..., 2)`` and the unit
    vector ``towards (..., 2)``; 1 for a (nearly) standing pedestrian."""
    sp = np.hypot(velocity[..., 0], velocity[..., 1])
    cos = (velocity * towards).sum(-1) / np.maximum(sp, 1e-12)
    w = weight_behind + (1.0 - weight_behind) * 0.5 * (1.0 + cos)
    return np.where(sp > STANDING, w, 1.0)


#: registry: config["pedestrians"] type -> model class
PEDESTRIAN_MODELS: dict[str, type[PedestrianModel]] = {
    "replay": ReplayPedestrians,
    "yield": YieldingPedestrians,
    "social_force": SocialForcePedestrians,
}


def make_pedestrian_model(config: dict, data_dt: float, num_envs: int = 1, num_agents: int = 0) -> PedestrianModel:
    """The pedestrian model of env config ``config`` (its ``"pedestrians"`` entry) for ``num_envs`` episodes."""
    from .config import PEDESTRIANS

    options = PEDESTRIANS.options(config["pedestrians"])
    substeps = config["simulation_frequency"] // config["policy_frequency"]
    cls = PEDESTRIANS.type_of(options["type"], "config['pedestrians']")
    return cls(options, Footprint.from_config(config), config["pedestrian_radius"], substeps, data_dt, num_envs,
               num_agents)


# ---------------------------------------------------------------------------------------------- one episode
class EpisodeCrowd:
    """The crowd of one single-env episode under a reactive model (``n = 1``).

    ``positions`` and ``velocities`` ``(W, M, 2)`` are the window's arrays with every decision row the
    episode has reached overwritten by what the crowd actually did (rows before the take-over are the
    recording): the history the forecasters read. Velocities are the recording's backward differences
    plus the change of the deviation since the previous data frame. ``deviation`` ``(W, M)`` m is the
    distance from the recording at each reached decision row (0 elsewhere).
    """

    def __init__(self, model: PedestrianModel, window, start_row: int, substeps: int,
                 car_track: np.ndarray | None = None) -> None:
        self.model = model
        self.car = None if car_track is None else RecordedCar.from_tracks([car_track], [start_row])
        self.window = window
        self.tracks = WindowTracks(window)
        self.start_row = int(start_row)
        self.substeps = int(substeps)
        if model.num_agents != window.num_agents:
            model.resize(window.num_agents)
        model.reset()
        self.positions = window.positions.copy()
        self.velocities = window.velocities.copy()
        self.deviation = np.zeros(window.present.shape)
        self._envs = np.zeros(1, np.int64)

    def tick(self, tick: int, position: np.ndarray, heading: float,
             velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance to ``tick`` (1-based, ticks since the take-over) with the ego after its move in it;
        returns the agents present ``idx (m,)`` and their positions ``(m, 2)`` m."""
        S, w = self.substeps, self.window
        row = self.start_row + (tick - 1) // S  # the data frame this tick leaves
        k = (tick - 1) % S + 1
        if k < S:
            idx = w.both_idx[row]
            recorded = w.positions[row, idx] + (k / S) * w.step_delta[row, idx]
            moving = np.ones(len(idx), bool)
        else:
            idx = w.present_idx[row + 1]
            recorded = w.positions[row + 1, idx]
            moving = w.present[row, idx]
        batch = TickBatch(
            envs=self._envs,
            cols=idx[None],
            moving=moving[None],
            is_pedestrian=w.is_pedestrian[idx][None],
            start_ticks=np.array([row * S + k - 1]),
            recorded=recorded[None],
            recorded_velocity=(w.step_delta[row, idx] / self.model.data_dt)[None],
            ego=EgoState(np.asarray(position, float)[None], np.array([float(heading)]),
                         np.asarray(velocity, float)[None]),
            car=self.car,
        )
        pos = self.model.tick(batch, self.tracks)[0]
        if k == S:
            r = row + 1
            offset = pos - w.positions[r, idx]
            before = np.where(w.present[row, idx][:, None], self.positions[row, idx] - w.positions[row, idx], 0.0)
            self.positions[r, idx] = pos
            self.velocities[r, idx] = w.velocities[r, idx] + (offset - before) / self.model.data_dt
            self.deviation[r, idx] = np.hypot(offset[:, 0], offset[:, 1])
        return idx, pos

    def deviated(self, rows: slice) -> bool:
        """Whether any agent was off its recording at a decision row of ``rows``."""
        return bool((self.deviation[rows] > 0).any())


class CrowdRealism:
    """Running realism figures of an episode: deviation (m) of the present pedestrians from the
    recording at every decision state, and which pedestrians deviated more than ``threshold`` m."""

    def __init__(self, num_agents: int, threshold: float) -> None:
        self.threshold = threshold
        self.total = 0.0
        self.count = 0
        self.max = 0.0
        self.seen = np.zeros(num_agents, bool)
        self.peak = np.zeros(num_agents)

    def add(self, cols: np.ndarray, deviation: np.ndarray) -> None:
        """The pedestrians ``cols (m,)`` present at a decision state and their deviations ``(m,)`` m."""
        if len(cols):
            self.total += float(deviation.sum())
            self.count += len(cols)
            self.max = max(self.max, float(deviation.max()))
            self.seen[cols] = True
            self.peak[cols] = np.maximum(self.peak[cols], deviation)

    def summary(self) -> dict:
        """``mean_deviation`` and ``max_deviation`` m over (pedestrian, decision state) pairs,
        ``deviated_share``: the fraction of the episode's pedestrians whose deviation exceeded the
        threshold at a decision state, ``pedestrians``: how many were present."""
        n = int(self.seen.sum())
        return {
            "mean_deviation": self.total / self.count if self.count else 0.0,
            "max_deviation": self.max,
            "deviated_share": float((self.peak[self.seen] > self.threshold).sum()) / n if n else 0.0,
            "pedestrians": n,
        }


#: type of the callables that build a model (the registry's classes)
ModelFactory = Callable[..., PedestrianModel]
