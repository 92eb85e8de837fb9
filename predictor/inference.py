"""Online forecasting for the environment: :class:`Predictor` (a trained checkpoint) and
:class:`ConstantVelocityPredictor`, with the same interface.

>>> p = Predictor.load()                       # bundled PV-CollisionGrid
>>> mean, cov = p.predict(positions, present, agent_class, targets)
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import torch

from .baselines import ConstantVelocityConfig, constant_velocity
from .checkpoint import CheckpointError, build_model, load_checkpoint
from .history import history_velocities
from .rollout import rollout

#: bundled checkpoints, by name, inside ``predictor/checkpoints``: ``pv-cg`` (HBS, noise-augmented),
#: ``pv-cg-env-holdout`` (the same without the env's HBS test-scenario frames: the env's forecaster) and
#: ``pv-cg-rotated`` (also trained on randomly rotated windows: no walking directions of HBS's own, the one
#: for other recordings)
BUNDLED = {"pv-cg": "pv-cg.pt", "pv-cg-env-holdout": "pv-cg-env-holdout.pt", "pv-cg-rotated": "pv-cg-rotated.pt"}


def bundled_checkpoint(name: str = "pv-cg") -> Path:
    """Path of a bundled checkpoint (via ``importlib.resources``)."""
    if name not in BUNDLED:
        raise ValueError(f"unknown bundled checkpoint {name!r}; expected one of {', '.join(BUNDLED)}")
    ref = resources.files("predictor") / "checkpoints" / BUNDLED[name]
    path = Path(str(ref))
    if not path.is_file():
        raise CheckpointError(f"bundled checkpoint {name!r} is missing from the package ({path})")
    return path


def _check_inputs(positions, present, agent_class, targets, obs_len: int):
    positions = np.asarray(positions, dtype=np.float32)
    present = np.asarray(present, dtype=bool)
    agent_class = np.asarray(agent_class)
    targets = np.asarray(targets, dtype=bool)
    if positions.ndim != 4 or positions.shape[-1] != 2:
        raise ValueError(f"positions must be (B, obs_len, M, 2) metres, got shape {positions.shape}")
    B, O, M, _ = positions.shape
    if O != obs_len:
        raise ValueError(f"positions has {O} observed frames, this predictor needs obs_len={obs_len}")
    for name, arr, want in (("present", present, (B, O, M)), ("agent_class", agent_class, (B, M)),
                            ("targets", targets, (B, M))):
        if arr.shape != want:
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(positions[present])):
        raise ValueError("positions contain non-finite values at present entries")
    bad = targets & ~(present[:, -1] & (agent_class == 0))
    if bad.any():
        b, m = np.argwhere(bad)[0]
        raise ValueError(f"targets[{b}, {m}] is not a pedestrian present at the last observed frame")
    return positions, present, agent_class, targets


class _Base:
    obs_len: int = 6
    pred_len: int = 6
    dt: float = 0.5

    def _prepare(self, positions, present, agent_class, targets):
        positions, present, agent_class, targets = _check_inputs(positions, present, agent_class, targets, self.obs_len)
        pos = torch.from_numpy(np.where(present[..., None], positions, 0.0).astype(np.float32))
        pres = torch.from_numpy(present)
        cls = torch.from_numpy(agent_class.astype(np.int64))
        vel = history_velocities(pos, pres, self.dt)
        return pos, vel, pres, cls, torch.from_numpy(targets)

    @staticmethod
    def _finish(mean: torch.Tensor, cov: torch.Tensor, targets: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        t = targets.view(*targets.shape, 1, 1)
        mean = torch.where(t, mean, torch.zeros_like(mean))
        cov = torch.where(t.unsqueeze(-1), cov, torch.zeros_like(cov))
        return mean.numpy().astype(np.float64), cov.numpy().astype(np.float64)


class Predictor(_Base):
    """A trained learned model (deterministic mean rollout, leak-free protocol)."""

    def __init__(self, model, *, obs_len: int = 6, pred_len: int = 6, dt: float = 0.5, name: str = "",
                 fast: bool = True):
        from .fastpath import NumpyRollout

        self.model = model.eval()
        self.obs_len, self.pred_len, self.dt = obs_len, pred_len, dt
        self.name = name
        # numpy path for models without social pooling: same maths, far less per-call overhead
        self._fast = NumpyRollout(self.model) if (fast and not model.config.social) else None

    @classmethod
    def load(cls, path: str | None = None, *, name: str = "pv-cg") -> "Predictor":
        """Load a checkpoint file, or (``path=None``) the bundled checkpoint ``name``
        ("pv-cg"; "pv-cg-env-holdout": trained without the env's test-scenario frames; "pv-cg-rotated":
        trained on rotated windows too, for recordings other than HBS)."""
        p = bundled_checkpoint(name) if path is None else Path(path)
        ck = load_checkpoint(p)
        model = build_model(ck)
        meta = ck["meta"]
        return cls(model, obs_len=int(meta.get("obs_len", 6)), pred_len=int(meta.get("pred_len", 6)),
                   dt=float(meta.get("dt", 0.5)), name=str(p))

    def predict(self, positions, present, agent_class, targets) -> tuple[np.ndarray, np.ndarray]:
        """Forecast the target pedestrians.

        Args:
            positions: (B, obs_len, M, 2) float metres (0 where absent).
            present: (B, obs_len, M) bool.
            agent_class: (B, M) int (0 ped, 1 vehicle, 2 cyclist, -1 pad).
            targets: (B, M) bool, pedestrians to forecast (present at the last observed frame).

        Returns:
            mean (B, M, pred_len, 2) absolute metres and cov (B, M, pred_len, 2, 2) m^2 of the
            deterministic mean rollout; zeros for non-targets. All pedestrians present at the last
            observed frame are rolled out jointly (they are each other's neighbours).
        """
        if self._fast is not None:
            positions, present, agent_class, targets = _check_inputs(positions, present, agent_class, targets,
                                                                     self.obs_len)
            pos = np.where(present[..., None], positions, 0.0).astype(np.float32)
            vel = history_velocities(pos, present, self.dt)  # (B, O, M, 2), the one history definition
            mean, cov, _ = self._fast(pos, vel, present, agent_class.astype(np.int64), self.pred_len, self.dt)
            mean[~targets] = 0.0
            cov[~targets] = 0.0
            return mean.astype(np.float64), cov.astype(np.float64)
        pos, vel, pres, cls, tg = self._prepare(positions, present, agent_class, targets)
        with torch.inference_mode():
            mean, cov, _ = rollout(self.model, pos, vel, pres, cls, pred_len=self.pred_len, dt=self.dt)
        return self._finish(mean[0], cov[0], tg)


class ConstantVelocityPredictor(_Base):
    """Constant velocity from the last observed backward-difference velocity.

    The covariance is the linearised spread of a heading noise ``heading_std`` (radians) and a
    speed-factor noise ``speed_std``; the defaults are the values ``python -m predictor train
    --model constant-velocity`` fits on the HBS validation split (best-of-20 joint ADE)."""

    def __init__(self, *, obs_len: int = 6, pred_len: int = 6, dt: float = 0.5, heading_std: float = 0.1,
                 speed_std: float = 0.05):
        self.obs_len, self.pred_len, self.dt = obs_len, pred_len, dt
        self.config = ConstantVelocityConfig(heading_std, speed_std)

    def predict(self, positions, present, agent_class, targets) -> tuple[np.ndarray, np.ndarray]:
        """Same arguments and returns as :meth:`Predictor.predict`."""
        pos, vel, pres, cls, tg = self._prepare(positions, present, agent_class, targets)
        with torch.inference_mode():
            mean, cov, _ = constant_velocity(pos, vel, pres, cls, pred_len=self.pred_len, dt=self.dt,
                                             config=self.config)
        return self._finish(mean[0], cov[0], tg)
