"""Frame rates: one rule for "same rate" and "uniform clock", and resampling onto a new rate.

The rule, shared by the CSV loader, the predictor and the environment:

* two rates are the same when their frame intervals differ by at most :data:`RATE_TOLERANCE`
  (relative): :func:`check_rate` raises :class:`RateMismatch` otherwise, with a message that names
  the data, both rates in Hz and how to resample (``--resample HZ`` or :func:`resample`);
* timestamps are uniform when every frame lies within ``RATE_TOLERANCE * dt`` of the
  least-squares grid ``t0 + k * dt`` (:func:`fit_uniform_grid`), so frames 0.5004 s apart are a
  1.998 Hz recording that counts as 2 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .exceptions import RateMismatch
from .recording import Recording, backward_velocities

#: relative tolerance on frame intervals: |dt_data / dt_expected - 1| <= RATE_TOLERANCE is the same rate
RATE_TOLERANCE = 1e-2


def same_rate(dt_a: float, dt_b: float, *, tolerance: float = RATE_TOLERANCE) -> bool:
    """Whether two frame intervals (seconds) are the same rate under :data:`RATE_TOLERANCE`."""
    return bool(dt_a > 0 and dt_b > 0 and abs(dt_a / dt_b - 1.0) <= tolerance)


def _hz(dt: float) -> str:
    return f"{1.0 / dt:.4g} Hz" if dt > 0 and math.isfinite(dt) else "an unknown rate"


def check_rate(dt_data: float, dt_expected: float, *, what: str, source: str) -> None:
    """Refuse data at another rate than ``dt_expected``.

    Args:
        dt_data: the data's seconds per frame.
        dt_expected: the seconds per frame that ``what`` needs.
        what: who needs the rate, e.g. ``"checkpoint pv-cg"`` or ``"SharedSpace-v0 (policy_frequency 2)"``.
        source: the data's name, e.g. a file path or ``"dut scene intersection_01"``.

    Raises:
        RateMismatch: ``|dt_data / dt_expected - 1| > RATE_TOLERANCE``; a one-line message naming
            ``source``, both rates in Hz and how to resample.
    """
    if same_rate(dt_data, dt_expected):
        return
    hz = 1.0 / dt_expected
    raise RateMismatch(
        source,
        f"the data is at {_hz(dt_data)} (dt {dt_data:.6g} s) but {what} needs {_hz(dt_expected)} "
        f"(dt {dt_expected:.6g} s, tolerance {RATE_TOLERANCE:.0%}); resample it with --resample {hz:g} "
        f"or predictor.data.resample(recording, {hz:g})",
        data_hz=1.0 / dt_data if dt_data > 0 else float("nan"),
        expected_hz=hz,
    )


@dataclass(frozen=True)
class UniformGrid:
    """A least-squares uniform clock fitted to frame timestamps (see :func:`fit_uniform_grid`).

    Attributes:
        t0: seconds of slot 0.
        dt: seconds per slot.
        slots: (F,) int slot of each timestamp (gaps of missing frames leave slots empty).
        deviation: (F,) ``|t - (t0 + slot * dt)| / dt``.
        tolerance: the relative tolerance the fit was judged with.
    """

    t0: float
    dt: float
    slots: np.ndarray
    deviation: np.ndarray
    tolerance: float

    @property
    def uniform(self) -> bool:
        return bool(self.deviation.max(initial=0.0) <= self.tolerance)

    def worst(self, times: np.ndarray) -> int:
        """Index of the timestamp to blame when the grid is not uniform: the first frame whose
        interval from the previous one is not a whole number of typical intervals, else the
        frame furthest from the fitted grid."""
        steps = np.diff(times)
        if steps.size:
            k = np.diff(self.slots)
            per = np.sort(steps / k)
            typical = per[(len(per) - 1) // 2]  # lower median: an actual interval of the file
            off = np.abs(steps - k * typical) > self.tolerance * typical
            if off.any():
                return int(np.argmax(off)) + 1
        return int(np.argmax(self.deviation))


def fit_uniform_grid(times: np.ndarray, *, tolerance: float = RATE_TOLERANCE) -> UniformGrid:
    """Fit ``t0 + k * dt`` to strictly increasing frame timestamps by least squares.

    Each interval is first rounded to a whole number of the shortest interval (so missing frames
    leave empty slots and rounding in the file never accumulates), then ``t0`` and ``dt`` are
    fitted over all frames. Exact grids keep their exact ``t0`` and ``dt``.

    Args:
        times: (F,) seconds, strictly increasing (the caller checks).
        tolerance: relative tolerance for :attr:`UniformGrid.uniform`.
    """
    times = np.asarray(times, dtype=np.float64)
    if times.size < 2:
        t0 = float(times[0]) if times.size else 0.0
        return UniformGrid(t0, 1.0, np.zeros(times.size, np.int64), np.zeros(times.size), tolerance)
    steps = np.diff(times)
    k = np.maximum(np.rint(steps / steps.min()), 1).astype(np.int64)
    slots = np.concatenate([[0], np.cumsum(k)])
    # endpoint fit first: exact for files written on an exact grid (HBS: dt 0.5 exactly)
    t0, dt = float(times[0]), float((times[-1] - times[0]) / slots[-1])
    dev = np.abs(times - (t0 + dt * slots)) / dt
    if dev.max() > 1e-9:
        s_mean, t_mean = slots.mean(), times.mean()
        ds = slots - s_mean
        dt = float((ds * (times - t_mean)).sum() / (ds * ds).sum())
        t0 = float(t_mean - dt * s_mean)
        dev = np.abs(times - (t0 + dt * slots)) / dt
    return UniformGrid(t0, dt, slots, dev, tolerance)


def resample(recording: Recording, hz: float, *, source: str | None = None) -> Recording:
    """Linear interpolation of a recording onto the uniform grid ``t0 + k / hz``.

    An agent is present at a new time only when it is present at both source frames that bracket
    it (or at the source frame the time falls on): interpolation never bridges a gap and never
    extrapolates past an agent's first or last frame, nor past the recording's last frame.
    Velocities are re-derived from the new positions by the causal rule of
    :func:`~predictor.data.backward_velocities`. Frame ids are the nearest source frame ids.
    Agents never present on the new grid are dropped.

    Args:
        recording: the source, any rate.
        hz: the new rate in frames per second (> 0).
        source: name of the result (default: the recording's source).

    Returns:
        A new :class:`Recording` with ``dt = 1 / hz``.
    """
    if not (isinstance(hz, (int, float, np.floating, np.integer)) and math.isfinite(hz) and hz > 0):
        raise ValueError(f"resample: hz must be a positive number of frames per second, got {hz!r}")
    dt_new = 1.0 / float(hz)
    T = recording.num_frames
    if T == 0:
        return replace(recording, _dt=dt_new, _velocity_known=None)
    t0 = float(recording.times[0])
    count = int(math.floor(recording.duration / dt_new + 1e-9)) + 1
    times = t0 + dt_new * np.arange(count)
    u = (times - t0) / recording.dt  # fractional source frame index
    lo = np.clip(np.floor(u + 1e-9).astype(np.int64), 0, T - 1)
    frac = np.clip(u - lo, 0.0, 1.0)
    on_frame = frac < 1e-9
    hi = np.where(on_frame, lo, np.minimum(lo + 1, T - 1))
    frac = np.where(on_frame, 0.0, frac)

    present = recording.present[lo] & recording.present[hi]  # (K, N)
    w = frac[:, None, None]
    positions = (1.0 - w) * recording.positions[lo] + w * recording.positions[hi]
    positions = np.where(present[..., None], positions, 0.0)
    valid = recording.frame_ids >= 0
    if valid.any():
        frame_ids = np.rint(np.interp(u, np.nonzero(valid)[0], recording.frame_ids[valid])).astype(np.int64)
    else:
        frame_ids = np.arange(count, dtype=np.int64)
    keep = present.any(0)
    out = Recording(
        times=times,
        frame_ids=frame_ids,
        agent_ids=recording.agent_ids[keep],
        agent_class=recording.agent_class[keep],
        labels=recording.labels[keep],
        positions=positions[:, keep],
        velocities=backward_velocities(positions[:, keep], present[:, keep], dt_new),
        present=present[:, keep],
        source=recording.source if source is None else source,
        scene_id=recording.scene_id,
        _dt=dt_new,
    )
    return out
