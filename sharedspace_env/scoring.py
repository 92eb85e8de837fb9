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


def gaussian_terms(d: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distance and Gaussian NLL (nats) of errors ``d (P, 2)`` m under covariances
    ``cov (P, 2, 2)`` m²: ``(m2 (P,), nll (P,))``; the sign of ``d`` does not matter."""
    a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    det = np.maximum(a * c - b * b, 1e-12)
    m2 = (c * d[:, 0] ** 2 - 2 * b * d[:, 0] * d[:, 1] + a * d[:, 1] ** 2) / det
    return m2, 0.5 * m2 + 0.5 * np.log(det) + math.log(2 * math.pi)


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
            m2, nll = gaussian_terms((actual - mean)[counted], cov)
            out.update(covariance_points=int(len(m2)), nll=float(nll.mean()),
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


class BatchForecastLog:
    """:class:`ForecastLog` for the ``N`` episodes of the batched core, scored as the episodes go: the
    forecasts of the last ``horizon`` decisions of every env in a ring, each step of a forecast scored
    when its frame is reached (the same counted steps, errors and sums as :meth:`ForecastLog.scores`).

    ``rows``: forecasts kept per decision of an env (the observation's pedestrian rows);
    ``num_agents``: window columns per env; ``covariance``: the forecasts carry covariances.
    """

    def __init__(self, num_envs: int, horizon: int, rows: int, num_agents: int, covariance: bool) -> None:
        N, H, P = int(num_envs), int(horizon), max(int(rows), 1)
        self.N, self.H, self.P, self.M1 = N, H, P, int(num_agents) + 1
        self.mean = np.zeros((N, H, P, H, 2))
        self.cov = np.zeros((N, H, P, H, 2, 2)) if covariance else None
        self.col = np.full((N, H, P), -1, np.int64)
        self.rows_used = 0  # high-water mark of the rows forecasts were put in: col[..., rows_used:] is all -1
        self.start = np.zeros((N, H, P, 2))  # each forecast pedestrian's position at its decision
        self.decision = np.full((N, H), -1, np.int64)  # the decision (step index) each ring slot holds
        self.err = np.zeros((N, H, P))
        self.count = np.zeros((N, H, P), np.int64)
        self.ade = np.zeros(N)
        self.forecasts = np.zeros(N, np.int64)
        self.fde = np.zeros(N)
        self.fde_forecasts = np.zeros(N, np.int64)
        self.points = np.zeros(N, np.int64)
        self.nll = np.zeros(N)
        self.inside = np.zeros((N, len(SIGMA_MASS)), np.int64)

    def reset(self, envs: np.ndarray) -> None:
        self.col[envs] = -1
        self.decision[envs] = -1
        self.err[envs] = 0.0
        self.count[envs] = 0
        for a in (self.ade, self.forecasts, self.fde, self.fde_forecasts, self.points, self.nll, self.inside):
            a[envs] = 0

    def _finalise(self, envs: np.ndarray, slots: np.ndarray) -> None:
        """Close the forecasts of ring ``slots`` of ``envs`` (both (n,)): their ADE into the sums."""
        counted = self.count[envs, slots]  # (n, P)
        some = counted > 0
        mean_err = np.where(some, self.err[envs, slots] / np.maximum(counted, 1), 0.0)
        self.ade[envs] += mean_err.sum(1)
        self.forecasts[envs] += some.sum(1)

    def add(self, envs: np.ndarray, decisions: np.ndarray, row_env: np.ndarray, row_out: np.ndarray,
            cols: np.ndarray, mean: np.ndarray, cov: np.ndarray | None, start: np.ndarray) -> None:
        """The forecasts of decision ``decisions (n,)`` of ``envs (n,)``: ``R`` rows, row ``r`` of env
        ``envs[row_env[r]]`` at place ``row_out[r]`` (< rows), window column ``cols[r]``, ``mean (R, H, 2)``,
        ``cov (R, H, 2, 2)`` or None, the pedestrian's position ``start (R, 2)`` m."""
        slots = decisions % self.H
        held = self.decision[envs, slots] >= 0
        if held.any():  # the forecast made H decisions ago has had its last step scored
            self._finalise(envs[held], slots[held])
        self.col[envs, slots] = -1
        self.err[envs, slots] = 0.0
        self.count[envs, slots] = 0
        self.decision[envs, slots] = decisions
        e, s = envs[row_env], slots[row_env]
        if len(row_out):
            self.rows_used = max(self.rows_used, int(row_out.max()) + 1)
        self.col[e, s, row_out] = cols
        self.mean[e, s, row_out] = mean
        self.start[e, s, row_out] = start
        if self.cov is not None and cov is not None:
            self.cov[e, s, row_out] = cov

    def observe(self, envs: np.ndarray, decisions: np.ndarray, positions: np.ndarray, present: np.ndarray) -> None:
        """Decision ``decisions (n,)`` of ``envs (n,)`` reached: the agents' actual ``positions (n, M + 1, 2)``
        and presence ``(n, M + 1)`` by window column; every forecast step of that frame is scored."""
        held = self.decision[envs]  # (n, H)
        h = decisions[:, None] - held  # (n, H) the step each ring slot's forecast is at
        live = (held >= 0) & (h >= 1) & (h <= self.H)
        # the rows ever used only (about a third of the observation's P rows): the same (i, b, p), in order
        col = self.col[envs, :, : self.rows_used]  # (n, H, rows_used)
        i, b, p = np.nonzero(live[:, :, None] & (col >= 0))
        if not len(i):
            return
        c = col[i, b, p]
        there = present[i, c]
        i, b, p, c = i[there], b[there], p[there], c[there]
        e = envs[i]
        step = h[i, b] - 1
        actual = positions[i, c]
        # flat indices into the (N, H, P) slot arrays and their (H,) forecast steps: one cheap gather each
        slot = (e * self.H + b) * self.P + p  # (R,) distinct: envs are, and nonzero gives each (i, b, p) once
        at = slot * self.H + step
        d = self.mean.reshape(-1, 2)[at] - actual
        err = np.hypot(d[:, 0], d[:, 1])
        # distinct slots, so fancy-index += adds each once, as np.add.at would; integer counts by bincount
        self.err.reshape(-1)[slot] += err
        self.count.reshape(-1)[slot] += 1
        self.points += np.bincount(e, minlength=self.N)
        last = step == self.H - 1
        np.add.at(self.fde, e[last], err[last])  # float sums of several rows per env: np.add.at's order kept
        self.fde_forecasts += np.bincount(e[last], minlength=self.N)
        if self.cov is not None:
            m2, nll = gaussian_terms(d, self.cov.reshape(-1, 2, 2)[at])
            np.add.at(self.nll, e, nll)
            for j, k in enumerate(SIGMA_MASS):
                self.inside[:, j] += np.bincount(e[m2 <= k * k], minlength=self.N)

    def scores(self, envs: np.ndarray) -> list[dict]:
        """Every env's scores (:meth:`ForecastLog.scores`'s dict), its forecasts all closed; call at the
        episode's end (the env is reset afterwards)."""
        # every ring slot still held closed at once; each env's ADE sum grows slot by slot as before
        held = self.decision[envs] >= 0  # (n, H)
        counted = self.count[envs]  # (n, H, P)
        some = counted > 0
        mean_err = np.where(some, self.err[envs] / np.maximum(counted, 1), 0.0).sum(2)  # (n, H)
        for b in range(self.H):
            self.ade[envs] += np.where(held[:, b], mean_err[:, b], 0.0)  # + 0.0 leaves a sum unchanged
        self.forecasts[envs] += (some & held[:, :, None]).sum((1, 2))
        self.decision[envs] = -1
        out = []
        for e in np.asarray(envs).tolist():  # the ended episodes' dicts
            s = empty_scores()
            n = int(self.forecasts[e])
            if n:
                s.update(forecasts=n, ade=float(self.ade[e] / n), points=int(self.points[e]))
                if self.fde_forecasts[e]:
                    s.update(fde_forecasts=int(self.fde_forecasts[e]), fde=float(self.fde[e] / self.fde_forecasts[e]))
                if self.cov is not None and self.points[e]:
                    pts = int(self.points[e])
                    s.update(covariance_points=pts, nll=float(self.nll[e] / pts),
                             coverage={str(k): float(self.inside[e, j] / pts) for j, k in enumerate(SIGMA_MASS)})
            out.append(s)
        return out

    def contact_errors(self, envs: np.ndarray, decisions: np.ndarray, cols: np.ndarray, positions: np.ndarray,
                       fraction: np.ndarray) -> np.ndarray:
        """:meth:`ForecastLog.contact_error` of ``C`` contacts: pedestrian ``cols (C,)`` of ``envs (C,)`` at
        ``positions (C, 2)``, ``fraction (C,)`` of a frame after decision ``decisions (C,)``; inf (not NaN,
        as the single env's info has it after its min) for one not forecast."""
        slots = decisions % self.H
        ok = self.decision[envs, slots] == decisions
        match = (self.col[envs, slots] == cols[:, None]) & ok[:, None]  # (C, P)
        found = match.any(1)
        p = match.argmax(1)
        start = self.start[envs, slots, p]
        pred = start + fraction[:, None] * (self.mean[envs, slots, p, 0] - start)
        d = pred - positions
        return np.where(found, np.hypot(d[:, 0], d[:, 1]), np.inf)
