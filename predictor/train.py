"""Training: teacher-forced bivariate-Gaussian NLL with precomputed grids, validation every epoch
(leak-free deterministic rollout ADE on the validation split selects the best epoch), atomic
per-epoch checkpoints and resume, then a validation-fitted variance scale (calibration).

Non-learned baselines are "trained" too: constant velocity fits its noise levels on validation
(best-of-20 joint ADE), linear regression has nothing to fit; both still write a checkpoint.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .baselines import ConstantVelocityConfig, constant_velocity
from .checkpoint import build_model, load_checkpoint, save_checkpoint
from .data.atomic import atomic_write_text
from .data.driving import FORECAST_HORIZON, HBS_PROTOCOL, reachable_frames, timeout_steps, windows_touching
from .errors import UsageError
from .history import add_observation_noise, history_velocities, rotate_positions, velocity_known
from .interaction import collision_grids, window_grids
from .metrics import SIGMA_MASS, mahalanobis_sq, select, trajectory_metrics
from .models import LEARNED_MODELS, ModelConfig, TrajectoryLSTM, bivariate_nll, position_nll
from .rollout import Protocol, rollout

#: "least-squares": a linear map from the 5 observed displacements to the 6 future ones (a diagnostic
#: baseline: on smoothed tracks it beats the learned models, and it shows how much they rely on that)
ALL_MODELS = ("linear", "constant-velocity", "least-squares") + LEARNED_MODELS

#: the env's HBS test scenarios, from the one driving protocol (predictor.data.driving.HBS_PROTOCOL)
ENV_EXCLUDED_CARS = tuple(sorted(HBS_PROTOCOL.excluded))
ENV_TEST_CARS = HBS_PROTOCOL.splits["test"]  # inclusive index range
#: frames after a car's last recorded frame that its scenario can read: the 15 s timeout margin (30 frames
#: at 2 Hz) and the forecast horizon of the last decision (predictor.data.driving.reach_end)
ENV_TAIL_FRAMES = timeout_steps(0.5) + FORECAST_HORIZON


#: validation noise levels (metres, Gaussian) whose mean deterministic ADE selects the epoch of a
#: noise-augmented run; fixed before any robust run was trained
SELECTION_NOISE_LEVELS = (0.0, 0.01, 0.02, 0.05)
SELECTION_NOISE_SEED = 12345
#: how a checkpoint's metadata (``augmentation``) states the rotation augmentation
ROTATION_AUGMENTATION = "every window rotated about the origin by a random angle"


@dataclass
class PredictorTrainConfig:
    """Optimisation settings (paper defaults: RMSprop, lr 1e-3, 200 epochs; gradient clipping).

    Noise augmentation (off by default): each training window's observed positions get Gaussian
    tracking noise of a per-window level (:class:`predictor.history.NoiseAugmentation`: with
    probability ``noise_zero_fraction`` none, otherwise ``noise_distribution`` on
    [``noise_min``, ``noise_max``] metres); velocities and grids are re-derived from the noisy
    positions. An augmented run selects its epoch on the mean validation ADE over
    :data:`SELECTION_NOISE_LEVELS` instead of the clean validation ADE.

    Rotation augmentation (``rotate``, off by default): every training window is rotated about the
    origin by a random angle, uniform on [0, 2 pi), all its agents and frames together, so that the
    model cannot learn the recording's walking directions (the interaction grids are unchanged).

    Fine-tuning (``init``, off by default): the model starts from the weights of a checkpoint of the
    same model (:func:`initial_model`; e.g. the bundled ``"pv-cg-rotated"``) instead of random ones,
    with a fresh optimiser; the epoch is selected and the variances are calibrated on the new data's
    validation split as for any run.
    """

    epochs: int = 200
    batch_size: int = 16
    lr: float = 1e-3
    grad_clip: float = 10.0
    seed: int = 0
    holdout: str = "none"  # "none" or "env-test": drop train/val windows overlapping env test scenarios
    loss: str = "rollout"  # "rollout" (default, see rollout_loss) or "teacher-forcing" (the paper's)
    noise_max: float = 0.0  # metres; 0 = no augmentation
    noise_min: float = 0.0  # metres
    noise_zero_fraction: float = 0.0
    noise_distribution: str = "uniform"  # "uniform" | "log-uniform"
    rotate: bool = False  # a random rotation of every training window
    init: str = ""  # fine-tuning: start from this checkpoint's weights (a bundled name or a path); "" = random
    device: str = "cpu"

    def augmentation(self):
        from .history import NoiseAugmentation

        return NoiseAugmentation(self.noise_max, self.noise_zero_fraction, self.noise_distribution, self.noise_min)



# ---------------------------------------------------------------------- data
class Tensors:
    """A WindowSet as torch tensors plus teacher-forcing grids (computed once per dataset).

    Velocities are not taken from the recording: they are re-derived from each window's own positions
    by :func:`predictor.history.history_velocities` (causal, 0 at a window's first frame and at an
    agent's first frame in it), so training and evaluation read exactly the history that
    :meth:`predictor.inference.Predictor.predict` reads online.
    """

    def __init__(self, windows, model_config: ModelConfig | None = None, device: str | torch.device = "cpu"):
        cfg = model_config or ModelConfig()
        self.device = torch.device(device)
        self.windows = windows
        self.model_config = cfg
        self.dt = float(windows.dt)
        self.obs_len, self.pred_len = windows.obs_len, windows.pred_len
        pos = np.ascontiguousarray(windows.positions)
        pres = np.ascontiguousarray(windows.present)
        vel = history_velocities(pos, pres, self.dt).astype(np.float32)
        self.positions = torch.from_numpy(pos)
        self.velocities = torch.from_numpy(vel)
        self.present = torch.from_numpy(pres)
        self.agent_class = torch.from_numpy(windows.agent_class.astype(np.int64))
        self.is_target = torch.from_numpy(windows.is_target)
        self.slots = torch.from_numpy((windows.agent_index >= 0).sum(1))
        self.ped_grid, self.veh_grid = window_grids(windows, cfg.ped_spec(), cfg.veh_spec(), velocities=vel)

    def __len__(self) -> int:
        return self.positions.shape[0]

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """Windows ``idx`` (slots trimmed to the batch's largest window), on :attr:`device`."""
        m = int(self.slots[idx].max()) if len(idx) else 0
        out = {
            "positions": self.positions[idx, :, :m],
            "velocities": self.velocities[idx, :, :m],
            "present": self.present[idx, :, :m],
            "agent_class": self.agent_class[idx, :m],
            "is_target": self.is_target[idx, :m],
            "ped_grid": self.ped_grid[idx, :, :m],
            "veh_grid": self.veh_grid[idx, :, :m],
        }
        if self.device.type != "cpu":
            out = {k: v.to(self.device) for k, v in out.items()}
        return out

    def noisy_batch(self, idx: torch.Tensor, sigma: np.ndarray, rng: np.random.Generator,
                    model: str = "gaussian") -> dict[str, torch.Tensor]:
        """:meth:`batch` with observation noise on the observed frames of every agent (training
        augmentation): ``sigma`` (B,) metres per window; velocities and the observed frames' grids are
        re-derived from the noisy positions (the future, i.e. the targets, stays clean)."""
        b = self.batch(idx)
        O = self.obs_len
        if not np.any(sigma > 0):
            return b
        pos = b["positions"].cpu().numpy().copy()
        pres = b["present"].cpu().numpy()
        pos[:, :O] = add_observation_noise(pos[:, :O], pres[:, :O], sigma, rng, model=model)
        vel = history_velocities(pos, pres, self.dt)
        b["positions"], b["velocities"] = torch.from_numpy(pos).to(self.device), torch.from_numpy(vel).to(self.device)
        cfg = self.model_config
        if cfg.uses_ped_grid or cfg.uses_veh_grid:
            gp, gv = collision_grids(b["positions"][:, :O], b["velocities"][:, :O], b["present"][:, :O],
                                     b["agent_class"].unsqueeze(1),
                                     cfg.ped_spec(), cfg.veh_spec(), which=(cfg.uses_ped_grid, cfg.uses_veh_grid))
            # only the observed frames' grids are read by the rollout loss; the future ones are recomputed
            # from the model's own rollout
            if gp is not None:
                b["ped_grid"] = torch.cat([gp, b["ped_grid"][:, O:]], 1)
            if gv is not None:
                b["veh_grid"] = torch.cat([gv, b["veh_grid"][:, O:]], 1)
        return b


def env_holdout_windows(recording, windows) -> np.ndarray:
    """(W,) bool: windows overlapping the frames the env's HBS test scenarios can read.

    The frames come from the driving protocol (:func:`predictor.data.driving.reachable_frames`): a
    test car's first frame to its last + the timeout margin + the forecast horizon.
    """
    masks = reachable_frames(recording, HBS_PROTOCOL, "test")
    return windows_touching(masks, windows.start, windows.seq_len, getattr(windows, "scene_index", None))


def check_windows_match(ckpt: dict, windows) -> None:
    """Refuse windows at another rate or of other lengths than a checkpoint was trained on.

    Raises:
        predictor.data.RateMismatch: the rate differs (beyond :data:`predictor.data.RATE_TOLERANCE`); the
            message says how to resample.
        UsageError: obs_len / pred_len differ.
    """
    from .data import check_rate

    meta = ckpt.get("meta", {})
    where = ckpt.get("path", "the checkpoint")
    if "dt" in meta:
        check_rate(float(windows.dt), float(meta["dt"]), what=f"checkpoint {where}", source=windows.source)
    for key, have in (("obs_len", windows.obs_len), ("pred_len", windows.pred_len)):
        if key in meta and int(meta[key]) != int(have):
            raise UsageError(f"checkpoint {where} was trained with {key}={int(meta[key])} frames, "
                             f"the windows have {key}={int(have)}")


def _one_dataset_splits(ds, holdout: str):
    from .data import build_windows, split_windows

    ws = build_windows(ds)
    sp = split_windows(ws, ds)
    train_idx, val_idx = sp.train, sp.val
    note = f"{ds.name}: " + sp.describe()
    if holdout == "env-test":
        if ds.name != "hbs" or len(ds.scenes) != 1:
            raise UsageError("--holdout env-test is defined for HBS (the env's published test scenarios), "
                             f"not for {ds.name!r}")
        rec = ds.scenes[0]
        drop = env_holdout_windows(rec, ws)
        # every validation window overlaps the env test scenarios (they are late in HBS), so the
        # validation split is re-cut: the last 10 % (by start frame) of the remaining windows,
        # training windows ending before the first validation window starts
        rest = np.sort(np.concatenate([train_idx, val_idx])[~drop[np.concatenate([train_idx, val_idx])]])
        starts = ws.start[rest]
        cut = starts[int(np.floor(0.9 * len(rest)))]
        val_idx = rest[starts >= cut]
        train_idx = rest[starts + ws.seq_len <= cut]
        note += (
            f"; env-test holdout (no train/val window overlaps the frames a test episode of the env can reach): "
            f"train {len(train_idx)} windows, val {len(val_idx)} windows (last 10 % of the remaining ones)"
        )
    elif holdout != "none":
        raise UsageError(f"unknown holdout {holdout!r}; expected 'none' or 'env-test'")
    return ws.subset(train_idx), ws.subset(val_idx), ws.subset(sp.test), note


def load_splits(holdout: str = "none", data="hbs", *, scene: str | None = None, resample_hz: float | None = None,
                download: bool = True):
    """The windows of a dataset split into train / validation / test, optionally holding out the env's
    test-scenario frames (HBS only).

    Args:
        data: anything :func:`predictor.data.load_dataset` takes ("hbs", "dut", a CSV path, a
            Dataset, ...); ``None`` = "hbs". Several names joined with "+" (``"hbs+dut"``) train on
            all of them: each is split by its own rule and the parts are joined (all at one rate).

    Returns:
        (datasets (list), train WindowSet, validation WindowSet, test WindowSet, a note describing the split).
    """
    from .data import check_rate, load_dataset
    from .data.windows import concatenate_windows

    specs = data.split("+") if isinstance(data, str) and "+" in data and not Path(data).exists() else [data]
    datasets = [load_dataset("hbs" if spec is None else spec, scene=scene, resample_hz=resample_hz, download=download)
                for spec in specs]
    for ds in datasets[1:]:
        check_rate(ds.dt, datasets[0].dt, what=f"dataset {datasets[0].name!r}", source=ds.name)
    parts = [_one_dataset_splits(ds, holdout) for ds in datasets]
    if len(parts) == 1:
        tr, va, te, note = parts[0]
        return datasets, tr, va, te, note
    join = lambda k: concatenate_windows([p[k] for p in parts])  # noqa: E731
    return datasets, join(0), join(1), join(2), "; ".join(p[3] for p in parts)


# ---------------------------------------------------------------------- learned models
def compact_agents(b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Pack the pedestrians of a batch into one pseudo-window (1, T, N): no padding rows.

    Only for models without social pooling (their agents do not read each other's state; the
    grids were computed beforehand on the full windows)."""
    keep = (b["present"] & (b["agent_class"] == 0).unsqueeze(1))[:, :-1].any(1)  # (B, M)
    out = {}
    for k, v in b.items():
        out[k] = v[keep].unsqueeze(0) if v.dim() == 2 else v.transpose(1, 2)[keep].transpose(0, 1).unsqueeze(0)
    return out


def teacher_forced_loss(model: TrajectoryLSTM, b: dict[str, torch.Tensor], dt: float) -> torch.Tensor:
    """Mean NLL of the next displacement of every pedestrian present in two consecutive frames."""
    pres = b["present"]
    is_ped = (b["agent_class"] == 0).unsqueeze(1)
    active = pres & is_ped & velocity_known(pres)
    disp = b["velocities"] * dt
    raw = model(disp[:, :-1], b["ped_grid"][:, :-1], b["veh_grid"][:, :-1], b["positions"][:, :-1],
                b["velocities"][:, :-1], active[:, :-1])
    mask = active[:, :-1] & pres[:, 1:]
    nll = bivariate_nll(raw, disp[:, 1:])
    return (nll * mask).sum() / mask.sum().clamp(min=1)


def _time_slice(b: dict[str, torch.Tensor], stop: int) -> dict[str, torch.Tensor]:
    return {k: (v[:, :stop] if v.dim() >= 3 else v) for k, v in b.items()}


def rollout_loss(model: TrajectoryLSTM, b: dict[str, torch.Tensor], dt: float, obs_len: int) -> torch.Tensor:
    """NLL of the targets' true future positions under the model's own leak-free mean rollout,
    plus the teacher-forced next-displacement NLL of the observed frames (computed in the same pass).

    Teacher forcing alone gives a model that is excellent one step ahead and diverges when fed its
    own outputs (measured on HBS: 0.03 m one-step error, ADE worse than constant velocity after
    rollout). Back-propagating through the deterministic rollout trains the forecast that is
    evaluated; the position Gaussian (sum of the step covariances) is what calibration measures.
    """
    O = obs_len
    raws: list = []
    mean, cov, _ = rollout(
        model,
        b["positions"][:, :O],
        b["velocities"][:, :O],
        b["present"][:, :O],
        b["agent_class"],
        pred_len=b["positions"].shape[1] - O,
        dt=dt,
        obs_grids=(b["ped_grid"][:, :O], b["veh_grid"][:, :O]),
        obs_raw=raws,
    )
    true = b["positions"][:, O:].transpose(1, 2)
    nll = position_nll(mean[0], cov[0], true)  # (B, M, P)
    # teacher-forced next-displacement NLL of the observed frames (same pass)
    raw = torch.stack(raws[:-1], 1)  # (B, O-1, M, 5)
    pres = b["present"][:, :O]
    act = pres & (b["agent_class"] == 0).unsqueeze(1) & velocity_known(pres)
    mask = act[:, :-1] & pres[:, 1:]
    tf = (bivariate_nll(raw, b["velocities"][:, 1:O] * dt) * mask).sum() / mask.sum().clamp(min=1)
    return nll[b["is_target"]].mean() + tf


def training_loss(model: TrajectoryLSTM, b: dict[str, torch.Tensor], dt: float, obs_len: int,
                  loss: str) -> torch.Tensor:
    """"teacher-forcing": next-displacement NLL over all frames (the paper's); "rollout":
    teacher-forced NLL over the observed frames plus :func:`rollout_loss` over the horizon."""
    social = model.config.social
    if loss == "teacher-forcing":
        return teacher_forced_loss(model, b if social else compact_agents(b), dt)
    if loss != "rollout":
        raise ValueError(f"unknown loss {loss!r}; expected 'rollout' or 'teacher-forcing'")
    return rollout_loss(model, b, dt, obs_len)


def predict_tensors(
    model, data: Tensors, idx: torch.Tensor, *, n_samples: int = 0, generator=None, protocol: Protocol = Protocol(),
    sampling: str = "coherent"
) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """Forecast windows ``idx`` from their observed frames only (the future is passed solely for
    the reference-code switches). Returns (mean (S, B, M, P, 2), cov, batch)."""
    b = data.batch(idx)
    O = data.obs_len
    fut = None
    if protocol.reads_future:
        fut = (b["positions"][:, O:], b["velocities"][:, O:], b["present"][:, O:])
    grids = None
    if not protocol.ignore_overlapping:
        grids = (b["ped_grid"][:, :O], b["veh_grid"][:, :O])
    mean, cov, _ = rollout(
        model,
        b["positions"][:, :O],
        b["velocities"][:, :O],
        b["present"][:, :O],
        b["agent_class"],
        pred_len=data.pred_len,
        dt=data.dt,
        n_samples=n_samples,
        generator=generator,
        protocol=protocol,
        future=fut,
        obs_grids=grids,
        sampling=sampling,
    )
    return mean, cov, b


def noisy_validation_sets(val_ws, model_config: ModelConfig, levels=SELECTION_NOISE_LEVELS,
                          seed: int = SELECTION_NOISE_SEED, device="cpu") -> dict[float, "Tensors"]:
    """The validation windows at each noise level of the robust selection rule (fixed seed)."""
    from .history import noisy_windows

    return {lv: Tensors(noisy_windows(val_ws, lv, seed=seed), model_config, device) for lv in levels}


def validate(model, data: Tensors, batch_size: int = 128) -> dict[str, float]:
    """Teacher-forced NLL and deterministic leak-free rollout ADE/FDE on ``data``."""
    model.eval()
    losses, ades, fdes, ws = [], [], [], []
    with torch.inference_mode():
        for s in range(0, len(data), batch_size):
            idx = torch.arange(s, min(s + batch_size, len(data)))
            b = data.batch(idx)
            if not model.config.social:
                b = compact_agents(b)
            losses.append(float(teacher_forced_loss(model, b, data.dt)) * len(idx))
            mean, _, b = predict_tensors(model, data, idx)
            O = data.obs_len
            m = trajectory_metrics(mean[0], b["positions"][:, O:].transpose(1, 2), b["is_target"],
                                   b["positions"][:, O - 1], data.dt)
            ades.append(m["ade"] * len(idx))
            fdes.append(m["fde"] * len(idx))
            ws.append(len(idx))
    n = sum(ws)
    return {"val_nll": sum(losses) / n, "val_ade": sum(ades) / n, "val_fde": sum(fdes) / n}


def fit_variance_scale(model, data: Tensors, grid: np.ndarray | None = None) -> list[float]:
    """Per-horizon-step factor on the predicted position covariance, fitted on ``data`` (the
    validation split) to minimise the summed |calibration error| at 1, 2 and 3 sigma of the
    deterministic rollout. Returns one factor per predicted step."""
    grid = np.exp(np.linspace(np.log(0.1), np.log(100.0), 121)) if grid is None else grid
    old = list(model.config.variance_scale)
    model.config.variance_scale = [1.0] * data.pred_len
    m2s, wts = [], []
    with torch.inference_mode():
        for s in range(0, len(data), 256):
            idx = torch.arange(s, min(s + 256, len(data)))
            mean, cov, b = predict_tensors(model, data, idx)
            true = b["positions"][:, data.obs_len :].transpose(1, 2)
            m2 = mahalanobis_sq(mean[0], cov[0], true)  # (B, M, P)
            tg = b["is_target"]
            # weights as in the metric: mean over a window's targets, then over windows
            w = (tg.float() / tg.sum(1, keepdim=True).clamp(min=1)).expand_as(tg)
            m2s.append(m2[tg])
            wts.append(w[tg])
    model.config.variance_scale = old
    m2 = torch.cat(m2s)  # (N, P)
    w = torch.cat(wts)
    w = w / w.sum()
    scales = []
    for k in range(m2.shape[1]):
        errs = []
        for g in grid:
            r = m2[:, k] / g
            errs.append(sum(abs(float(((r <= j * j).float() * w).sum()) - mass) for j, mass in SIGMA_MASS.items()))
        scales.append(float(grid[int(np.argmin(errs))]))
    return scales


#: the sample_scale values :func:`fit_sample_scale` tries.
SAMPLE_SCALE_GRID = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.25, 1.5)


def best_of_n_joint_ade(model, data: Tensors, *, n_samples: int = 20, seed: int = 0, batch_size: int = 64) -> float:
    """Best-of-``n_samples`` joint ADE (metres) of the model's coherent sampled rollouts on ``data``,
    averaged like the evaluation: mean over a window's targets, then over windows with targets.
    The generator is seeded with ``seed`` once, so the value is deterministic."""
    from .metrics import _window_mean, agent_errors

    gen = torch.Generator().manual_seed(seed)
    O = data.obs_len
    total, count = 0.0, 0
    with torch.inference_mode():
        for s in range(0, len(data), batch_size):
            idx = torch.arange(s, min(s + batch_size, len(data)))
            mean, _, b = predict_tensors(model, data, idx, n_samples=n_samples, generator=gen)
            true = b["positions"][:, O:].transpose(1, 2)
            mask = b["is_target"]
            ade, _ = agent_errors(select(mean, true, mask, "joint"), true)  # (B, M)
            has = mask.any(-1)
            win = _window_mean(ade, mask)
            total += float(win[has].sum())
            count += int(has.sum())
    return total / count if count else math.nan


def fit_sample_scale(model, val_data: Tensors, n_samples: int = 20, seed: int = 0,
                     grid=SAMPLE_SCALE_GRID) -> tuple[float, dict[float, float]]:
    """Grid-search the model's ``sample_scale`` (factor on the coherent sampling noise) on the
    validation split for the lowest best-of-``n_samples`` joint ADE, as the constant-velocity
    noise is fitted (:func:`fit_constant_velocity`).

    Every grid value uses the same sampling seed (common random numbers), so the result is
    deterministic for a fixed ``seed``; ties go to the smaller value. The model's config is left
    as it was. Returns (best scale, {scale: validation best-of-N joint ADE in metres}).
    """
    if not len(grid):
        raise ValueError("fit_sample_scale needs a non-empty grid")
    old = model.config.sample_scale
    scores: dict[float, float] = {}
    try:
        for g in grid:
            model.config.sample_scale = float(g)
            scores[float(g)] = best_of_n_joint_ade(model, val_data, n_samples=n_samples, seed=seed)
    finally:
        model.config.sample_scale = old
    best = min(scores, key=lambda g: (scores[g], g))
    return best, scores


SAMPLE_SCALE_NOTE = "validation split, best-of-20 joint ADE"


def calibrate_model(model, val_data: Tensors, *, keep_variance_scale: bool = False,
                    seed: int = 0) -> tuple[list[float], float, dict[float, float]]:
    """Fit ``variance_scale`` (calibration, :func:`fit_variance_scale`) and then ``sample_scale``
    (:func:`fit_sample_scale`) on the validation data and set both in ``model.config``.

    Returns (variance_scale, sample_scale, {scale: validation best-of-20 joint ADE})."""
    if not keep_variance_scale:
        model.config.variance_scale = fit_variance_scale(model, val_data)
    scale, scores = fit_sample_scale(model, val_data, seed=seed)
    model.config.sample_scale = scale
    return list(model.config.variance_scale), scale, scores


def calibrate_checkpoint(path: str | Path, *, data: str | None = None, keep_variance_scale: bool = False, log=print,
                         scene: str | None = None, resample_hz: float | None = None, download: bool = True) -> dict:
    """Refit ``variance_scale`` and ``sample_scale`` of a learned checkpoint on the validation split
    of its own holdout setting (``meta["holdout"]``, else the one in ``meta["train_config"]``) and
    rewrite the file atomically; weights, other metadata and any training state are kept.

    Returns the new checkpoint's config.

    Raises:
        CheckpointError: unreadable file or not a learned model.
    """
    from .checkpoint import CheckpointError

    path = Path(path)
    ck = load_checkpoint(path)
    if ck["kind"] != "learned":
        raise CheckpointError(f"{path} holds a {ck['kind']!r} model; only learned checkpoints have "
                              "variance_scale/sample_scale to calibrate")
    model = build_model(ck)
    meta = dict(ck["meta"])
    holdout = meta.get("holdout")
    if holdout is None:
        try:
            holdout = json.loads(meta.get("train_config", "{}")).get("holdout", "none")
        except (TypeError, ValueError) as exc:
            raise CheckpointError(f"{path}: meta field 'train_config' is not valid JSON: {exc}") from exc
    if data is None:
        data = meta.get("data") or "hbs"
    _, _, val_ws, _, note = load_splits(str(holdout), data, scene=scene, resample_hz=resample_hz, download=download)
    check_windows_match(ck, val_ws)
    val = Tensors(val_ws, model.config)
    old_vs, old_ss = list(model.config.variance_scale), model.config.sample_scale
    vs, ss, scores = calibrate_model(model, val, keep_variance_scale=keep_variance_scale)
    meta.update(
        {
            "variance_scale_fitted_on": (meta.get("variance_scale_fitted_on", "validation split")
                                         if keep_variance_scale else "validation split"),
            "sample_scale_fitted_on": SAMPLE_SCALE_NOTE,
            "sample_scale_val_ade": json.dumps({f"{k:g}": round(v, 6) for k, v in scores.items()}),
            "calibrated_on_split": note,
        }
    )
    save_checkpoint(path, kind="learned", config=model.config.to_dict(), state_dict=model.state_dict(), meta=meta,
                    training=ck.get("training"))
    log(
        f"{path}: holdout {holdout}, {len(val_ws)} validation windows; variance_scale "
        f"{['%.3g' % v for v in old_vs]} -> {['%.3g' % v for v in vs]}"
        + (" (kept)" if keep_variance_scale else "")
        + f"; sample_scale {old_ss:g} -> {ss:g} (val best-of-20 joint ADE {scores[ss]:.4f}; "
        f"at 1.0: {scores.get(1.0, float('nan')):.4f})"
    )
    return model.config.to_dict()


def initial_model(init: str, model_name: str, train_ws) -> tuple[TrajectoryLSTM, dict]:
    """The model a fine-tuning run starts from, and what its checkpoint records about it.

    ``init``: a bundled checkpoint name (``"pv-cg-rotated"``, ...) or a checkpoint path, of the learned
    model ``model_name``, trained on windows of ``train_ws``'s lengths and rate. Its architecture and
    weights are kept; its fitted variance and sample scales are reset (the run refits them on its own
    validation split). Raises :class:`UsageError` naming the checkpoint and what does not match."""
    import hashlib

    from .evaluate import resolve_checkpoint_path  # lazy: evaluate imports this module
    from .inference import BUNDLED

    path = Path(resolve_checkpoint_path(init))
    if not path.is_file():
        raise UsageError(f"--init {init}: no such checkpoint file (or bundled name: {', '.join(BUNDLED)})")
    ck = load_checkpoint(path)
    got = ck["config"].get("model") if ck["kind"] == "learned" else ck["kind"]
    if got != model_name:
        raise UsageError(f"--init {init}: a {got!r} checkpoint; fine-tuning --model {model_name} needs a "
                         f"{model_name!r} one")
    meta = ck.get("meta", {})
    for key, want in (("obs_len", train_ws.obs_len), ("pred_len", train_ws.pred_len), ("dt", float(train_ws.dt))):
        have = meta.get(key)
        if have is not None and not math.isclose(float(have), float(want), rel_tol=1e-6):
            raise UsageError(f"--init {init}: trained with {key}={have}, the data has {key}={want}"
                             + ("; resample the data to the checkpoint's rate (--resample HZ)" if key == "dt" else ""))
    model = build_model({**ck, "config": {**ck["config"], "variance_scale": [1.0] * train_ws.pred_len,
                                          "sample_scale": 1.0}})
    model.train()  # build_model returns it in eval mode
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    return model, {"init": f"{init} (sha256 {sha[:16]})", "init_data": str(meta.get("data", ""))}


def train_learned(
    model_name: str,
    out_dir: str | Path,
    *,
    train_ws,
    val_ws,
    config: PredictorTrainConfig,
    model_config: ModelConfig | None = None,
    resume: bool = False,
    progress: bool = True,
    meta: dict | None = None,
    log=print,
) -> Path:
    """Train one learned model; writes ``last.pt`` every epoch and ``best.pt`` (best val ADE).

    Returns the path of ``best.pt`` (with the fitted variance scale in its config).
    """
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mcfg = model_config or ModelConfig(model=model_name, variance_scale=[1.0] * train_ws.pred_len)
    initial, init_meta = (None, {})
    if config.init:
        initial, init_meta = initial_model(config.init, model_name, train_ws)
        mcfg = initial.config  # its architecture and grids; variances refitted below
    t0 = time.perf_counter()
    device = torch.device(config.device)
    train = Tensors(train_ws, mcfg, device)
    val = Tensors(val_ws, mcfg, device)
    aug = config.augmentation()
    noisy_val = noisy_validation_sets(val_ws, mcfg, device=device) if aug.active else None
    feat_s = time.perf_counter() - t0
    torch.manual_seed(config.seed)
    model = (initial if initial is not None else TrajectoryLSTM(mcfg)).to(device)
    opt = torch.optim.RMSprop(model.parameters(), lr=config.lr)
    start_epoch, best, history = 0, math.inf, []
    last_path, best_path = out / "last.pt", out / "best.pt"
    if resume and last_path.is_file():
        ck = load_checkpoint(last_path)
        model = build_model(ck).to(device)
        opt = torch.optim.RMSprop(model.parameters(), lr=config.lr)
        opt.load_state_dict(ck["training"]["optimizer"])
        start_epoch = int(ck["training"]["epoch"]) + 1
        best = float(ck["training"]["best"])
        history = json.loads(ck["training"]["history"])
        log(f"resumed from {last_path} at epoch {start_epoch}")
    base_meta = {
        "model": model_name,
        "seed": config.seed,
        "train_config": json.dumps(config.__dict__),
        "train_windows": len(train_ws),
        "val_windows": len(val_ws),
        **init_meta,
        **(meta or {}),
    }
    n = len(train)
    bar = tqdm(range(start_epoch, config.epochs), disable=not progress, desc=model_name, unit="epoch")
    for epoch in bar:
        model.train()
        te = time.perf_counter()
        g = torch.Generator().manual_seed(config.seed * 100003 + epoch)
        order = torch.randperm(n, generator=g)
        tot, cnt = 0.0, 0
        noise_rng = np.random.default_rng([config.seed, epoch, 7])
        rotate_rng = np.random.default_rng([config.seed, epoch, 11])
        for s in range(0, n, config.batch_size):
            idx = order[s : s + config.batch_size]
            if aug.active:
                b = train.noisy_batch(idx, aug.sample(len(idx), noise_rng), noise_rng, aug.model)
            else:
                b = train.batch(idx)
            if config.rotate:  # grids are invariant under rotation: positions and velocities only
                angles = rotate_rng.uniform(0.0, 2 * math.pi, len(idx))
                b["positions"] = rotate_positions(b["positions"], angles)
                b["velocities"] = rotate_positions(b["velocities"], angles)
            loss = training_loss(model, b, train.dt, train.obs_len, config.loss)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            tot += float(loss.detach())
            cnt += 1
        v = validate(model, val)
        if noisy_val is not None:
            # the robust selection rule: mean deterministic validation ADE over the noise levels
            per_level = {lv: (v if lv == 0 else validate(model, d)) for lv, d in noisy_val.items()}
            v["val_ade_noise"] = {f"{lv:g}": round(r["val_ade"], 6) for lv, r in per_level.items()}
            v["val_selection"] = float(np.mean([r["val_ade"] for r in per_level.values()]))
        else:
            v["val_selection"] = v["val_ade"]
        rec = {"epoch": epoch, "train_nll": tot / max(cnt, 1), **v, "epoch_s": time.perf_counter() - te}
        history.append(rec)
        improved = v["val_selection"] < best
        if improved:
            best = v["val_selection"]
            save_checkpoint(best_path, kind="learned", config=mcfg.to_dict(), state_dict=model.state_dict(),
                            meta={**base_meta, "epoch": epoch, **v})
        save_checkpoint(
            last_path,
            kind="learned",
            config=mcfg.to_dict(),
            state_dict=model.state_dict(),
            meta={**base_meta, "epoch": epoch},
            training={"optimizer": opt.state_dict(), "epoch": epoch, "best": best, "history": json.dumps(history)},
        )
        bar.set_postfix(train=f"{rec['train_nll']:.3f}", val_ade=f"{v['val_ade']:.3f}",
                        select=f"{v['val_selection']:.3f}", best=f"{best:.3f}")
        log(json.dumps(rec))
    # calibration on validation (on the CPU: small, and its sampling must not depend on the device)
    ck = load_checkpoint(best_path)
    model = build_model(ck)
    scale, sample_scale, scores = calibrate_model(model, Tensors(val_ws, mcfg) if device.type != "cpu" else val, seed=0)
    cfg = dict(ck["config"], variance_scale=scale, sample_scale=sample_scale)
    wall = sum(h["epoch_s"] for h in history)
    save_checkpoint(
        best_path,
        kind="learned",
        config=cfg,
        state_dict=model.state_dict(),
        meta={
            **ck["meta"],
            "variance_scale_fitted_on": "validation split",
            "sample_scale_fitted_on": SAMPLE_SCALE_NOTE,
            "sample_scale_val_ade": json.dumps({f"{k:g}": round(v, 6) for k, v in scores.items()}),
            "epochs_trained": len(history),
            "train_wall_s": round(wall, 1),
            "feature_s": round(feat_s, 2),
        },
    )
    atomic_write_text(out / "history.json", json.dumps(history, indent=1))
    log(
        f"best epoch {ck['meta']['epoch']} val_ade {ck['meta']['val_ade']:.4f}; "
        f"variance scale {['%.2f' % s for s in scale]}; "
        f"sample scale {sample_scale:g} (val best-of-20 joint ADE {scores[sample_scale]:.4f})"
    )
    return best_path


# ---------------------------------------------------------------------- baselines
def fit_constant_velocity(val_ws, n_samples: int = 20, seed: int = 0) -> tuple[ConstantVelocityConfig, float]:
    """Grid-search the noise of the noisy constant-velocity model on validation (best-of-N joint ADE)."""
    data = Tensors(val_ws)
    O = data.obs_len
    idx = torch.arange(len(data))
    b = data.batch(idx)
    true = b["positions"][:, O:].transpose(1, 2)
    best = (math.inf, ConstantVelocityConfig())
    for hs in (0.05, 0.1, 0.15, 0.2, 0.3, 0.4):
        for ss in (0.05, 0.1, 0.2, 0.3):
            cfg = ConstantVelocityConfig(hs, ss)
            g = torch.Generator().manual_seed(seed)
            mean, _, _ = constant_velocity(b["positions"][:, :O], b["velocities"][:, :O], b["present"][:, :O],
                                           b["agent_class"], pred_len=data.pred_len, dt=data.dt, n_samples=n_samples,
                                           config=cfg, generator=g)
            ade = trajectory_metrics(select(mean, true, b["is_target"], "joint"), true, b["is_target"],
                                     b["positions"][:, O - 1], data.dt)["ade"]
            if ade < best[0]:
                best = (ade, cfg)
    return best[1], best[0]


def fit_least_squares(train_ws, augmentation=None, *, draws: int = 8, seed: int = 0):
    """Fit the least-squares map (:func:`predictor.baselines.least_squares_map`) on the training
    windows' targets: observed displacements -> future displacements. With an active
    ``augmentation`` the inputs are ``draws`` noisy copies of every window (the same noise scheme as
    the learned models' augmentation), which is the map a tracker's noise allows."""
    from .baselines import displacement_features, fit_least_squares_map

    O = train_ws.obs_len
    rng = np.random.default_rng([seed, 11])
    active = augmentation is not None and augmentation.active
    xs, ys = [], []
    for _ in range(draws if active else 1):
        pos = np.array(train_ws.positions, copy=True)
        if active:
            sig = augmentation.sample(len(train_ws), rng)
            pos[:, :O] = add_observation_noise(pos[:, :O], train_ws.present[:, :O], sig, rng, model=augmentation.model)
        vel = torch.from_numpy(history_velocities(pos, train_ws.present, train_ws.dt))
        tg = torch.from_numpy(train_ws.is_target)
        x = displacement_features(vel[:, :O], train_ws.dt)[tg]  # (N, 2 (O-1))
        fut = torch.from_numpy(train_ws.positions[:, O - 1 :]).transpose(1, 2)  # (W, M, P + 1, 2), clean
        # the future displacements start from the (possibly noisy) last observed position
        fut = fut.clone()
        fut[:, :, 0] = torch.from_numpy(pos[:, O - 1])
        y = (fut[:, :, 1:] - fut[:, :, :-1])[tg].reshape(int(tg.sum()), -1)
        xs.append(x)
        ys.append(y)
    return fit_least_squares_map(torch.cat(xs), torch.cat(ys))


def _git_commit() -> str:
    import subprocess

    try:
        here = Path(__file__).resolve().parent
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=5).stdout.strip()
    except Exception:
        return ""


def train(model_name: str, out_dir: str | Path, config: PredictorTrainConfig, *, resume: bool = False,
          progress: bool = True, data="hbs", scene: str | None = None, resample_hz: float | None = None,
          download: bool = True, log=print, windows=None) -> Path:
    """Train ``model_name`` (any of :data:`ALL_MODELS`) on a dataset's training split, selecting on its
    validation split (``data``: see :func:`load_splits`, e.g. "hbs", "dut", "hbs+dut", a CSV path), or
    on ``windows`` = (train WindowSet, validation WindowSet, a note) for your own windows.

    Returns the path of ``best.pt``. The checkpoint records the data, its rate and the window lengths."""
    torch.set_num_threads(1)
    if model_name not in ALL_MODELS:
        raise UsageError(f"unknown model {model_name!r}; expected one of {', '.join(ALL_MODELS)}")
    if windows is None:
        datasets, train_ws, val_ws, _, note = load_splits(config.holdout, data, scene=scene, resample_hz=resample_hz,
                                                          download=download)
        data_name = "+".join(ds.name for ds in datasets)
    else:
        train_ws, val_ws, note = windows
        data_name = train_ws.source
    log(f"data: {note}")
    if len(train_ws) == 0 or len(val_ws) == 0:
        raise UsageError(f"need training and validation windows, got {len(train_ws)} and {len(val_ws)} ({note})")
    meta = {"data": data_name, "scene": scene or "", "split": note, "holdout": config.holdout,
            "code_commit": _git_commit(), "obs_len": train_ws.obs_len, "pred_len": train_ws.pred_len,
            "dt": float(train_ws.dt),
            "history": "obs_len frames; causal backward-difference velocities, 0 where unknown (predictor.history)",
            "augmentation": config.augmentation().describe()
            + (f"; {ROTATION_AUGMENTATION}" if config.rotate else "")}
    out = Path(out_dir)
    if model_name == "linear":
        return save_checkpoint(out / "best.pt", kind="linear", config={"model": "linear"},
                               meta={**meta, "model": "linear", "seed": config.seed})
    if model_name == "least-squares":
        aug = config.augmentation()
        w, bias = fit_least_squares(train_ws, aug, seed=config.seed)
        log(f"least-squares map fitted on {len(train_ws)} training windows (augmentation: {aug.describe()})")
        return save_checkpoint(out / "best.pt", kind="least-squares", config={"model": "least-squares"},
                               state_dict={"weights": w, "bias": bias},
                               meta={**meta, "model": "least-squares", "seed": config.seed,
                                     "train_config": json.dumps(config.__dict__), "augmentation": aug.describe()})
    if model_name == "constant-velocity":
        cv, ade = fit_constant_velocity(val_ws, seed=config.seed)
        log(f"constant velocity noise fitted on validation: {cv} (val best-of-20 joint ADE {ade:.4f})")
        return save_checkpoint(out / "best.pt", kind="constant-velocity",
                               config={"model": "constant-velocity", **cv.to_dict()},
                               meta={**meta, "model": "constant-velocity", "seed": config.seed,
                                     "val_best_of_20_ade": ade})
    mcfg = ModelConfig(model=model_name, variance_scale=[1.0] * train_ws.pred_len)
    return train_learned(model_name, out, train_ws=train_ws, val_ws=val_ws, config=config, model_config=mcfg,
                         resume=resume, progress=progress, meta=meta, log=log)
