"""The crowd of the batched core (:mod:`sharedspace_env.core`): every road user other than the ego, for
N parallel episodes, as a replaceable strategy.

The core reads the crowd **only** through a :class:`CrowdModel`: the positions it checks collisions
against at every simulation tick, the agents it observes and forecasts at every decision, and the
history the online forecaster sees all come from the model. A reactive model (pedestrians that yield
to or avoid the ego) subclasses :class:`CrowdModel`, deviates from the recording, and every consumer
sees its actual positions.

Layout. Each episode replays one scenario's :class:`~sharedspace_env.replay.ReplayWindow` (the env's
own class, so the single env and the core cannot drift). The recorded crowd of every scenario is
packed into one :class:`CrowdTable`: a *table row* is one data frame of one scenario's window, and
the agents present at that frame sit in its ``K`` *slots* (ascending window column; ``K`` = the
largest number of agents present at one frame, padding slots have ``present == False``). A decision
state lives on its table row's slots; the ticks between two decision frames live on the slots of the
earlier one.

Interface (shapes: ``N`` episodes, ``K`` slots, ``S`` ticks per decision, ``O`` history frames,
``H`` horizon):

- :meth:`CrowdModel.reset` ``(envs (k,), scenarios (k,), start_rows (k,))``: start episodes;
- :meth:`CrowdModel.decision_state` ``(envs)`` -> :class:`CrowdState` at the current decision frame;
- :meth:`CrowdModel.advance` ``(ego: EgoTrack)`` -> :class:`CrowdStep`: one decision step of ``S``
  ticks for all N episodes, given the ego's positions at every tick (the ego moves first; its motion
  within a step does not depend on the crowd), then the crowd stands at the next decision frame;
- :meth:`CrowdModel.history` ``(state, obs_len)`` -> positions ``(n, O, K, 2)`` and presence of each
  slot's agent over the last ``O`` decision frames, as the crowd actually was (the online forecaster's
  input);
- :meth:`CrowdModel.recorded_future` ``(state, horizon, envs, slots)`` -> the recording's future of
  the given (env, slot) agents (the ground-truth forecaster; with a reactive model it is the recorded, not the actual,
  future).

:class:`ReplayCrowd` is today's behaviour: positions linearly interpolated between data frames, and
an agent present at a tick only if it is present at both frames around it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from predictor.data import AgentClass

from .pedestrians import PEDESTRIAN_MODELS
from .replay import ReplayWindow


@dataclass
class CrowdState:
    """The crowd of ``n`` episodes at one instant.

    Attributes:
        row: (n,) int, the table row (scenario window, data frame) of the state; the data clock.
        agent: (n, K) int, each slot's agent as its column in the episode's replay window; -1 padding.
        agent_class: (n, K) int8 :class:`~predictor.data.AgentClass` codes; -1 padding.
        positions: (n, K, 2) metres, world frame; 0 where absent.
        present: (n, K) bool.
        velocities: (n, K, 2) m/s (the recording's backward differences for a replayed agent).
        appeared: (n, K) bool, present now but absent at the previous decision frame.
        env: (n,) int, the core's env of each state row (a crowd model's own state is per env).
        deviation: (n, K) metres from the recording (0 for a replayed agent).
    """

    row: np.ndarray
    agent: np.ndarray
    agent_class: np.ndarray
    positions: np.ndarray
    present: np.ndarray
    velocities: np.ndarray
    appeared: np.ndarray
    env: np.ndarray
    deviation: np.ndarray


@dataclass
class EgoTrack:
    """The ego of N episodes over the ``S`` ticks of one decision step (after each tick).

    Attributes:
        positions: (S, N, 2) metres.
        headings: (S, N) rad.
        speeds: (S, N) m/s.
        reach: metres; the core checks contacts at the ticks between decision frames only within this
            distance of the ego's centre (its footprint's circumradius plus the largest agent radius),
            so a model may leave out of :attr:`CrowdStep.tick_env` an agent whose tick positions all
            stay farther than ``reach`` from every ego position at ticks 1 .. S - 1 (inf: list all).
    """

    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    reach: float = np.inf


@dataclass
class CrowdStep:
    """The crowd over one decision step of N episodes.

    The ticks between the two decision frames list the agents present there as ``P`` (env, slot)
    pairs (slots of the earlier decision state), env-major; agents that cannot come within
    :attr:`EgoTrack.reach` of the ego may be left out:

    Attributes:
        tick_env: (P,) int env index; tick_slot: (P,) int slot; tick_class: (P,) int8 agent class.
        tick_positions: (S - 1, P, 2) metres at ticks 1 .. S - 1.
        tick_present: (S - 1, P) bool (a model may let an agent leave between frames).
        decision: the :class:`CrowdState` at the next decision frame (tick ``S``).
    """

    tick_env: np.ndarray
    tick_slot: np.ndarray
    tick_class: np.ndarray
    tick_positions: np.ndarray
    tick_present: np.ndarray
    decision: CrowdState


class CrowdTable:
    """The recorded crowd of every scenario, one table row per (scenario window, data frame).

    Built from the scenarios' :class:`ReplayWindow` objects (index ``i`` = the core's scenario index).

    Attributes:
        offsets: (num_scenarios,) int, table row of window row 0 of each scenario.
        rows: (num_scenarios,) int, window rows of each scenario.
        num_slots: K.
        agent: (G, K) int16 window column of each slot, -1 padding.
        agent_class: (G, K) int8, -1 padding.
        present: (G, K) bool.
        positions, velocities: (G, K, 2) float64, the window's values.
        step_delta: (G, K, 2), the window's ``step_delta`` (towards the next frame).
        present_both: (G, K) bool, present at the row and the next.
        appeared: (G, K) bool, present at the row and absent at the previous one.
        slot_of: (G, max_agents + 1) int8, the slot of a window column at a row (-1 if absent; the
            last column is all -1, the target of padding slots).
        agent_ids: (num_scenarios, max_agents) int64 recording ids of the window columns (-1 padding).
    """

    def __init__(self, windows: Sequence[ReplayWindow]) -> None:
        if not windows:
            raise ValueError("a crowd table needs at least one scenario window")
        rows = np.array([w.present.shape[0] for w in windows], dtype=np.int64)
        counts = [w.present.sum(1) for w in windows]
        K = max(1, int(max(int(c.max()) if c.size else 0 for c in counts)))
        if K > 127:
            raise ValueError(f"{K} agents present at one frame: the crowd table stores slots as int8 (at most 127)")
        max_agents = max(w.num_agents for w in windows)
        G = int(rows.sum())
        self.offsets = np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64)
        self.rows = rows
        self.num_slots = K
        self.max_agents = max_agents
        self.agent = np.full((G, K), -1, np.int16)
        self.agent_class = np.full((G, K), -1, np.int8)
        self.present = np.zeros((G, K), bool)
        self.positions = np.zeros((G, K, 2))
        self.velocities = np.zeros((G, K, 2))
        self.step_delta = np.zeros((G, K, 2))
        self.present_both = np.zeros((G, K), bool)
        self.appeared = np.zeros((G, K), bool)
        self.slot_of = np.full((G, max_agents + 1), -1, np.int8)
        self.agent_ids = np.full((len(windows), max_agents), -1, np.int64)
        for i, w in enumerate(windows):
            off = int(self.offsets[i])
            self.agent_ids[i, : w.num_agents] = w.agent_ids
            slot = np.cumsum(w.present, axis=1) - 1  # (W, M) slot of each present agent
            r, c = np.nonzero(w.present)
            s = slot[r, c]
            g = off + r
            self.slot_of[g, c] = s
            self.agent[g, s] = c
            self.agent_class[g, s] = w.agent_class[c]
            self.present[g, s] = True
            self.positions[g, s] = w.positions[r, c]
            self.velocities[g, s] = w.velocities[r, c]
            self.step_delta[g, s] = w.step_delta[r, c]
            self.present_both[g, s] = w.present_both[r, c]
            self.appeared[g, s] = (r > 0) & ~w.present[np.maximum(r - 1, 0), c]
        self.is_pedestrian = self.agent_class == int(AgentClass.PEDESTRIAN)

    @property
    def num_rows(self) -> int:
        return int(self.present.shape[0])

    def state(self, rows: np.ndarray, envs: np.ndarray | None = None) -> CrowdState:
        """The recorded crowd at table ``rows (n,)`` of ``envs (n,)`` (default ``0..n-1``; fresh arrays)."""
        n = len(rows)
        return CrowdState(
            row=np.asarray(rows, dtype=np.int64).copy(),
            agent=self.agent[rows].astype(np.int64),
            agent_class=self.agent_class[rows],
            positions=self.positions[rows],
            present=self.present[rows],
            velocities=self.velocities[rows],
            appeared=self.appeared[rows],
            env=np.arange(n) if envs is None else np.asarray(envs, dtype=np.int64).copy(),
            deviation=np.zeros(self.present[rows].shape),
        )

    def gather(self, rows: np.ndarray, agents: np.ndarray, values: str = "positions"):
        """Recorded values of window columns ``agents (n, ...)`` at table ``rows`` (broadcastable):
        ``(values (..., 2), present (...))``, 0 where absent. ``agents`` -1 = none."""
        cols = np.where(agents < 0, self.max_agents, agents)
        slot = self.slot_of[rows, cols].astype(np.int64)
        present = slot >= 0
        out = getattr(self, values)[rows, np.maximum(slot, 0)]
        out = np.where(present[..., None], out, 0.0)
        return out, present


class CrowdModel(ABC):
    """The crowd of N parallel episodes (see the module docstring for the interface).

    ``table`` is the recorded crowd (:class:`CrowdTable`); a model may deviate from it, but its slot
    layout (row = data frame of the episode's scenario, slot = a recorded agent) is the one the core
    and the forecasters use. ``spec`` is the core's :class:`~sharedspace_env.core.CoreSpec` (the ego's
    footprint ``ego_shape``/``ego_length``/``ego_width``/``ego_radius``, ``sim_dt``, ``data_dt``);
    ``options`` are the model's own parameters, checked against ``OPTIONS``.

    A reactive model keeps its agents' actual positions (e.g. an offset from the recording per
    window column), returns them from :meth:`decision_state` and :meth:`advance`, and its own record
    of them from :meth:`history`; every forecaster reads the model's states (``pcg_cached`` forecasts
    the rows whose history left the recording afresh, :meth:`deviated`).
    """

    #: the model's options (``config["pedestrians"] = {"type": name, **options}``), for validation
    OPTIONS: frozenset = frozenset()

    def __init__(self, table: CrowdTable, num_envs: int, substeps: int, spec=None, **options) -> None:
        unknown = sorted(set(options) - set(self.OPTIONS))
        if unknown:
            raise ValueError(f"unknown options {unknown} for pedestrians model {type(self).__name__}; "
                             f"valid: {sorted(self.OPTIONS)}")
        self.table = table
        self.num_envs = int(num_envs)
        self.substeps = int(substeps)
        self.spec = spec  # the core's CoreSpec (ego footprint, clocks, config), None in stand-alone use

    @abstractmethod
    def reset(self, envs: np.ndarray, scenarios: np.ndarray, start_rows: np.ndarray) -> None:
        """Start episodes in env slots ``envs (k,)`` on scenario indices ``scenarios (k,)`` at window
        rows ``start_rows (k,)`` (the decision frame where the ego takes over)."""

    @abstractmethod
    def decision_state(self, envs: np.ndarray | None = None) -> CrowdState:
        """The crowd at the current decision frame of ``envs (n,)`` (default all), fresh arrays."""

    @abstractmethod
    def advance(self, ego: EgoTrack) -> CrowdStep:
        """One decision step of all N episodes given the ego's track over its ``S`` ticks."""

    @abstractmethod
    def history(self, state: CrowdState, obs_len: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions ``(n, O, K, 2)`` m and presence ``(n, O, K)`` of ``state``'s slots over the last
        ``obs_len`` decision frames (oldest first, the state's own frame last), as the crowd was."""

    def recorded_future(self, state: CrowdState, horizon: int, envs: np.ndarray,
                        slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The recording's positions ``(R, H, 2)`` and presence ``(R, H)`` over the next ``horizon``
        data frames of the agents in slots ``slots (R,)`` of ``state``'s envs ``envs (R,)``."""
        agents = state.agent[envs, slots]  # (R,)
        rows = state.row[envs][:, None] + np.arange(1, horizon + 1)[None, :]  # (R, H)
        return self.table.gather(rows, agents[:, None])


class ReplayCrowd(CrowdModel):
    """The recorded crowd, as the single env replays it: linear interpolation between data frames;
    present at a tick only if present at both frames around it. Ignores the ego."""

    def __init__(self, table: CrowdTable, num_envs: int, substeps: int, spec=None, **options) -> None:
        super().__init__(table, num_envs, substeps, spec, **options)
        self._row = np.zeros(self.num_envs, dtype=np.int64)  # table row of each env's decision frame
        self._last = np.zeros(self.num_envs, dtype=np.int64)  # last row a step may reach (stays in the window)
        self._fractions = (np.arange(1, self.substeps) / self.substeps)[:, None, None]  # (S-1, 1, 1)

    def reset(self, envs, scenarios, start_rows) -> None:
        off = self.table.offsets[scenarios]
        self._row[envs] = off + start_rows
        self._last[envs] = off + self.table.rows[scenarios] - 1

    def decision_state(self, envs=None) -> CrowdState:
        rows = self._row if envs is None else self._row[envs]
        return self.table.state(rows, envs)

    def advance(self, ego: EgoTrack) -> CrowdStep:
        """The recorded step; agents out of ``ego.reach`` are left out of the ticks (their recorded
        positions decide it: a subclass that moves agents after this call passes ``reach=inf``)."""
        t = self.table
        g = self._row
        e, k = np.nonzero(t.present_both[g])  # present at both frames: present at the ticks between
        rows = g[e]
        start, delta = t.positions[rows, k], t.step_delta[rows, k]  # (P, 2) each
        if np.isfinite(ego.reach) and self.substeps > 1:
            # broad phase: an agent's ticks lie on the segment start .. start + delta, the ego's in the
            # box of its tick positions; an agent whose segment's box stays farther than reach is left out
            lo, hi = ego.positions[:-1].min(axis=0)[e], ego.positions[:-1].max(axis=0)[e]
            end = start + delta
            gap = np.maximum(np.maximum(np.minimum(start, end) - hi, lo - np.maximum(start, end)), 0.0)
            near = np.nonzero(gap[:, 0] * gap[:, 0] + gap[:, 1] * gap[:, 1] < ego.reach * ego.reach)[0]
            e, k, rows, start, delta = e[near], k[near], rows[near], start[near], delta[near]
        ticks = start[None] + self._fractions * delta[None]  # (S-1, P, 2)
        present = np.ones(ticks.shape[:2], bool)
        # a finished episode may be stepped once more before its reset: stay inside its window
        self._row = np.minimum(g + 1, self._last)
        return CrowdStep(e, k, t.agent_class[rows, k], ticks, present, t.state(self._row))

    def deviated(self, state) -> np.ndarray:
        """(n,) bool: never (the recording itself)."""
        return np.zeros(len(state.row), bool)

    def history(self, state, obs_len):
        rows = state.row[:, None] - np.arange(obs_len - 1, -1, -1)[None, :]  # (n, O)
        return self.table.gather(rows[:, :, None], state.agent[:, None, :])


class TableTracks:
    """:class:`~sharedspace_env.pedestrians.TrackSource` of a crowd table for a crowd model's env rows
    (each env's scenario window: table rows ``offset[env] + window row``)."""

    def __init__(self, table: CrowdTable, offset: np.ndarray, rows: np.ndarray) -> None:
        self.table, self.offset, self.rows = table, offset, rows  # (N,) arrays, updated in place at resets

    def gather(self, envs, cols, frames):
        e = np.broadcast_to(envs[..., None], frames.shape)
        c = np.broadcast_to(cols[..., None], frames.shape)
        ok = (frames >= 0) & (frames < self.rows[e]) & (c >= 0)
        g = self.offset[e] + np.where(ok, frames, 0)
        values, present = self.table.gather(g, np.where(ok, c, -1))
        return values, present & ok


class ReactiveCrowd(CrowdModel):
    """Pedestrians that react to the ego: a :class:`~sharedspace_env.pedestrians.PedestrianModel` (the
    single env's, the same functions) over every env and slot, tick by tick; cars and cyclists replayed.

    The model's state is per (env, window column); the decision states carry the actual positions,
    velocities (the recording's plus the change of the deviation since the previous data frame) and
    deviations, and :meth:`history` the actual positions of the last decision frames, exactly as the
    single env's :class:`~sharedspace_env.pedestrians.EpisodeCrowd` records them."""

    MODEL: str = ""  # the pedestrian model's name (sharedspace_env.pedestrians.PEDESTRIAN_MODELS)
    HISTORY = 6  # decision frames of actual positions kept per env (the forecasters read 6)

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if cls.MODEL:
            cls.OPTIONS = frozenset(PEDESTRIAN_MODELS[cls.MODEL].SCHEMA.names)

    def __init__(self, table: CrowdTable, num_envs: int, substeps: int, spec=None, **options) -> None:
        from .pedestrians import Footprint, RecordedCar

        super().__init__(table, num_envs, substeps, spec, **options)
        if spec is None:
            raise ValueError(f"pedestrians model {self.MODEL!r} needs the core's spec (the ego's outline, clocks)")
        N, M = self.num_envs, table.max_agents
        checked = PEDESTRIAN_MODELS[self.MODEL].SCHEMA.check(options)
        footprint = Footprint(spec.ego_shape, spec.ego_length, spec.ego_width, spec.ego_radius)
        self.model = PEDESTRIAN_MODELS[self.MODEL](checked, footprint, spec.pedestrian_radius, substeps, spec.data_dt,
                                                   N, M)
        self.data_dt = float(spec.data_dt)
        self._row = np.zeros(N, np.int64)
        self._last = np.zeros(N, np.int64)
        self._offset = np.zeros(N, np.int64)
        self._rows = np.ones(N, np.int64)
        self.tracks = TableTracks(table, self._offset, self._rows)
        tracks = [spec.scenarios[int(i)].track for i in spec.scenarios.ids]  # the core's scenario order
        self._tracks = tracks
        L = max(len(t) for t in tracks)
        self.car = RecordedCar(np.zeros((N, L, 2)), np.zeros((N, L)), np.ones(N, np.int64))
        self._offset_dev = np.zeros((N, M + 1, 2))  # deviation at the current decision frame, per column
        hist = self.HISTORY
        self._hist_pos = np.zeros((N, hist, M + 1, 2))  # actual positions at decision frames, window row % hist
        self._hist_row = np.full((N, hist), -1, np.int64)  # the window row each slot holds (-1: none)
        self._hist_moved = np.zeros((N, hist), bool)  # an agent was off its recording at that row

    def reset(self, envs, scenarios, start_rows) -> None:
        from .pedestrians import held_headings

        t = self.table
        off = t.offsets[scenarios]
        self._offset[envs] = off
        self._rows[envs] = t.rows[scenarios]
        self._row[envs] = off + start_rows
        self._last[envs] = off + t.rows[scenarios] - 1
        self.model.reset(envs)
        self._offset_dev[envs] = 0.0
        self._hist_row[envs] = -1
        self._hist_moved[envs] = False
        L = self.car.track.shape[1]
        for e, k, start in zip(np.asarray(envs).tolist(), np.asarray(scenarios).tolist(),  # per reset: its car
                               np.asarray(start_rows).tolist(), strict=True):
            track = self._tracks[k]
            self.car.track[e, : len(track)] = track
            self.car.track[e, len(track):] = track[-1]
            self.car.heading[e] = np.pad(held_headings(track, int(start)), (0, L - len(track)), mode="edge")
            self.car.length[e] = len(track)

    def decision_state(self, envs=None) -> CrowdState:
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs)
        st = self.table.state(self._row[envs], envs)
        cols = np.where(st.agent >= 0, st.agent, self.table.max_agents)
        dev = np.where(st.present[..., None], self._offset_dev[envs[:, None], cols], 0.0)
        st.positions = st.positions + dev
        st.deviation = np.hypot(dev[..., 0], dev[..., 1])
        return st

    def advance(self, ego: EgoTrack) -> CrowdStep:
        from .pedestrians import EgoState, TickBatch

        t, S, N = self.table, self.substeps, self.num_envs
        g = self._row
        g1 = np.minimum(g + 1, self._last)  # a finished episode may be stepped once more: stay in its window
        envs = np.arange(N)
        window = g - self._offset
        e, k = np.nonzero(t.present_both[g])
        ticks = np.empty((S - 1, len(e), 2))
        pos = None
        for tick in range(1, S + 1):
            if tick < S:
                rows, moving = g, t.present_both[g]
                recorded = t.positions[g] + (tick / S) * t.step_delta[g]
                velocity = t.step_delta[g] / self.data_dt
            else:
                rows = g1
                moving = t.present[g1] & ~t.appeared[g1]
                recorded = t.positions[g1]
                velocity = t.gather(g[:, None], t.agent[g1].astype(np.int64), "step_delta")[0] / self.data_dt
            heading = ego.headings[tick - 1]
            state = EgoState(ego.positions[tick - 1], heading,
                             ego.speeds[tick - 1][:, None] * np.stack([np.cos(heading), np.sin(heading)], -1))
            batch = TickBatch(envs, t.agent[rows].astype(np.int64), moving, t.is_pedestrian[rows],
                              window * S + tick - 1, recorded, velocity, state, self.car)
            pos = self.model.tick(batch, self.tracks)
            if tick < S:
                ticks[tick - 1] = pos[e, k]
        self._row = g1
        decision = t.state(g1, envs)
        cols = np.where(decision.agent >= 0, decision.agent, t.max_agents)
        offset = pos - t.positions[g1]
        before = np.where(decision.appeared[..., None], 0.0, self._offset_dev[envs[:, None], cols])
        present = decision.present[..., None]
        decision.positions = np.where(present, pos, 0.0)
        decision.velocities = np.where(present, t.velocities[g1] + (offset - before) / self.data_dt, 0.0)
        offset = np.where(present, offset, 0.0)
        decision.deviation = np.hypot(offset[..., 0], offset[..., 1])
        self._offset_dev[envs[:, None], cols] = np.where(present, offset, self._offset_dev[envs[:, None], cols])
        self._offset_dev[:, t.max_agents] = 0.0
        # the decision frame's actual positions, for the history
        w1 = g1 - self._offset
        slot = w1 % self.HISTORY
        self._hist_pos[envs, slot] = 0.0
        self._hist_pos[envs[:, None], slot[:, None], cols] = decision.positions
        self._hist_row[envs, slot] = w1
        self._hist_moved[envs, slot] = (decision.deviation > 0).any(1)
        return CrowdStep(e, k, t.agent_class[g[e], k], ticks, np.ones(ticks.shape[:2], bool), decision)

    def history(self, state, obs_len):
        if obs_len > self.HISTORY:
            raise ValueError(f"the crowd keeps {self.HISTORY} decision frames of history, {obs_len} were asked")
        back = np.arange(obs_len - 1, -1, -1)[None, :]  # oldest first
        rows = state.row[:, None] - back  # (n, O) table rows
        pos, present = self.table.gather(rows[:, :, None], state.agent[:, None, :])
        e = state.env
        w = rows - self._offset[e][:, None]  # window rows
        slot = w % self.HISTORY
        written = self._hist_row[e[:, None], slot] == w  # (n, O): a decision frame the crowd has been at
        cols = np.where(state.agent >= 0, state.agent, self.table.max_agents)
        actual = self._hist_pos[e[:, None, None], slot[:, :, None], cols[:, None, :]]
        pos = np.where((written[:, :, None] & present)[..., None], actual, pos)
        return pos, present

    def deviated(self, state) -> np.ndarray:
        """(n,) bool: an agent of the env was off its recording at one of the last 6 decision frames."""
        e = state.env
        w = (state.row - self._offset[e])[:, None] - np.arange(self.HISTORY)[None, :]
        slot = w % self.HISTORY
        return ((self._hist_row[e[:, None], slot] == w) & self._hist_moved[e[:, None], slot]).any(1)


class YieldingCrowd(ReactiveCrowd):
    """``config["pedestrians"] = "yield"``: pedestrians keep their recorded path and yield to the ego."""

    MODEL = "yield"


class SocialForceCrowd(ReactiveCrowd):
    """``config["pedestrians"] = "social_force"``: pedestrians pushed away from the ego by a social force."""

    MODEL = "social_force"


#: registry of crowd models: config["pedestrians"] (a name, or {"type": name, **options}) ->
#: class(table, num_envs, substeps, spec, **options)
CROWD_MODELS: dict[str, type[CrowdModel]] = {"replay": ReplayCrowd, "yield": YieldingCrowd,
                                            "social_force": SocialForceCrowd}
