"""The observed history: the one definition of what a forecast may read.

Training, evaluation and :meth:`predictor.inference.Predictor.predict` (which the environment and the
examples use) all build a model's inputs from the same thing: the positions of the ``obs_len`` frames
up to and including the forecast frame, and which agents are present in them. Velocities are derived
from those positions only, by a causal backward difference::

    v[t] = (p[t] - p[t-1]) / dt     where the agent is present at t and t-1 (both inside the history)

At the first frame of the history, and at the first frame of an agent's presence inside it, the
velocity is unknown: it is 0 and ``known`` is False there. No velocity ever uses a frame after the
one it belongs to, and no input reads a frame before the history (so a 6-frame history gives a
target 5 known displacements). A model's LSTM only advances on frames whose velocity is known.

Observation noise (:func:`add_observation_noise`) perturbs the positions of the history; velocities
re-derived from them carry the noise as a real tracker's would.
"""

from __future__ import annotations

from typing import overload

import numpy as np
import torch

#: observation-noise models understood by :func:`add_observation_noise`
NOISE_MODELS = ("gaussian", "random-walk")


def velocity_known(present):
    """(..., T, M) bool: present at t and at t - 1 (never at t = 0). numpy or torch."""
    if isinstance(present, torch.Tensor):
        known = torch.zeros_like(present)
        known[..., 1:, :] = present[..., 1:, :] & present[..., :-1, :]
        return known
    present = np.asarray(present, dtype=bool)
    known = np.zeros_like(present)
    known[..., 1:, :] = present[..., 1:, :] & present[..., :-1, :]
    return known


@overload
def history_velocities(positions: torch.Tensor, present: torch.Tensor, dt: float) -> torch.Tensor: ...
@overload
def history_velocities(positions: np.ndarray, present: np.ndarray, dt: float) -> np.ndarray: ...
def history_velocities(positions, present, dt):
    """Causal backward-difference velocities of the frames given, 0 where unknown.

    Args:
        positions: (..., T, M, 2) metres (numpy or torch), 0 where absent.
        present: (..., T, M) bool.
        dt: seconds per frame.

    Returns:
        (..., T, M, 2) m/s, same type and dtype as ``positions``; 0 where :func:`velocity_known` is False.
    """
    known = velocity_known(present)
    if isinstance(positions, torch.Tensor):
        v = torch.zeros_like(positions)
        diff = (positions[..., 1:, :, :] - positions[..., :-1, :, :]) / dt
        v[..., 1:, :, :] = torch.where(known[..., 1:, :].unsqueeze(-1), diff, torch.zeros_like(diff))
        return v
    positions = np.asarray(positions)
    v = np.zeros_like(positions)
    diff = (positions[..., 1:, :, :] - positions[..., :-1, :, :]) / dt
    v[..., 1:, :, :] = np.where(known[..., 1:, :, None], diff, 0.0)
    return v


def add_observation_noise(
    positions: np.ndarray,
    present: np.ndarray,
    sigma: float | np.ndarray,
    rng: np.random.Generator,
    *,
    model: str = "gaussian",
) -> np.ndarray:
    """Positions with tracking noise added where present.

    Args:
        positions: (B, T, M, 2) metres.
        present: (B, T, M) bool; absent entries stay as they are.
        sigma: metres, a scalar or a (B,) array (one level per window).
            ``"gaussian"``: i.i.d. N(0, sigma^2) per frame, agent and coordinate;
            ``"random-walk"``: a Gaussian random walk along each track (increments N(0, sigma^2) per
            frame from a zero offset at the history's first frame), a slowly drifting, correlated error
            as a tracker that loses and re-acquires its target makes.
        rng: the random source (seed it for common random numbers across models).
        model: one of :data:`NOISE_MODELS`.

    Returns:
        (B, T, M, 2) noisy positions, same dtype as ``positions``.
    """
    if model not in NOISE_MODELS:
        raise ValueError(f"unknown noise model {model!r}; expected one of {', '.join(NOISE_MODELS)}")
    positions = np.asarray(positions)
    B = positions.shape[0]
    s = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (B,)).reshape(B, 1, 1, 1)
    eps = rng.standard_normal(positions.shape) * s
    if model == "random-walk":
        eps[:, 0] = 0.0
        eps = np.cumsum(eps, axis=1)
    return np.where(np.asarray(present)[..., None], positions + eps, positions).astype(positions.dtype)


#: which agents of a window :func:`noisy_windows` perturbs
NOISE_AGENTS = ("all", "targets", "neighbours")


def noisy_windows(windows, sigma: float, *, model: str = "gaussian", seed: int = 0, agents: str = "all"):
    """A copy of a :class:`predictor.data.WindowSet` whose observed frames carry tracking noise.

    By default every agent of every window (targets and neighbours alike) gets noise on its observed
    positions (``agents="targets"`` / ``"neighbours"`` perturb only those, to tell the two effects
    apart); the future (what is scored) stays as recorded. Velocities are re-derived from positions by
    every consumer (:func:`history_velocities`), so they carry the noise. The draw depends only on
    ``seed`` and the windows' shapes: every model evaluated with the same seed sees the same noisy
    tracks, and the ``agents`` variants share one draw.
    """
    import dataclasses

    if sigma < 0:
        raise ValueError(f"noise sigma must be >= 0 metres, got {sigma}")
    if agents not in NOISE_AGENTS:
        raise ValueError(f"unknown noise agents {agents!r}; expected one of {', '.join(NOISE_AGENTS)}")
    if sigma == 0:
        return windows
    O = windows.obs_len
    pos = np.array(windows.positions, copy=True)
    rng = np.random.default_rng(seed)
    pres = np.array(windows.present[:, :O], copy=True)
    noisy = add_observation_noise(pos[:, :O], pres, sigma, rng, model=model)
    if agents != "all":
        tg = windows.is_target[:, None, :]
        keep = tg if agents == "targets" else ~tg
        noisy = np.where(keep[..., None], noisy, pos[:, :O])
    pos[:, :O] = noisy
    return dataclasses.replace(windows, positions=pos)


def rotate_positions(positions, angles):
    """Each window's positions (or velocities) rotated about the origin.

    Args:
        positions: (B, ..., 2) metres (numpy or torch), 0 where absent (0 stays 0).
        angles: (B,) radians, counter-clockwise.

    Returns:
        the rotated array, of the input's type and dtype.
    """
    if isinstance(positions, torch.Tensor):
        a = torch.as_tensor(angles, dtype=positions.dtype, device=positions.device)
        c, s = torch.cos(a), torch.sin(a)
        shape = (-1,) + (1,) * (positions.dim() - 2)
        c, s = c.reshape(shape), s.reshape(shape)
        x, y = positions[..., 0], positions[..., 1]
        return torch.stack([c * x - s * y, s * x + c * y], -1)
    p = np.asarray(positions)
    a = np.asarray(angles, np.float64).reshape((-1,) + (1,) * (p.ndim - 2))
    c, s = np.cos(a), np.sin(a)
    x, y = p[..., 0], p[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], -1).astype(p.dtype)


def rotated_windows(windows, rotation, *, seed: int = 0):
    """A copy of a :class:`predictor.data.WindowSet` with every window rotated about the origin, all its
    agents and frames together: by ``rotation`` degrees, or with ``rotation="random"`` by an angle of its
    own drawn uniformly on [0, 360) from ``seed`` (a site whose walking directions the model never saw).
    Distances, speeds, times to collision and the interaction grids do not change."""
    import dataclasses

    W = len(windows.positions)
    if rotation == "random":
        angles = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, W)
    else:
        try:
            deg = float(rotation)
        except (TypeError, ValueError):
            raise ValueError(f"rotation must be an angle in degrees or 'random', got {rotation!r}") from None
        if deg == 0:
            return windows
        angles = np.full(W, np.deg2rad(deg))
    pos = rotate_positions(windows.positions, angles)
    return dataclasses.replace(windows, positions=np.where(windows.present[..., None], pos, 0).astype(
        windows.positions.dtype))


#: distributions of the per-window noise level in training augmentation
NOISE_DISTRIBUTIONS = ("uniform", "log-uniform")


class NoiseAugmentation:
    """Per-window tracking-noise levels for training: with probability ``zero_fraction`` a window is
    clean, otherwise its level is drawn from ``distribution`` on [min_sigma, max_sigma] metres
    ("uniform": uniform; "log-uniform": uniform in log sigma). ``max_sigma = 0`` switches it off."""

    def __init__(self, max_sigma: float = 0.0, zero_fraction: float = 0.0, distribution: str = "uniform",
                 min_sigma: float = 0.0, model: str = "gaussian"):
        if distribution not in NOISE_DISTRIBUTIONS:
            raise ValueError(f"unknown noise distribution {distribution!r}; "
                             f"expected one of {', '.join(NOISE_DISTRIBUTIONS)}")
        if model not in NOISE_MODELS:
            raise ValueError(f"unknown noise model {model!r}; expected one of {', '.join(NOISE_MODELS)}")
        if not (0.0 <= min_sigma <= max_sigma) or not np.isfinite(max_sigma):
            raise ValueError(
                f"noise levels must satisfy 0 <= min_sigma <= max_sigma (metres), got {min_sigma}, {max_sigma}"
            )
        if not 0.0 <= zero_fraction <= 1.0:
            raise ValueError(f"zero_fraction must be in [0, 1], got {zero_fraction}")
        if distribution == "log-uniform" and max_sigma > 0 and min_sigma <= 0:
            raise ValueError("a log-uniform noise level needs min_sigma > 0")
        self.max_sigma, self.zero_fraction, self.distribution = float(max_sigma), float(zero_fraction), distribution
        self.min_sigma, self.model = float(min_sigma), model

    @property
    def active(self) -> bool:
        return self.max_sigma > 0

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n,) noise levels in metres."""
        if not self.active:
            return np.zeros(n)
        u = rng.random(n)
        if self.distribution == "uniform":
            s = self.min_sigma + (self.max_sigma - self.min_sigma) * u
        else:
            s = np.exp(np.log(self.min_sigma) + (np.log(self.max_sigma) - np.log(self.min_sigma)) * u)
        return np.where(rng.random(n) < self.zero_fraction, 0.0, s)

    def describe(self) -> str:
        if not self.active:
            return "none"
        lo = f"{self.min_sigma * 100:g}-" if self.min_sigma > 0 else "0-"
        return (f"{self.model} observation noise on every agent's observed positions, per-window sigma "
                f"{self.distribution} on {lo}{self.max_sigma * 100:g} cm, {self.zero_fraction:.0%} of windows clean")
