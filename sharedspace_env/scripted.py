"""Batched crowd rollouts around a scripted ego: what a pedestrian model does in many scenarios at once.

Two egos whose motion does not depend on the crowd: ``"stopped"`` stands at its take-over position
from the first decision on (``agents.policy.StoppedPolicy`` under the paper's unicycle), and
``"recorded"`` drives the recorded car exactly (the human-driver reference, ``action "Replay"``). The
rollout runs the pedestrian model of :mod:`sharedspace_env.pedestrians` over every scenario of a split
in one batch (env rows = scenarios, slots = every column of the scenario's replay window) with the
single env's clock, collision rule and episode end, and measures per scenario:

- ``collision``: a pedestrian overlapped the ego at a simulation tick (with the stopped ego: walked
  into it), which ends a ``"stopped"`` episode as in the env (``pedestrian_overlap = "collision"``);
  the ``"recorded"`` ego follows the human-replay rule (an overlap is an intrusion);
- the realism figures of ``info["pedestrians"]``: mean and max deviation (m) of the present
  pedestrians from the recording over the decision states, the share of pedestrians that deviated
  more than :data:`~sharedspace_env.pedestrians.DEVIATED`;
- ``intrusion_states``: decision states with a pedestrian closer than ``discomfort_distance``.

It is the fitting and checking tool of the pedestrian models' defaults
(``python -m studies.driving.fit_pedestrians``); the env itself gives the same numbers episode by
episode (``tests/test_env_pedestrians.py`` checks it on HBS validation scenarios).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .forecasters import FORECAST_HORIZON
from .pedestrians import DEVIATED, EgoState, PedestrianModel, RecordedCar, TickBatch
from .replay import ReplayWindow
from .scenarios import HISTORY_FRAMES

#: the scripted egos
EGOS = ("stopped", "recorded")


class StackedTracks:
    """:class:`~sharedspace_env.pedestrians.TrackSource` of many episodes' replay windows, padded into
    ``(N, W, M, ...)`` arrays (env row ``n`` = window ``n``)."""

    def __init__(self, windows: list[ReplayWindow]) -> None:
        N = len(windows)
        W = max(w.present.shape[0] for w in windows)
        M = max(max(w.num_agents for w in windows), 1)
        self.positions = np.zeros((N, W, M, 2))
        self.velocities = np.zeros((N, W, M, 2))
        self.step_delta = np.zeros((N, W, M, 2))
        self.present = np.zeros((N, W, M), bool)
        self.present_both = np.zeros((N, W, M), bool)
        self.is_pedestrian = np.zeros((N, M), bool)
        self.columns = np.full((N, M), -1, np.int64)
        for i, w in enumerate(windows):
            rows, m = w.present.shape
            self.positions[i, :rows, :m] = w.positions
            self.velocities[i, :rows, :m] = w.velocities
            self.step_delta[i, :rows, :m] = w.step_delta
            self.present[i, :rows, :m] = w.present
            self.present_both[i, :rows, :m] = w.present_both
            self.is_pedestrian[i, :m] = w.is_pedestrian
            self.columns[i, :m] = np.arange(m)

    def gather(self, envs, cols, frames):
        N, W, M = self.present.shape
        e = np.broadcast_to(envs[..., None], frames.shape) if envs.ndim < frames.ndim else envs
        c = np.broadcast_to(cols[..., None], frames.shape)
        ok = (frames >= 0) & (frames < W) & (c >= 0)
        f, cc = np.where(ok, frames, 0), np.where(ok, c, 0)
        present = ok & self.present[e, f, cc]
        return np.where(present[..., None], self.positions[e, f, cc], 0.0), present


@dataclass
class RolloutResult:
    """Per scenario (arrays ``(N,)``): ``scenario_ids``, ``collision``, ``mean_deviation`` and
    ``max_deviation`` m, ``deviated_share``, ``intrusion_states``, ``decision_states``."""

    scenario_ids: np.ndarray
    collision: np.ndarray
    mean_deviation: np.ndarray
    max_deviation: np.ndarray
    deviated_share: np.ndarray
    intrusion_states: np.ndarray
    decision_states: np.ndarray

    def summary(self) -> dict:
        """Collisions (count of scenarios), and the per-scenario figures averaged over scenarios."""
        return {
            "scenarios": int(len(self.scenario_ids)),
            "collisions": int(self.collision.sum()),
            "mean_deviation": float(self.mean_deviation.mean()),
            "max_deviation": float(self.max_deviation.max()),
            "deviated_share": float(self.deviated_share.mean()),
            "intrusion_states": int(self.intrusion_states.sum()),
        }


def scripted_rollout(env, model: PedestrianModel, scenario_ids, ego: str) -> RolloutResult:
    """Roll the crowd of ``scenario_ids`` of the single env ``env`` (its config: ego outline, radii, goal,
    clock) out under ``model`` around the scripted ``ego`` ("stopped" or "recorded"), all at once."""
    if ego not in EGOS:
        raise ValueError(f"ego {ego!r}: expected one of {', '.join(EGOS)}")
    base = env.unwrapped
    cfg = base.config
    base.reset(seed=0)  # loads the scenarios
    scenarios = [base.scenarios[int(s)] for s in scenario_ids]
    windows = [ReplayWindow.build(base.dataset.scenes[sc.scene_index], sc, FORECAST_HORIZON) for sc in scenarios]
    tracks = StackedTracks(windows)
    N, W, M = tracks.present.shape
    S = cfg["simulation_frequency"] // cfg["policy_frequency"]
    dt = float(base.data_dt)
    if model.num_envs != N or model.num_agents != M:
        model.num_envs = N
        model.resize(M)
    model.reset()
    start = HISTORY_FRAMES - 1
    max_steps = np.array([sc.steps_from(start) for sc in scenarios])
    L = max(len(sc.track) for sc in scenarios)
    car = np.zeros((N, L, 2))
    length = np.array([len(sc.track) for sc in scenarios])
    for i, sc in enumerate(scenarios):
        car[i, : len(sc.track)] = sc.track
        car[i, len(sc.track):] = sc.track[-1]
    goal = car[np.arange(N), length - 1]
    states = [sc.start_state(dt, start) for sc in scenarios]
    position = np.array([s[0] for s in states])
    heading = np.array([s[1] for s in states])
    footprint, r_p = model.footprint, model.pedestrian_radius
    collide = ego == "stopped"  # the stopped car is run under the paper's rules, the recorded one as the human replay

    active = np.ones(N, bool)
    collision = np.zeros(N, bool)
    dev_sum, dev_count, dev_max = np.zeros(N), np.zeros(N), np.zeros(N)
    seen, peak = np.zeros((N, M), bool), np.zeros((N, M))
    intrusions, decisions = np.zeros(N, np.int64), np.zeros(N, np.int64)
    envs, cols = np.arange(N), tracks.columns
    recorded_car = RecordedCar.from_tracks([sc.track for sc in scenarios], [start] * N)
    is_ped = tracks.is_pedestrian
    n_idx = np.arange(N)

    def decision_state(row, pos, rec, live):
        present = tracks.present[:, row] & is_ped & live[:, None]
        dev = np.where(present, np.hypot(*(pos - rec).transpose(2, 0, 1)), 0.0)
        dev_sum[:] += dev.sum(1)
        dev_count[:] += present.sum(1)
        np.maximum(dev_max, dev.max(1), out=dev_max)
        seen[:] |= present
        np.maximum(peak, dev, out=peak)
        d = footprint.distance(pos - position[:, None, :], heading[:, None]) - r_p
        near = np.where(present, d, np.inf).min(1) < cfg["discomfort_distance"]
        intrusions[:] += near & live
        decisions[:] += live

    decision_state(start, tracks.positions[:, start], tracks.positions[:, start], active)
    step = 0
    while active.any():
        row = start + step
        live = active.copy()
        for k in range(1, S + 1):
            t = step * S + k  # ticks since the take-over
            if ego == "recorded":  # sharedspace_env.ego.ReplayEgo
                seg = start + (t - 1) // S
                r, frac = start + t // S, (t % S) / S
                ended = seg + 1 >= length
                p_r, p_n = car[n_idx, np.minimum(r, L - 1)], car[n_idx, np.minimum(r + 1, L - 1)]
                interp = p_r + frac * (p_n - p_r) if frac else p_r
                d = car[n_idx, np.minimum(seg + 1, L - 1)] - car[n_idx, np.minimum(seg, L - 1)]
                speed = np.where(ended, 0.0, np.hypot(d[:, 0], d[:, 1]) / dt)
                position = np.where(ended[:, None], goal, interp)
                heading = np.where(~ended & (speed > 0), np.arctan2(d[:, 1], d[:, 0]), heading)
            else:
                speed = np.zeros(N)
            velocity = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
            if k < S:
                moving = tracks.present_both[:, row]
                recorded = tracks.positions[:, row] + (k / S) * tracks.step_delta[:, row]
                there = moving
            else:
                there = tracks.present[:, row + 1]
                moving = there & tracks.present[:, row]
                recorded = tracks.positions[:, row + 1]
            batch = TickBatch(envs, cols, moving & live[:, None], is_ped, np.full(N, row * S + k - 1), recorded,
                              tracks.step_delta[:, row] / dt, EgoState(position, heading, velocity), recorded_car)
            pos = model.tick(batch, tracks)
            if collide:
                d = footprint.distance(pos - position[:, None, :], heading[:, None]) - r_p
                hit = (np.where(there & is_ped, d, np.inf) < 0).any(1) & live
                collision |= hit
        decision_state(row + 1, pos, recorded, live)
        step += 1
        over = (step >= max_steps) | (collide & collision)
        if not collide:
            over |= np.hypot(*(goal - position).T) <= cfg["goal_radius"] - cfg["goal_margin"]
        active &= ~over
    n_seen = seen.sum(1)
    share = np.where(n_seen > 0, (seen & (peak > DEVIATED)).sum(1) / np.maximum(n_seen, 1), 0.0)
    return RolloutResult(np.asarray(scenario_ids), collision, dev_sum / np.maximum(dev_count, 1), dev_max, share,
                         intrusions, decisions)
