"""Collision accounting and the in-loop forecast scores, on constructed scenes with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from predictor.data import AgentClass, Recording
from predictor.data.synthetic import SceneBuilder
from sharedspace_env.env import HUMAN_REPLAY_CONFIG, PAPER_CONFIG, SharedSpaceEnv
from sharedspace_env.metrics import EpisodeRecord, summarize
from sharedspace_env.scoring import FORECAST_MISS_DISTANCE, SIGMA_MASS, ForecastLog

COLLIDE = {**HUMAN_REPLAY_CONFIG, "pedestrian_overlap": "collision"}


def make_env(rec, rules: dict, **config) -> SharedSpaceEnv:
    base = {"recording": rec, "scenario_protocol": "all", "split": "all", "forecaster": "none"}
    return SharedSpaceEnv(config={**rules, **base, **config})


def car_scene(extra=(), frames: int = 31) -> SceneBuilder:
    """The recorded car drives along +x at 2 m/s (x = frame number, the ego takes over at x = 5)."""
    b = SceneBuilder(frames)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -8.0), (0.0, 0.0))
    b.add((40.0, 8.0), (0.0, 0.0))
    for args, kwargs in extra:
        b.add(*args, **kwargs)
    return b


def run(env, action, steps: int = 200):
    obs, info = env.reset(seed=0, options={"scenario_id": 0})
    infos = [info]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        infos.append(info)
        if terminated or truncated:
            return infos
    raise AssertionError("the episode did not end")


def recording(positions: np.ndarray, classes) -> Recording:
    """A recording from ``positions (T, N, 2)`` (NaN = absent) at 2 Hz."""
    present = ~np.isnan(positions[..., 0])
    return Recording.from_arrays(np.nan_to_num(positions), present, list(classes), dt=0.5,
                                 agent_ids=np.arange(1, positions.shape[1] + 1))


# ---------------------------------------------------------------------------------------------- collision accounting
def test_a_pedestrian_who_appears_on_the_car_is_an_unavoidable_collision():
    env = make_env(car_scene([(((9.0, 0.0), (0.0, 0.0)), {"first": 9})]).build(), COLLIDE)
    last = run(env, [0, 0])[-1]
    assert last["collision"] and last["collision_appeared"] and last["collision_unavoidable"]
    assert not last["collision_standing"]  # the car drove at 2 m/s
    s = summarize([EpisodeRecord.from_infos(run(env, [0, 0]), 0.5)])
    assert (s["collisions_appeared"], s["collisions_unavoidable"], s["collisions_avoidable"]) == (1, 1, 0)


def test_a_pedestrian_walking_into_a_stopped_car_is_an_unavoidable_collision():
    env = make_env(car_scene([(((5.0, -6.0), (0.0, 1.2)), {})]).build(), PAPER_CONFIG)
    infos = run(env, [env.action_type.speed_action(0.0), 0.0])
    last = infos[-1]
    assert last["collision"] and last["collision_standing"] and last["collision_unavoidable"]
    assert not last["collision_appeared"] and last["distance_travelled"] == 0.0
    assert not any(i["collision_unavoidable"] for i in infos[:-1])


def test_driving_into_a_standing_pedestrian_is_avoidable():
    env = make_env(car_scene([(((10.0, 0.0), (0.0, 0.0)), {})]).build(), COLLIDE)
    infos = run(env, [0, 0])
    last = infos[-1]
    assert last["collision"] and not (last["collision_appeared"] or last["collision_standing"]
                                      or last["collision_unavoidable"])
    s = summarize([EpisodeRecord.from_infos(infos, 0.5)])
    assert (s["collision"]["count"], s["collisions_unavoidable"], s["collisions_avoidable"]) == (1, 0, 1)


def test_a_car_braking_into_a_pedestrian_is_not_standing_though_it_stops_in_that_step():
    # the bicycle brakes at 5 m/s^2 from 2 m/s: 1.5, 1.0, 0.5, 0, 0 m/s after the ticks of the first step,
    # its front (x + 2.25) reaches the pedestrian's disc (x = 8 - 0.3) at the 4th tick, at 0 m/s
    rules = {"action": {"type": "ContinuousAction", "acceleration_range": (-5.0, 5.0)}}
    env = make_env(car_scene([(((8.0, 0.0), (0.0, 0.0)), {})]).build(), rules)
    infos = run(env, [-1.0, 0.0])
    last = infos[-1]
    assert last["collision"] and last["step"] == 1 and last["speed"] == 0.0
    assert not last["collision_standing"] and not last["collision_unavoidable"]
    # the old rule (the speed at the episode's end) would call it standing; infos without the flag fall back to it
    legacy = [{k: v for k, v in i.items() if k not in ("collision_standing", "collision_unavoidable")} for i in infos]
    assert EpisodeRecord.from_infos(legacy, 0.5).collision_standing
    assert not EpisodeRecord.from_infos(infos, 0.5).collision_standing


# ---------------------------------------------------------------------------------------------- forecast scores
def stopping_walker():
    """A pedestrian walking along +x at 1 m/s that stops at frame 12 (x = 6), beside the car's line."""
    T = 31
    pos = np.full((T, 4, 2), np.nan)
    f = np.arange(T)
    pos[:, 0] = np.stack([2.0 * 0.5 * f, np.zeros(T)], -1)  # the car, x = frame
    pos[:, 1] = (-40.0, -30.0)  # far away: the walker is the ego's nearest pedestrian throughout
    pos[:, 2] = (80.0, 30.0)
    pos[:, 3] = np.stack([np.minimum(0.5 * f, 6.0) + 4.0, np.full(T, 3.0)], -1)
    return recording(pos, [AgentClass.VEHICLE, AgentClass.PEDESTRIAN, AgentClass.PEDESTRIAN, AgentClass.PEDESTRIAN])


def reference_scores(x_of_frame, first_row: int, last_row: int, sigma: float | None = None):
    """The walker's forecast scores by hand: constant velocity from the backward difference at each
    decision row, against where it was, frames up to ``last_row``."""
    ades, fdes, nll, inside = [], [], [], {1: 0, 2: 0, 3: 0}
    for r in range(first_row, last_row):
        v = x_of_frame(r) - x_of_frame(r - 1)
        errs = [abs(x_of_frame(r) + v * h - x_of_frame(r + h)) for h in range(1, 7) if r + h <= last_row]
        if errs:
            ades.append(sum(errs) / len(errs))
        if r + 6 <= last_row:
            fdes.append(errs[-1])
        for e in errs:
            if sigma is not None:
                m2 = (e / sigma) ** 2
                nll.append(0.5 * m2 + 0.5 * math.log(sigma ** 4) + math.log(2 * math.pi))
                for k in inside:
                    inside[k] += m2 <= k * k
    n = sum(len([h for h in range(1, 7) if r + h <= last_row]) for r in range(first_row, last_row))
    return ades, fdes, nll, {str(k): v / n for k, v in inside.items()}


def walker_x(frame: int) -> float:
    return min(0.5 * frame, 6.0) + 4.0


def test_ground_truth_forecasts_score_zero_and_only_reached_frames_count():
    env = make_env(stopping_walker(), HUMAN_REPLAY_CONFIG, forecaster="ground_truth",
                   observation={"max_pedestrians": 1, "sensor_range": 50.0})
    infos = run(env, [0, 0])
    assert all("forecast_scores" not in i for i in infos[:-1])  # scored after the fact, at the episode's end
    s = infos[-1]["forecast_scores"]
    ades, fdes, _, _ = reference_scores(walker_x, 5, env.data_row)
    assert (s["forecasts"], s["fde_forecasts"]) == (len(ades), len(fdes)) and len(fdes) < len(ades)
    assert s["ade"] == 0.0 and s["fde"] == 0.0 and s["nll"] is None and s["coverage"] is None
    assert s["points"] == sum(min(6, env.data_row - r) for r in range(5, env.data_row))


def test_constant_velocity_forecasts_of_a_pedestrian_who_stops_score_their_known_error():
    env = make_env(stopping_walker(), HUMAN_REPLAY_CONFIG, forecaster="constant_velocity",
                   observation={"max_pedestrians": 1, "sensor_range": 50.0})
    infos = run(env, [0, 0])
    s = infos[-1]["forecast_scores"]
    # the walker is the one pedestrian observed at every decision of this episode
    ades, fdes, _, _ = reference_scores(walker_x, 5, env.data_row)
    assert s["forecasts"] == len(ades) and s["fde_forecasts"] == len(fdes)
    assert s["ade"] == pytest.approx(np.mean(ades)) and s["fde"] == pytest.approx(np.mean(fdes))
    assert s["ade"] > 0.1  # it stopped: the forecasts made just before were wrong


class ConstantVelocityGaussian:
    """A stand-in predictor with PCG's interface: constant velocity, covariance sigma^2 I at every step."""

    obs_len, pred_len = 6, 6

    def __init__(self, sigma: float) -> None:
        self.sigma = sigma

    def predict(self, positions, present, classes, targets):
        p = positions[:, -1]
        v = positions[:, -1] - positions[:, -2]
        mean = p[:, :, None, :] + v[:, :, None, :] * np.arange(1, 7)[None, None, :, None]
        cov = np.broadcast_to(self.sigma ** 2 * np.eye(2), mean.shape[:3] + (2, 2)).copy()
        return mean, cov


def test_nll_and_coverage_of_forecasts_with_covariances():
    sigma = 0.5
    env = make_env(stopping_walker(), HUMAN_REPLAY_CONFIG,
                   forecaster={"type": "pcg", "predictor": ConstantVelocityGaussian(sigma)},
                   observation={"max_pedestrians": 1, "sensor_range": 50.0})
    s = run(env, [0, 0])[-1]["forecast_scores"]
    ades, _, nll, coverage = reference_scores(walker_x, 5, env.data_row, sigma)
    assert s["ade"] == pytest.approx(np.mean(ades)) and s["covariance_points"] == len(nll)
    assert s["nll"] == pytest.approx(np.mean(nll))
    assert s["coverage"] == pytest.approx(coverage) and s["coverage"]["3"] < 1.0


def test_forecast_log_scores_by_hand():
    log = ForecastLog(horizon=2)
    positions = np.zeros((6, 2, 2))
    positions[:, 0, 0] = np.arange(6)  # agent 0 at x = row
    present = np.ones((6, 2), bool)
    present[3:, 1] = False  # agent 1 leaves after row 2
    log.add(1, np.array([0, 1]), np.array([[[2.0, 0.0], [3.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]]]),
            np.broadcast_to(np.eye(2), (2, 2, 2, 2)))
    s = log.scores(positions, present, last_row=3)
    # agent 0: errors 0 (row 2) and 1 (row 3); agent 1: error 0 at row 2, absent at row 3
    assert s["forecasts"] == 2 and s["ade"] == pytest.approx((0.5 + 0.0) / 2)
    assert s["fde_forecasts"] == 1 and s["fde"] == 1.0 and s["covariance_points"] == 3
    assert s["nll"] == pytest.approx(np.mean([math.log(2 * math.pi), 0.5 + math.log(2 * math.pi),
                                              math.log(2 * math.pi)]))
    assert s["coverage"] == {"1": 1.0, "2": 1.0, "3": 1.0}
    assert log.scores(positions, present, last_row=1)["forecasts"] == 0  # nothing reached yet
    assert abs(SIGMA_MASS[1] - 0.3935) < 1e-4 and abs(SIGMA_MASS[3] - 0.9889) < 1e-4


def sudden_step_scene() -> Recording:
    """A pedestrian stands 2.5 m beside the car's line at x = 12, then steps onto it between frames 11 and 12."""
    T = 31
    pos = np.full((T, 4, 2), np.nan)
    f = np.arange(T)
    pos[:, 0] = np.stack([1.0 * f, np.zeros(T)], -1)
    pos[:, 1] = (-5.0, -8.0)
    pos[:, 2] = (40.0, 8.0)
    pos[:, 3] = np.where((f >= 12)[:, None], [12.0, 0.0], [12.0, -2.5])
    return recording(pos, [AgentClass.VEHICLE, AgentClass.PEDESTRIAN, AgentClass.PEDESTRIAN, AgentClass.PEDESTRIAN])


def test_a_collision_after_a_forecast_that_missed_the_pedestrian_is_flagged():
    env = make_env(sudden_step_scene(), COLLIDE, forecaster="constant_velocity")
    infos = run(env, [0, 0])
    last = infos[-1]
    cf = last["collision_forecast"]
    assert last["collision"] and cf["observed"] == 1 and cf["missed"] and cf["error"] > FORECAST_MISS_DISTANCE
    assert summarize([EpisodeRecord.from_infos(infos, 0.5)])["collisions_missed_forecast"] == 1


def test_a_collision_with_a_pedestrian_forecast_where_it_was_is_not_missed():
    env = make_env(car_scene([(((10.0, 0.0), (0.0, 0.0)), {})]).build(), COLLIDE, forecaster="constant_velocity")
    last = run(env, [0, 0])[-1]
    cf = last["collision_forecast"]
    assert last["collision"] and cf == {"observed": 1, "error": 0.0, "missed": False}
    # without a forecaster nothing was forecast, and nothing counts as missed
    last = run(make_env(car_scene([(((10.0, 0.0), (0.0, 0.0)), {})]).build(), COLLIDE), [0, 0])[-1]
    assert last["collision_forecast"] == {"observed": 0, "error": math.inf, "missed": False}


def _reference_observe(log, envs, decisions, positions, present) -> None:
    """BatchForecastLog.observe as first written, every sum by np.add.at (the exact reference)."""
    h = decisions[:, None] - log.decision[envs]
    live = (log.decision[envs] >= 0) & (h >= 1) & (h <= log.H)
    i, b, p = np.nonzero(live[:, :, None] & (log.col[envs] >= 0))
    if not len(i):
        return
    e, c = envs[i], log.col[envs[i], b, p]
    there = present[i, c]
    i, b, p, e, c = i[there], b[there], p[there], e[there], c[there]
    step = h[i, b] - 1
    d = log.mean[e, b, p, step] - positions[i, c]
    err = np.hypot(d[:, 0], d[:, 1])
    np.add.at(log.err, (e, b, p), err)
    np.add.at(log.count, (e, b, p), 1)
    np.add.at(log.points, e, 1)
    last = step == log.H - 1
    np.add.at(log.fde, e[last], err[last])
    np.add.at(log.fde_forecasts, e[last], 1)
    if log.cov is not None:
        cv = log.cov[e, b, p, step]
        a, bb, cc = cv[:, 0, 0], cv[:, 0, 1], cv[:, 1, 1]
        det = np.maximum(a * cc - bb * bb, 1e-12)
        x, y = -d[:, 0], -d[:, 1]
        m2 = (cc * x ** 2 - 2 * bb * x * y + a * y ** 2) / det
        np.add.at(log.nll, e, 0.5 * m2 + 0.5 * np.log(det) + math.log(2 * math.pi))
        for j, k in enumerate(SIGMA_MASS):
            np.add.at(log.inside[:, j], e, m2 <= k * k)


@pytest.mark.parametrize("covariance", [False, True])
def test_batch_forecast_log_sums_are_bitwise_those_of_np_add_at_and_slot_by_slot_closing(covariance):
    import copy

    from sharedspace_env.scoring import BatchForecastLog

    rng = np.random.default_rng(3)
    N, H, P, M = 5, 4, 6, 9
    log = BatchForecastLog(N, H, P, M, covariance)
    ref = copy.deepcopy(log)
    for t in range(40):
        envs = np.sort(rng.choice(N, int(rng.integers(1, N + 1)), replace=False))  # the envs at a decision
        decisions = np.full(len(envs), t)
        positions = rng.normal(size=(len(envs), M + 1, 2)) * 3
        present = rng.random((len(envs), M + 1)) < 0.7
        log.observe(envs, decisions, positions, present)
        _reference_observe(ref, envs, decisions, positions, present)
        for name in ("err", "count", "points", "fde", "fde_forecasts", "nll", "inside"):
            assert np.array_equal(getattr(log, name), getattr(ref, name)), (t, name)
        rows = [(j, r) for j in range(len(envs)) for r in range(min(P, 1 + t // 8)) if rng.random() < 0.6]  # more later
        row_env = np.array([j for j, _ in rows], np.int64)
        row_out = np.array([r for _, r in rows], np.int64)
        cols = rng.integers(0, M, len(rows))
        mean = rng.normal(size=(len(rows), H, 2)) * 3
        a = rng.random((len(rows), H, 2, 2))
        cov = a @ np.swapaxes(a, -1, -2) + 0.1 * np.eye(2)
        start = rng.normal(size=(len(rows), 2))
        for target in (log, ref):
            target.add(envs, decisions, row_env, row_out, cols, mean, cov, start)
        if t % 9 == 8:  # episodes end: their forecasts closed, as the first version did slot by slot
            ended = np.sort(rng.choice(N, 2, replace=False))
            log.scores(ended)
            for b in range(H):
                held = ref.decision[ended, b] >= 0
                if held.any():
                    ref._finalise(ended[held], np.full(int(held.sum()), b))
                ref.decision[ended[held], b] = -1
            for name in ("ade", "forecasts", "decision"):
                assert np.array_equal(getattr(log, name), getattr(ref, name)), (t, name)
            log.reset(ended)
            ref.reset(ended)
    assert log.points.sum() > 50 and log.fde_forecasts.sum() > 5 and log.forecasts.sum() > 5
