"""Forecasts scored inside the driving loop: every pedestrian forecast an observation carried, against
what that pedestrian then actually did in the episode (under a reactive pedestrian model, its actual
positions, not the recording's).

Scoring happens after the fact, at the episode's end (``info["forecast_scores"]`` of the last step):
nothing of it reaches an observation. For a forecast made at decision frame ``r`` (horizon step
``h = 1..H`` at frame ``r + h``), a step counts when the episode reached frame ``r + h`` and the
pedestrian was present there (pedestrians leave when the recording says; an episode that ended before
the horizon scores the steps it reached):

- ``ade``: per forecast, the mean position error (m) over its counted steps; averaged over forecasts
  with at least one counted step (``forecasts``);
- ``fde``: the error (m) at the last horizon step, over the forecasts whose last step counts
  (``fde_forecasts``);
- with covariances (``"pcg"``, ``"pcg_cached"``): ``nll``, the Gaussian negative log-likelihood of the
  actual position in nats per counted step (``0.5 m^2 + 0.5 log det(cov) + log 2 pi``, ``m`` the
  Mahalanobis distance, as :func:`predictor.metrics.gaussian_metrics`), and ``coverage``: the share of
  counted steps inside the forecast's 1, 2 and 3 sigma ellipse (``m <= k``; a calibrated 2-D Gaussian
  puts 39.3, 86.5 and 98.9 % there).

A collision *followed a missed forecast* when the forecast of the contact step's decision put every
colliding pedestrian more than :data:`FORECAST_MISS_DISTANCE` from where it was at the contact (or
forecast none of them); see ``info["collision_forecast"]``.
"""

from __future__ import annotations

import math

import numpy as np

#: metres: a forecast farther than this from where the pedestrian was at a contact missed it
FORECAST_MISS_DISTANCE = 0.5
#: probability mass of a 2-D Gaussian inside its k-sigma ellipse
SIGMA_MASS = {1: 1 - math.exp(-0.5), 2: 1 - math.exp(-2.0), 3: 1 - math.exp(-4.5)}


def empty_scores() -> dict:
    """The scores of an episode without forecasts."""
    return {"forecasts": 0, "ade": None, "fde_forecasts": 0, "fde": None, "points": 0, "covariance_points": 0,
            "nll": None, "coverage": None}


class ForecastLog:
    """The pedestrian forecasts the observations of one episode carried (world frame)."""

    def __init__(self, horizon: int) -> None:
        self.horizon = int(horizon)
        self._rows: list[int] = []
        self._cols: list[np.ndarray] = []
        self._means: list[np.ndarray] = []
        self._covs: list[np.ndarray | None] = []
        self._at: dict[int, int] = {}

    def add(self, row: int, cols: np.ndarray, mean: np.ndarray, cov: np.ndarray | None) -> None:
        """The forecasts made at decision frame ``row``: window columns ``cols (K,)``, ``mean (K, H, 2)`` m,
        ``cov (K, H, 2, 2)`` m^2 or None."""
        self._at[int(row)] = len(self._rows)
        self._rows.append(int(row))
        self._cols.append(np.asarray(cols))
        self._means.append(np.asarray(mean, np.float64))
        self._covs.append(None if cov is None else np.asarray(cov, np.float64))

    def scores(self, positions: np.ndarray, present: np.ndarray, last_row: int) -> dict:
        """The episode's scores (module docstring) against the actual ``positions (W, M, 2)`` m and the
        presence ``(W, M)``, frames up to ``last_row`` reached."""
        if not self._rows:
            return empty_scores()
        H = self.horizon
        counts = np.array([len(c) for c in self._cols])
        rows = np.repeat(np.array(self._rows), counts)
        cols = np.concatenate(self._cols)
        mean = np.concatenate(self._means)  # (F, H, 2)
        target = rows[:, None] + np.arange(1, H + 1)[None, :]  # (F, H)
        safe = np.minimum(target, present.shape[0] - 1)
        counted = (target <= last_row) & present[safe, cols[:, None]]
        actual = positions[safe, cols[:, None]]
        err = np.hypot(*(mean - actual).transpose(2, 0, 1))
        n_steps = counted.sum(1)
        some = n_steps > 0
        out = empty_scores()
        if not some.any():
            return out
        ade = np.where(counted, err, 0.0).sum(1)[some] / n_steps[some]
        out.update(forecasts=int(some.sum()), ade=float(ade.mean()), points=int(counted.sum()))
        full = counted[:, -1]
        if full.any():
            out.update(fde_forecasts=int(full.sum()), fde=float(err[full, -1].mean()))
        if all(c is not None for c in self._covs):
            cov = np.concatenate(self._covs)[counted]  # (P, 2, 2)
            d = (actual - mean)[counted]
            a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
            det = np.maximum(a * c - b * b, 1e-12)
            m2 = (c * d[:, 0] ** 2 - 2 * b * d[:, 0] * d[:, 1] + a * d[:, 1] ** 2) / det
            out.update(covariance_points=int(len(m2)),
                       nll=float((0.5 * m2 + 0.5 * np.log(det) + math.log(2 * math.pi)).mean()),
                       coverage={str(k): float((m2 <= k * k).mean()) for k in SIGMA_MASS})
        return out

    def contact_error(self, row: int, cols: np.ndarray, at_contact: np.ndarray, fraction: float,
                      positions: np.ndarray) -> np.ndarray:
        """Metres between where the forecast of decision frame ``row`` put the pedestrians ``cols (m,)``
        ``fraction`` of a data frame after it (between their position at ``row`` in ``positions (W, M, 2)``
        and the first forecast step) and ``at_contact (m, 2)``, where they were; NaN for one not forecast."""
        out = np.full(len(cols), np.nan)
        i = self._at.get(int(row))
        if i is None:
            return out
        logged = self._cols[i]
        for j, col in enumerate(np.asarray(cols)):  # the few pedestrians of one contact
            hit = np.nonzero(logged == col)[0]
            if len(hit):
                start = positions[row, col]
                pred = start + fraction * (self._means[i][hit[0], 0] - start)
                out[j] = float(np.hypot(*(pred - at_contact[j])))
        return out
