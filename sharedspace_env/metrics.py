"""The benchmark's metrics over a set of episodes, with 95% Clopper-Pearson intervals for the rates.

Definitions (they reproduce the published human-driver table exactly, see ``sharedspace_env.human``):

- an episode's *decision states* are the state at reset and the state after every step except the
  last (the states at which an action was chosen); an episode of ``e`` steps has ``e`` of them;
- success / collision / vehicle-collision / out-of-bounds / timeout rates: fraction of episodes;
- navigation time (successful episodes): ``dt * (e - 1)``, the time of the decision that reached
  the goal, i.e. the clock starts after the first step (the published benchmark's convention);
- path length (successful episodes): metres driven from the start to the goal-reaching state;
- intrusion ratio: per episode, percent of decision states whose surface distance to the nearest
  pedestrian is below the discomfort distance (1 m); reported as mean ± population std;
- minimum distance during intrusions / speed at those moments: the nearest-pedestrian surface
  distance and the ego speed at every intrusion state, pooled over all episodes (mean ± std);
- speed at collision (diagnostic, not in the published table): the ego's speed when a pedestrian
  collision ends the episode, and how many collisions happen while reversing faster than
  :data:`STANDING_SPEED`;
- collision accounting (beside the published total): a pedestrian collision is *unavoidable* when
  (a) every pedestrian in the first contact was absent from the recording at the decision that
  chose the step's action: it appears at the step's end frame already overlapping the ego, so no
  action chosen with it in view exists (``collisions_appeared``), or (b) the ego stood still: below
  :data:`STANDING_SPEED` at every simulation tick of the contact step up to the contact, so the
  pedestrian walked into it (``collisions_standing``; the replayed pedestrians do not react to a
  standing car). Every other collision is *avoidable* (``collisions_avoidable``);
- collisions after a missed forecast: the forecast of the contact step's decision put every
  colliding pedestrian more than 0.5 m from where it was at the contact, or forecast none of them
  (``sharedspace_env.scoring``); counted only when a forecaster ran;
- pedestrian realism (``info["pedestrians"]``): per episode the mean and the max deviation (m) of the
  present pedestrians from their recording over the decision states and the share of pedestrians
  that deviated more than 0.1 m; reported as the mean over episodes (the max: over episodes);
- in-loop forecast scores (``info["forecast_scores"]``): ADE / FDE (m), NLL (nats) and the 1/2/3-sigma
  coverage of every forecast the policy saw, pooled over the episodes' forecasts (ADE, weighted by
  each episode's forecasts), full-horizon forecasts (FDE) and counted steps (NLL, coverage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: m/s: a collision below this ego speed counts as "walked into a (nearly) standing car"
STANDING_SPEED = 0.5


@dataclass
class EpisodeRecord:
    """One episode's outcome, built from the info of the reset and of every step."""

    scenario_id: int
    steps: int
    success: bool
    collision: bool
    vehicle_collision: bool
    out_of_bounds: bool
    timeout: bool
    nav_time: float
    path_length: float
    intrusion_ratio: float  # percent of decision states
    intrusion_distances: np.ndarray = field(repr=False)  # (n,) m, surface distances at intrusion states
    intrusion_speeds: np.ndarray = field(repr=False)  # (n,) m/s
    final_speed: float = 0.0  # m/s, the ego speed at the end of the episode
    collision_appeared: bool = False  # the pedestrians hit were absent at the step's decision frame
    collision_standing: bool = False  # the ego stood through the contact step up to the contact
    collision_unavoidable: bool = False  # appeared or standing
    collision_forecast_missed: bool = False  # the contact step's forecast missed every colliding pedestrian
    mean_deviation: float = 0.0  # m, pedestrians off their recording, mean over (pedestrian, decision state)
    max_deviation: float = 0.0  # m
    deviated_share: float = 0.0  # of the episode's pedestrians, those more than 0.1 m off at a decision state
    forecast_scores: dict | None = field(default=None, repr=False)  # sharedspace_env.scoring, None: no forecasts

    @classmethod
    def from_infos(cls, infos: list[dict], dt: float) -> "EpisodeRecord":
        """``infos[0]`` from ``reset``, then one per step (the last one ends the episode)."""
        if len(infos) < 2:
            raise ValueError("an episode record needs the reset info and at least one step info")
        last = infos[-1]
        steps = len(infos) - 1
        states = infos[:-1]
        intr = np.array([s["intrusion"] for s in states], dtype=bool)
        dist = np.array([s["min_distance"] for s in states], dtype=np.float64)
        speed = np.array([s["speed"] for s in states], dtype=np.float64)
        collision = bool(last["collision"])
        appeared = bool(last.get("collision_appeared", False))
        # files of infos without the precise flag: the ego's speed at the episode's end (the unicycle's
        # speed through the step)
        standing = bool(last.get("collision_standing", collision and abs(float(last["speed"])) < STANDING_SPEED))
        crowd = last.get("pedestrians") or {}
        scores = last.get("forecast_scores")
        return cls(
            scenario_id=int(last["scenario_id"]),
            steps=steps,
            success=bool(last["is_success"]),
            collision=bool(last["collision"]),
            vehicle_collision=bool(last["vehicle_collision"]),
            out_of_bounds=bool(last["out_of_bounds"]),
            timeout=bool(last["timeout"]),
            nav_time=dt * (steps - 1),
            path_length=float(last["distance_travelled"]),
            intrusion_ratio=100.0 * float(intr.mean()),
            intrusion_distances=dist[intr],
            intrusion_speeds=speed[intr],
            final_speed=float(last["speed"]),
            collision_appeared=appeared,
            collision_standing=collision and standing,
            collision_unavoidable=bool(last.get("collision_unavoidable", collision and (appeared or standing))),
            collision_forecast_missed=bool((last.get("collision_forecast") or {}).get("missed", False)),
            mean_deviation=float(crowd.get("mean_deviation", 0.0)),
            max_deviation=float(crowd.get("max_deviation", 0.0)),
            deviated_share=float(crowd.get("deviated_share", 0.0)),
            forecast_scores=scores if scores and scores.get("forecasts") else None,
        )


def _log_binom_pmf(k: np.ndarray, n: int, p: float) -> np.ndarray:
    lg = np.array([math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) for i in k])
    return lg + k * math.log(p) + (n - k) * math.log1p(-p)


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k) for X ~ Binomial(n, p)."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    if p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    terms = _log_binom_pmf(np.arange(k + 1), n, p)
    m = terms.max()
    return float(min(1.0, math.exp(m) * np.exp(terms - m).sum()))


def _bisect(f, lo: float = 0.0, hi: float = 1.0, iters: int = 60) -> float:
    """Root of a decreasing function on [lo, hi]."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def clopper_pearson(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval for a binomial proportion.

    Solves ``P(X >= k; p_lo) = a/2`` and ``P(X <= k; p_hi) = a/2`` by bisection on the binomial
    tails (no scipy needed).
    """
    k, n = int(successes), int(trials)
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= successes <= trials and trials > 0, got {k}/{n}")
    a = (1.0 - confidence) / 2.0
    lo = 0.0 if k == 0 else _bisect(lambda p: a - (1.0 - _binom_cdf(k - 1, n, p)))
    hi = 1.0 if k == n else _bisect(lambda p: _binom_cdf(k, n, p) - a)
    return lo, hi


def _mean_std(x) -> tuple[float, float]:
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return float("nan"), float("nan")
    return float(x.mean()), float(x.std())


def summarize(records: list[EpisodeRecord], confidence: float = 0.95) -> dict:
    """The benchmark table as a dict: rates with intervals, then mean/std pairs."""
    n = len(records)
    if n == 0:
        raise ValueError("no episodes to summarise")
    out: dict = {"episodes": n}
    for name in ("success", "collision", "vehicle_collision", "out_of_bounds", "timeout"):
        k = sum(bool(getattr(r, name)) for r in records)
        out[name] = {"rate": k / n, "count": k, "ci95": clopper_pearson(k, n, confidence)}
    ok = [r for r in records if r.success]
    out["nav_time"] = _mean_std([r.nav_time for r in ok])
    out["path_length"] = _mean_std([r.path_length for r in ok])
    out["intrusion_ratio"] = _mean_std([r.intrusion_ratio for r in records])
    dists = np.concatenate([r.intrusion_distances for r in records]) if records else np.zeros(0)
    speeds = np.concatenate([r.intrusion_speeds for r in records]) if records else np.zeros(0)
    out["intrusion_min_distance"] = _mean_std(dists)
    out["intrusion_speed"] = _mean_std(speeds)
    out["intrusion_states"] = int(dists.size)
    crash = np.array([r.final_speed for r in records if r.collision], dtype=np.float64)
    out["collision_speed"] = _mean_std(np.abs(crash))
    out["collisions_standing"] = sum(bool(r.collision and r.collision_standing) for r in records)
    out["collisions_reversing"] = int((crash <= -STANDING_SPEED).sum())
    out["collisions_appeared"] = sum(bool(r.collision and r.collision_appeared) for r in records)
    out["collisions_unavoidable"] = sum(bool(r.collision and r.collision_unavoidable) for r in records)
    out["collisions_avoidable"] = out["collision"]["count"] - out["collisions_unavoidable"]
    out["collisions_missed_forecast"] = sum(bool(r.collision and r.collision_forecast_missed) for r in records)
    out["pedestrian_deviation"] = {
        "mean": float(np.mean([r.mean_deviation for r in records])),
        "max": float(np.max([r.max_deviation for r in records])),
        "deviated_share": float(np.mean([r.deviated_share for r in records])),
    }
    out["forecast_scores"] = pooled_forecast_scores([r.forecast_scores for r in records])
    return out


def pooled_forecast_scores(scores: list[dict | None]) -> dict | None:
    """The in-loop forecast scores of many episodes (``info["forecast_scores"]``) pooled: ADE over every
    scored forecast, FDE over the full-horizon ones, NLL and coverage over the counted steps; None when
    no episode had forecasts."""
    have = [s for s in scores if s and s.get("forecasts")]
    if not have:
        return None
    n = sum(s["forecasts"] for s in have)
    out = {"forecasts": n, "ade": sum(s["ade"] * s["forecasts"] for s in have) / n}
    nf = sum(s["fde_forecasts"] for s in have)
    out["fde_forecasts"] = nf
    out["fde"] = sum(s["fde"] * s["fde_forecasts"] for s in have if s["fde_forecasts"]) / nf if nf else None
    with_cov = [s for s in have if s.get("covariance_points")]
    npts = sum(s["covariance_points"] for s in with_cov)
    out["covariance_points"] = npts
    out["nll"] = sum(s["nll"] * s["covariance_points"] for s in with_cov) / npts if npts else None
    out["coverage"] = ({k: sum(s["coverage"][k] * s["covariance_points"] for s in with_cov) / npts
                        for k in with_cov[0]["coverage"]} if npts else None)
    return out


def format_table(summary: dict, title: str = "") -> str:
    """Human-readable table (2 decimals, mean ± population std)."""
    lines = [title] if title else []
    lines.append(f"episodes: {summary['episodes']}")
    for name in ("success", "collision", "vehicle_collision", "out_of_bounds", "timeout"):
        s = summary[name]
        lo, hi = s["ci95"]
        lines.append(f"{name + ' rate':<28}{s['rate']:.2f}  "
                     f"({s['count']}/{summary['episodes']}, 95% CI {lo:.2f}-{hi:.2f})")
    rows = [
        ("nav time (s)", "nav_time"),
        ("path length (m)", "path_length"),
        ("intrusion ratio (%)", "intrusion_ratio"),
        ("min dist in intrusions (m)", "intrusion_min_distance"),
        ("speed at min dist (m/s)", "intrusion_speed"),
        ("|speed| at collision (m/s)", "collision_speed"),
    ]
    for label, key in rows:
        m, s = summary[key]
        lines.append(f"{label:<28}{m:.2f} ± {s:.2f}")
    collisions = summary["collision"]["count"]
    lines.append(
        f"{'collisions below ' + str(STANDING_SPEED) + ' m/s':<28}{summary['collisions_standing']}/{collisions}"
    )
    lines.append(f"{'collisions reversing':<28}{summary['collisions_reversing']}/{collisions}")
    lines.append(f"{'collisions, ped. appeared':<28}{summary['collisions_appeared']}/{collisions}")
    lines.append(f"{'collisions unavoidable':<28}{summary['collisions_unavoidable']}/{collisions} "
                 f"(avoidable {summary['collisions_avoidable']})")
    dev = summary["pedestrian_deviation"]
    lines.append(f"{'pedestrian deviation (m)':<28}mean {dev['mean']:.3f}, max {dev['max']:.2f}, "
                 f"{100 * dev['deviated_share']:.1f} % deviated > 0.1 m")
    fs = summary["forecast_scores"]
    if fs is not None:
        fde = "-" if fs["fde"] is None else f"{fs['fde']:.2f}"
        line = f"{'forecasts seen (m)':<28}ADE {fs['ade']:.2f}, FDE {fde} ({fs['forecasts']} forecasts)"
        if fs["nll"] is not None:
            cov = ", ".join(f"{100 * v:.0f}" for v in fs["coverage"].values())
            line += f", NLL {fs['nll']:.2f}, 1/2/3-sigma coverage {cov} %"
        lines.append(line)
        lines.append(f"{'collisions, forecast missed':<28}{summary['collisions_missed_forecast']}/{collisions}")
    return "\n".join(lines)
