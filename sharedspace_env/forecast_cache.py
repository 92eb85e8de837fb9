"""Forecasts at batch speed for the batched core (:mod:`sharedspace_env.core`).

- :class:`BatchPredictor`: ``Predictor.predict`` over many scenes in ONE call, each scene's forecasts
  bit-identical to a call with that scene alone (what the single env makes). The bundled PCG models
  run on the predictor's numpy fast path, whose matrix products go through torch's BLAS; that BLAS
  rounds a row differently in calls of fewer than a few rows, and for some weights by the row's
  place in the call, so each scene's rows are multiplied as its own call would multiply them. The
  rule is measured once per weight matrix on this machine (:func:`kernel_profile`); where none holds,
  each scene gets its own call (exact, slower).
- :class:`PCGForecastTable`: the ego-independent (``pcg_cached``) forecasts precomputed for the whole
  recording: every frame, every present pedestrian, with the model's 6-frame history, in batched
  calls. The scene of a frame is every agent present at it; while a scenario's own car is present
  its scenario sees the scene without it (the env replaces that car by the ego), so those frames are
  also forecast once per car. Cached on disk (``<user cache>/sharedspace/forecasts/*.npz``, atomic)
  keyed by the model's content hash, the recording's fingerprint and the source of the code that
  makes the forecasts (:data:`FORECAST_CODE`); a damaged or stale file is rebuilt; a table is loaded
  once per process.
- Batched forecasters over N envs (:data:`BATCH_FORECASTERS`): ``none``, ``constant_velocity``,
  ``ground_truth``, ``pcg_cached`` (table look-ups) and ``pcg`` (one predictor call per step for all
  envs), each reproducing :mod:`sharedspace_env.forecasters` exactly.
"""

from __future__ import annotations

import hashlib
import warnings
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from predictor.data import AgentClass

from .forecasters import FORECAST_HORIZON, OBS_LEN
from .scenarios import HISTORY_FRAMES

if TYPE_CHECKING:  # pragma: no cover
    from .core import Scene, SharedSpaceCore


# ---------------------------------------------------------------------------------------------
# exact batched matrix products
# ---------------------------------------------------------------------------------------------
_PROFILES: dict = {}
_CALIBRATION_ROWS = 4096


def _mm(x: np.ndarray, w):
    import torch

    return torch.mm(torch.from_numpy(np.ascontiguousarray(x)), w).numpy()


def kernel_profile(weight) -> tuple[int, int, str] | None:
    """How torch's BLAS multiplies ``x (M, K) @ weight`` on this machine, as ``(t, p, small)``.

    Model: a row's bits depend only on its content, on whether the call has at least ``t`` rows,
    and on its place in the call modulo ``p`` (BLAS kernels treat small calls and the rows of a
    block differently). It is verified on random inputs (seed 0) over many call sizes, starting rows
    and places, the last rows of each call included; ``small`` says how to reproduce rows of calls
    smaller than ``t`` in bulk: ``"bmm"`` (a batched product of one-row matrices gives their bits),
    ``"calls"`` (one call per scene) or ``"none"`` (``t == 1``). ``None``: the model does not hold, so
    the caller makes one call per scene. Measured once per weight matrix.
    """
    import torch

    key = (id(weight), tuple(weight.shape))
    if key in _PROFILES:
        return _PROFILES[key][1]
    rng = np.random.default_rng(0)
    x = rng.standard_normal((_CALIBRATION_ROWS, weight.shape[0])).astype(np.float32)
    configs = [(s, m) for s in (0, 1, 2, 3, 5, 7) for m in list(range(1, 21)) + [31, 64, 255, 1024]]
    configs += [(0, _CALIBRATION_ROWS), (1, _CALIBRATION_ROWS - 1)]
    rows = []  # (row of x, call size, place in the call, bits)
    for s, m in configs:
        out = _mm(x[s : s + m], weight)
        for place in sorted(set(range(min(m, 40))) | set(range(max(0, m - 12), m))):
            rows.append((s + place, m, place, out[place].tobytes()))
    profile = None
    for p in (1, 2, 4, 8):
        for t in range(1, 9):
            seen: dict = {}
            if all(seen.setdefault((i, m >= t, place % p), bits) == bits for i, m, place, bits in rows):
                profile = (t, p)
                break
        if profile:
            break
    if profile is not None:
        t, p = profile
        small = "none"
        if t > 1:
            single = [_mm(x[i : i + 1], weight)[0].tobytes() for i in range(t)]
            all_single = all(bits == single[place] for i, m, place, bits in rows if m < t and i == place)
            bm = torch.bmm(torch.from_numpy(x[:16, None, :]), weight.expand(16, *weight.shape)).numpy()[:, 0]
            bmm_single = all(bm[i].tobytes() == _mm(x[i : i + 1], weight)[0].tobytes() for i in range(16))
            small = "bmm" if all_single and bmm_single else "calls"
        profile = (t, p, small)
    _PROFILES[key] = (weight, profile)  # the weight is held so that its id is not reused
    return profile


class ExactMatmul:
    """``x @ weight`` for the rows of many single-scene calls at once, each row with the bits it gets
    in its own call (of ``call_rows`` rows, at place ``call_place``), by :func:`kernel_profile`'s model:
    each scene's rows go to places of the same residue modulo ``p`` in one large call."""

    def __init__(self, weight, profile: tuple[int, int, str]) -> None:
        self.weight = weight
        self.threshold, self.period, self.small = profile

    def __call__(self, x: np.ndarray, call_rows: np.ndarray, call_place: np.ndarray) -> np.ndarray:
        """``x (R, F)`` float32, the rows of each call consecutive and in order; ``call_rows (R,)``
        the size of each row's call, ``call_place (R,)`` its place in it."""
        import torch

        t = self.threshold
        if t <= 1 and self.period == 1:
            return self._large(x, call_rows, call_place)
        out = np.empty((x.shape[0], self.weight.shape[1]), np.float32)
        small = call_rows < t
        if (~small).any():
            out[~small] = self._large(x[~small], call_rows[~small], call_place[~small])
        if small.any():
            xs = np.ascontiguousarray(x[small])
            if self.small == "bmm":
                n = xs.shape[0]
                weights = self.weight.expand(n, *self.weight.shape)
                out[small] = torch.bmm(torch.from_numpy(xs[:, None, :]), weights).numpy()[:, 0]
            else:  # one call per scene
                starts = np.nonzero(call_place[small] == 0)[0]
                ends = np.append(starts[1:], xs.shape[0])
                out[small] = np.concatenate([_mm(xs[a:b], self.weight) for a, b in zip(starts, ends, strict=True)])
        return out

    def _large(self, x: np.ndarray, call_rows: np.ndarray, call_place: np.ndarray) -> np.ndarray:
        """Rows of calls of at least ``t`` rows: every call's rows start at a multiple of ``p``, in
        pieces within the calibrated size (a call is never split)."""
        p = self.period
        n = x.shape[0]
        first = np.nonzero(call_place == 0)[0]  # the first row of each call
        size = call_rows[first]
        padded = -(-size // p) * p
        start = np.concatenate([[0], np.cumsum(padded)[:-1]])
        call = np.cumsum(call_place == 0) - 1  # the call of each row
        dest = start[call] + call_place
        total = int(padded.sum())
        limit = _CALIBRATION_ROWS - p
        if total <= limit:
            if p == 1 and total == n:
                return _mm(x, self.weight)
            buf = np.zeros((total, x.shape[1]), np.float32)
            buf[dest] = x
            return _mm(buf, self.weight)[dest]
        out = np.empty((n, self.weight.shape[1]), np.float32)
        piece_of_call = start // (limit // 2)  # calls grouped into pieces of at most limit // 2 (+ one call) rows
        for piece in np.unique(piece_of_call):
            calls = np.nonzero(piece_of_call == piece)[0]
            rows = np.isin(call, calls)
            base = start[calls[0]]
            end = int(start[calls[-1]] + padded[calls[-1]])
            buf = np.zeros((end - base, x.shape[1]), np.float32)
            d = dest[rows] - base
            buf[d] = x[rows]
            out[rows] = _mm(buf, self.weight)[d]
        return out


def _exact_rollout(fast):
    """An :class:`ExactBatchRollout` over the weights of a ``NumpyRollout``, or None if the BLAS
    kernels of this machine follow no rule :func:`kernel_profile` can reproduce."""
    profiles = [kernel_profile(w) for w in (fast.W_embed, fast.W_cell, fast.W_head)]
    if any(p is None for p in profiles):
        return None
    return ExactBatchRollout(fast, profiles)


class ExactBatchRollout:
    """The mean rollout of :class:`predictor.fastpath.NumpyRollout` for many scenes at once.

    The same arithmetic, operation for operation (the equivalence check pins the two together); only
    the matrix products differ: each row is multiplied by :class:`ExactMatmul` with the row count of
    its own scene's call, so every scene's forecasts have the bits of a one-scene call.
    """

    def __init__(self, fast, profiles) -> None:
        self.fast = fast
        self.mm_embed = ExactMatmul(fast.W_embed, profiles[0])
        self.mm_cell = ExactMatmul(fast.W_cell, profiles[1])
        self.mm_head = ExactMatmul(fast.W_head, profiles[2])

    def _embed(self, disp, gp, gv, call_rows, call_place):
        f = self.fast
        parts = [disp] + ([gp] if f.use_p else []) + ([gv] if f.use_v else [])
        x = np.concatenate(parts, -1).astype(np.float32) if len(parts) > 1 else disp.astype(np.float32)
        lead = x.shape[:-1]
        per = int(np.prod(lead[1:], dtype=np.int64))  # rows of the call per rolled-out agent (frames)
        rows = np.repeat(call_rows * per, per)
        place = (call_place[:, None] * per + np.arange(per)[None, :]).reshape(-1)
        return np.maximum(self.mm_embed(x.reshape(-1, x.shape[-1]), rows, place) + f.b_embed, 0.0).reshape(*lead, -1)

    def _cell(self, x, h, c, call_rows, call_place):
        f = self.fast
        z = self.mm_cell(np.concatenate([x, h], 1), call_rows, call_place)
        z += f.b
        H = f.H
        s = z[:, : 3 * H]
        s *= 0.5
        np.tanh(s, out=s)
        s += 1.0
        s *= 0.5
        g = np.tanh(z[:, 3 * H :])
        c = z[:, H : 2 * H] * c
        g *= z[:, :H]
        c += g
        h = np.tanh(c)
        h *= z[:, 2 * H : 3 * H]
        return h, c

    def __call__(self, positions, velocities, present, agent_class, pred_len: int, dt: float):
        """Same arguments and returns as ``NumpyRollout.__call__`` (``(B, O, M, ...)`` scenes)."""
        from predictor.data.recording import is_vehicle
        from predictor.history import velocity_known

        f = self.fast
        B, n_obs, M = present.shape
        is_ped = agent_class == 0
        is_veh = is_vehicle(agent_class)
        rolled = present[:, -1] & is_ped
        mean = np.zeros((B, M, pred_len, 2), np.float32)
        cov = np.zeros((B, M, pred_len, 2, 2), np.float32)
        bi, mi = np.nonzero(rolled)
        R = len(bi)
        if R == 0:
            return mean, cov, rolled
        per_scene = rolled.sum(1)
        call_rows = per_scene[bi]  # (R,) rows of each agent's own scene call, and its place in it
        call_place = np.arange(R) - (np.cumsum(per_scene) - per_scene)[bi]
        need = f.use_p or f.use_v
        not_self = np.arange(M)[None, :] != mi[:, None]
        if need:
            pair = present[bi] & present[bi, :, mi][..., None] & not_self[:, None, :]
            gp_r, gv_r = f.grids(
                positions[bi, :, mi], velocities[bi, :, mi], positions[bi], velocities[bi], pair, is_ped[bi][:, None],
                is_veh[bi][:, None]
            )
        else:
            gp_r = gv_r = None
        disp_r = velocities[bi, :, mi] * dt
        act = velocity_known(present)[bi, :, mi]  # the LSTM advances where the velocity is known
        h = np.zeros((R, f.H), np.float32)
        c = np.zeros((R, f.H), np.float32)
        x_obs = self._embed(disp_r, gp_r, gv_r, call_rows, call_place)
        for t in range(n_obs):
            hn, cn = self._cell(x_obs[:, t], h, c, call_rows, call_place)
            a = act[:, t : t + 1]
            h, c = np.where(a, hn, h), np.where(a, cn, c)
        veh_now = present[:, -1] & is_veh
        p0, v0 = positions[:, -1], velocities[:, -1]
        pres_k = rolled | veh_now
        pos = np.where(pres_k[..., None], p0, 0.0)
        vel = np.where(pres_k[..., None], v0, 0.0)
        acc = np.zeros((R, 2, 2), np.float32)
        cur = positions[bi, -1, mi]
        for k in range(pred_len):
            raw = self.mm_head(h, call_rows, call_place) + f.b_head
            sx, sy = np.exp(np.clip(raw[:, 2], -8.0, 6.0)), np.exp(np.clip(raw[:, 3], -8.0, 6.0))
            rho = np.tanh(raw[:, 4]) * 0.999
            d = raw[:, :2]
            acc = acc + np.stack([np.stack([sx * sx, rho * sx * sy], -1), np.stack([rho * sx * sy, sy * sy], -1)], -2)
            cur = cur + d
            mean[bi, mi, k] = cur
            cov[bi, mi, k] = acc * f.scale[min(k, len(f.scale) - 1)]
            if k == pred_len - 1:
                break
            pos = np.where(veh_now[..., None], p0 + v0 * (dt * (k + 1)), pos)
            pos[bi, mi] = cur
            vel[bi, mi] = d / dt
            if need:
                gpk, gvk = f.grids(cur, d / dt, pos[bi], vel[bi], pres_k[bi] & not_self, is_ped[bi], is_veh[bi])
            else:
                gpk = gvk = None
            h, c = self._cell(self._embed(d, gpk, gvk, call_rows, call_place), h, c, call_rows, call_place)
        return mean, cov, rolled


class BatchPredictor:
    """``predictor.predict`` over a batch of independent scenes, per scene identical to calling it
    with that scene alone.

    ``predict(positions (B, O, M, 2), present (B, O, M), agent_class (B, M), targets (B, M))`` ->
    ``(mean (B, M, P, 2) m, cov (B, M, P, 2, 2) m^2)`` float64, as :meth:`Predictor.predict`.
    The bundled models run in one batched rollout (:class:`ExactBatchRollout`); any other predictor
    object gets one call per scene (``calls_per_batch`` says which).
    """

    def __init__(self, predictor) -> None:
        self.predictor = predictor
        self.obs_len = int(getattr(predictor, "obs_len", OBS_LEN))
        self.pred_len = int(getattr(predictor, "pred_len", FORECAST_HORIZON))
        self.dt = float(getattr(predictor, "dt", 0.5))
        fast = getattr(predictor, "_fast", None)
        self.rollout = _exact_rollout(fast) if fast is not None else None

    @property
    def batched(self) -> bool:
        """True when a whole batch is one rollout (False: one predictor call per scene)."""
        return self.rollout is not None

    def predict(self, positions, present, agent_class, targets) -> tuple[np.ndarray, np.ndarray]:
        import torch

        if self.rollout is None:
            means, covs = [], []
            for b in range(len(positions)):
                with torch.inference_mode():
                    one = slice(b, b + 1)
                    m, c = self.predictor.predict(positions[one], present[one], agent_class[one], targets[one])
                means.append(np.asarray(m, np.float64))
                covs.append(np.asarray(c, np.float64))
            return np.concatenate(means), np.concatenate(covs)
        from predictor.history import history_velocities
        from predictor.inference import _check_inputs

        positions, present, agent_class, targets = _check_inputs(positions, present, agent_class, targets, self.obs_len)
        pos = np.where(present[..., None], positions, 0.0).astype(np.float32)
        vel = history_velocities(pos, present, self.dt)  # the predictor's one history definition
        mean, cov, _ = self.rollout(pos, vel, present, agent_class.astype(np.int64), self.pred_len, self.dt)
        mean[~targets] = 0.0
        cov[~targets] = 0.0
        return mean.astype(np.float64), cov.astype(np.float64)


# ---------------------------------------------------------------------------------------------
# the precomputed ego-independent forecasts
# ---------------------------------------------------------------------------------------------
TABLE_FORMAT = "sharedspace.pcg_forecasts/1"
#: the modules whose arithmetic makes the forecasts (the history definition, the rollout, the batched
#: rollout): a table written by other versions of them is stale
FORECAST_CODE = ("predictor.history", "predictor.fastpath", "predictor.inference", "sharedspace_env.forecast_cache")
_CODE_HASH: list = []


def code_fingerprint() -> str:
    """sha256 of the source of :data:`FORECAST_CODE` (computed once per process)."""
    if not _CODE_HASH:
        import importlib.util

        h = hashlib.sha256()
        for name in FORECAST_CODE:
            h.update(name.encode())
            h.update(Path(importlib.util.find_spec(name).origin).read_bytes())
        _CODE_HASH.append(h.hexdigest())
    return _CODE_HASH[0]


def recording_fingerprint(recording) -> str:
    """sha256 of what forecasts depend on: dt, ids, classes, presence and the present positions."""
    h = hashlib.sha256()
    h.update(np.float64(recording.dt).tobytes())
    for arr in (recording.agent_ids.astype(np.int64), recording.agent_class.astype(np.int8), recording.present):
        h.update(str(arr.shape).encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    h.update(np.ascontiguousarray(recording.positions[recording.present], dtype=np.float64).tobytes())
    return h.hexdigest()


def model_fingerprint(predictor) -> str | None:
    """sha256 of a predictor's checkpoint content (weights, model config, clock); None for objects
    without a torch model (their forecasts are not cached on disk)."""
    model = getattr(predictor, "model", None)
    if model is None or not hasattr(model, "state_dict"):
        return None
    h = hashlib.sha256()
    h.update(repr(getattr(model, "config", None)).encode())
    clock = tuple(getattr(predictor, name, None) for name in ("obs_len", "pred_len", "dt"))
    h.update(repr(clock).encode())
    for name, tensor in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def default_cache_dir() -> Path:
    """``<user cache>/sharedspace/forecasts`` (the data layer's cache directory)."""
    from predictor.data.hbs import cache_dir

    return cache_dir() / "forecasts"


class PCGForecastTable:
    """Ego-independent PCG forecasts of every pedestrian at every frame of a recording.

    Scenes: frame ``f`` (every agent present at ``f``, ``f >= obs_len - 1``) and, for each car ``c``
    of the recording, frame ``f`` without ``c`` for the frames where ``c`` is present from its own
    6th frame on (the frames its scenario's episodes forecast while the car itself is replaced).

    Attributes:
        scene_frame: (Z,) int, scene_car: (Z,) int recording column left out (-1: none).
        row_scene: (R,) int, row_col: (R,) int recording column of each forecast row (sorted by scene, column).
        mean: (R, H, 2) float32 m, cov: (R, H, 2, 2) float32 m^2.
        source: "computed" | "disk" | "memory".
    """

    _MEMORY: dict = {}

    def __init__(self, recording, predictor, *, cache_dir: str | Path | None | bool = None, progress: bool = False,
                 batch_scenes: int = 384) -> None:
        self.recording = recording
        self.model_hash = model_fingerprint(predictor)
        self.recording_hash = recording_fingerprint(recording)
        self.code_hash = code_fingerprint()
        key = (self.model_hash or f"object:{id(predictor)}", self.recording_hash, self.code_hash)
        self.path = None
        if cache_dir is not False and self.model_hash is not None:
            base = default_cache_dir() if cache_dir in (None, True) else Path(cache_dir)
            self.path = base / f"pcg_{self.model_hash[:16]}_{self.recording_hash[:16]}_{self.code_hash[:8]}.npz"
        if key in PCGForecastTable._MEMORY:
            self.__dict__.update(PCGForecastTable._MEMORY[key])
            self.source = "memory"
            return
        arrays = self._load() if self.path is not None else None
        if arrays is None:
            arrays = _one_thread(lambda: self._compute(BatchPredictor(predictor), progress, batch_scenes))
            if self.path is not None:
                self._save(arrays)
            self.source = "computed"
        else:
            self.source = "disk"
        for name, value in arrays.items():
            setattr(self, name, value)
        PCGForecastTable._MEMORY[key] = {**arrays, "path": self.path}
        if self.model_hash is None:  # an object without a content hash: hold it so its id is not reused
            PCGForecastTable._MEMORY[key]["_predictor"] = predictor

    # scenes ------------------------------------------------------------------------------------
    def _scenes(self) -> tuple[np.ndarray, np.ndarray]:
        rec = self.recording
        peds = rec.agent_class == int(AgentClass.PEDESTRIAN)
        has_ped = (rec.present & peds[None, :]).any(1)
        frames = np.nonzero(has_ped & (np.arange(rec.num_frames) >= OBS_LEN - 1))[0]
        cars = np.nonzero(rec.agent_class == int(AgentClass.VEHICLE))[0]
        f_list, c_list = [frames], [np.full(len(frames), -1)]
        first, last = rec.first_frame(), rec.last_frame()
        for c in cars:
            lo = max(int(first[c]) + HISTORY_FRAMES - 1, OBS_LEN - 1)
            f = np.arange(lo, int(last[c]) + 1)
            f = f[rec.present[f, c] & has_ped[f]]
            f_list.append(f)
            c_list.append(np.full(len(f), c))
        return np.concatenate(f_list).astype(np.int64), np.concatenate(c_list).astype(np.int64)

    def _compute(self, batch: BatchPredictor, progress: bool, batch_scenes: int) -> dict:
        rec = self.recording
        if batch.obs_len != OBS_LEN or batch.pred_len != FORECAST_HORIZON:
            raise ValueError(f"PCG predictor has obs_len={batch.obs_len}, pred_len={batch.pred_len}; the env needs "
                             f"{OBS_LEN} and {FORECAST_HORIZON}")
        scene_frame, scene_car = self._scenes()
        # agents present at each frame, ascending column (the replay window's order)
        counts = rec.present.sum(1)
        K = int(counts.max()) if counts.size else 0
        fr, col = np.nonzero(rec.present)
        slot = np.cumsum(rec.present, axis=1)[fr, col] - 1
        cols_at = np.full((rec.num_frames, max(K, 1)), -1, np.int64)
        cols_at[fr, slot] = col
        klass = rec.agent_class.astype(np.int64)
        out_scene, out_col, out_mean, out_cov = [], [], [], []
        starts = range(0, len(scene_frame), batch_scenes)
        if progress:
            from tqdm import tqdm

            starts = tqdm(starts, desc="PCG forecasts of the recording", unit="batch")
        hist = np.arange(-(OBS_LEN - 1), 1)
        for s0 in starts:
            sl = slice(s0, s0 + batch_scenes)
            f, car = scene_frame[sl], scene_car[sl]
            cols = cols_at[f]  # (B, K)
            valid = (cols >= 0) & (cols != car[:, None])
            c = np.maximum(cols, 0)
            frames = f[:, None] + hist[None, :]  # (B, O)
            pos = rec.positions[frames[:, :, None], c[:, None, :]]  # (B, O, K, 2)
            pres = rec.present[frames[:, :, None], c[:, None, :]] & valid[:, None, :]
            classes = np.where(valid, klass[c], -1)
            targets = valid & (classes == int(AgentClass.PEDESTRIAN))
            mean, cov = batch.predict(pos, pres, classes, targets)
            b, k = np.nonzero(targets)
            out_scene.append(s0 + b)
            out_col.append(cols[b, k])
            out_mean.append(mean[b, k].astype(np.float32))
            out_cov.append(cov[b, k].astype(np.float32))
        H = FORECAST_HORIZON
        return {
            "scene_frame": scene_frame,
            "scene_car": scene_car,
            "row_scene": np.concatenate(out_scene).astype(np.int64) if out_scene else np.zeros(0, np.int64),
            "row_col": np.concatenate(out_col).astype(np.int64) if out_col else np.zeros(0, np.int64),
            "mean": np.concatenate(out_mean) if out_mean else np.zeros((0, H, 2), np.float32),
            "cov": np.concatenate(out_cov) if out_cov else np.zeros((0, H, 2, 2), np.float32),
        }

    # disk --------------------------------------------------------------------------------------
    def _load(self) -> dict | None:
        if not self.path.is_file():
            return None
        names = ("scene_frame", "scene_car", "row_scene", "row_col", "mean", "cov")
        try:
            with np.load(self.path, allow_pickle=False) as data:
                meta = (str(data["format"]), str(data["model_hash"]), str(data["recording_hash"]),
                        str(data["code_hash"]))
                if meta != (TABLE_FORMAT, self.model_hash, self.recording_hash, self.code_hash):
                    raise ValueError(f"written for {meta}")
                arrays = {n: data[n] for n in names}
            R, H = len(arrays["row_scene"]), FORECAST_HORIZON
            shapes = {"row_col": (R,), "mean": (R, H, 2), "cov": (R, H, 2, 2), "scene_car": arrays["scene_frame"].shape}
            bad = [n for n, s in shapes.items() if arrays[n].shape != s]
            scenes = arrays["row_scene"]
            if bad or (R and (scenes.max() >= len(arrays["scene_frame"]) or scenes.min() < 0)):
                raise ValueError(f"inconsistent arrays {bad or ['row_scene']}")
            return arrays
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            warnings.warn(f"forecast cache {self.path} is damaged or stale ({exc}); rebuilding it", RuntimeWarning,
                          stacklevel=3)
            return None

    def _save(self, arrays: dict) -> None:
        from predictor.data.atomic import atomic_path

        meta = {"format": np.array(TABLE_FORMAT), "model_hash": np.array(self.model_hash),
                "recording_hash": np.array(self.recording_hash), "code_hash": np.array(self.code_hash)}
        try:
            with atomic_path(self.path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **meta, **arrays)
        except OSError as exc:  # a read-only cache directory costs the next process a recomputation, nothing else
            warnings.warn(f"could not write the forecast cache {self.path}: {exc}", RuntimeWarning, stacklevel=3)

    # look-ups ----------------------------------------------------------------------------------
    def rows_for(self, frames: np.ndarray, cars: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Forecast rows of recording columns ``cols (..., K)`` at recording ``frames (...)`` in the
        scene without car ``cars (...)`` (-1: none); -1 where the table has no row."""
        rec = self.recording
        F, A = rec.num_frames, rec.num_agents
        car_here = (cars >= 0) & (frames < F)
        car_here[car_here] = rec.present[frames[car_here], cars[car_here]]
        # scene ids: the frame scene, or the car-less scene of this frame
        frame_key = np.where(self.scene_car < 0, self.scene_frame, -1)
        car_key = np.where(self.scene_car >= 0, self.scene_car * F + self.scene_frame, -1)
        scene = _lookup(frame_key, frames)
        scene = np.where(car_here, _lookup(car_key, cars * F + frames), scene)
        key = self.row_scene * (A + 1) + self.row_col
        q = np.where((scene[..., None] >= 0) & (cols >= 0), scene[..., None] * (A + 1) + cols, -1)
        return _lookup(key, q)


def _one_thread(compute):
    """``compute()`` with torch on one thread: the table's bits (and the BLAS rule of
    :func:`kernel_profile`) do not depend on the caller's thread count, and a shared machine is not
    oversubscribed."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return compute()
    finally:
        torch.set_num_threads(threads)


def _lookup(keys: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Index of each of ``queries`` in ``keys`` (unique where >= 0; -1 entries ignored), -1 if absent."""
    valid = np.nonzero(keys >= 0)[0]
    order = valid[np.argsort(keys[valid], kind="stable")]
    sorted_keys = keys[order]
    if len(sorted_keys) == 0:
        return np.full(np.shape(queries), -1, np.int64)
    pos = np.minimum(np.searchsorted(sorted_keys, queries), len(sorted_keys) - 1)
    found = (np.asarray(queries) >= 0) & (sorted_keys[pos] == queries)
    return np.where(found, order[pos], -1)


# ---------------------------------------------------------------------------------------------
# batched forecasters
# ---------------------------------------------------------------------------------------------
class BatchForecaster:
    """Forecasts of the observed agents of many envs.

    The core calls :meth:`request` while a decision state is current (it gathers every input then)
    and :meth:`compute` once per step on the requests of all envs joined (:meth:`join`), so the
    online model runs once per step. Forecasts are in world coordinates, one per observed row of the
    :class:`~sharedspace_env.core.Scene`: ``mean (R, H, 2)`` m and ``cov (R, H, 2, 2)`` m^2, or None
    (no forecasts; point forecasts or covariances not observed).
    """

    name = "base"
    provides_forecasts = True
    provides_covariance = False
    horizon = FORECAST_HORIZON

    def __init__(self, core: "SharedSpaceCore") -> None:
        self.core = core
        self.dt = core.spec.data_dt
        # covariances when observed, and for the in-loop scores of a forecaster that has them
        self.want_covariance = bool(core.spec.forecast_covariance) or self.provides_covariance

    def request(self, scene: "Scene") -> dict:
        raise NotImplementedError

    def compute(self, request: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
        return request.get("mean"), request.get("cov")

    @staticmethod
    def join(requests: list[dict]) -> dict:
        """The requests of several scenes as one (their rows and envs concatenated)."""
        out = {}
        for k, v in requests[0].items():
            out[k] = None if v is None else np.concatenate([r[k] for r in requests])
        return out

    def _constant_velocity(self, scene: "Scene", rows=slice(None)) -> np.ndarray:
        steps = self.dt * np.arange(1, self.horizon + 1)
        return scene.row_positions[rows][:, None, :] + scene.row_velocities[rows][:, None, :] * steps[None, :, None]


class NoBatchForecaster(BatchForecaster):
    name = "none"
    provides_forecasts = False

    def request(self, scene):
        return {"mean": None, "cov": None}


class ConstantVelocityBatchForecaster(BatchForecaster):
    name = "constant_velocity"

    def request(self, scene):
        return {"mean": self._constant_velocity(scene), "cov": None}


class GroundTruthBatchForecaster(BatchForecaster):
    """The recording's true future; once an agent leaves, its last velocity carries it on."""

    name = "ground_truth"

    def request(self, scene):
        # (R, H, 2) m and (R, H)
        truth, there = self.core.crowd.recorded_future(scene.crowd, self.horizon, scene.row_env, scene.row_slot)
        # carried on from the recorded state too (a reactive crowd's actual one differs)
        table, st = self.core.crowd.table, scene.crowd
        rows, agents = st.row[scene.row_env], st.agent[scene.row_env, scene.row_slot]
        prev = table.gather(rows, agents)[0]
        vel = table.gather(rows, agents, "velocities")[0]
        still = np.ones(len(prev), dtype=bool)
        out = np.empty((len(prev), self.horizon, 2))
        for k in range(self.horizon):  # the 6 horizon steps; vectorised over envs and agents
            still &= there[:, k]
            prev = np.where(still[:, None], truth[:, k], prev + vel * self.dt)
            out[:, k] = prev
        return {"mean": out, "cov": None}


class _PCGBase(BatchForecaster):
    provides_covariance = True

    def _with_vehicles(self, scene, mean: np.ndarray) -> np.ndarray:
        """Vehicles (the model forecasts pedestrians only): constant-velocity means, zero covariance."""
        veh = ~scene.row_is_pedestrian
        if veh.any():
            mean[veh] = self._constant_velocity(scene, veh)
        return mean


class CachedPCGBatchForecaster(_PCGBase):
    """``pcg_cached``: look-ups in the :class:`PCGForecastTable` of each scene's recording.

    Attributes:
        tables: scene index -> its :class:`PCGForecastTable` (the scenes that have scenarios).
        mean, cov: (R, H, 2) / (R, H, 2, 2) float32, the rows of every scene's table.
        row_index: (G, K) int, the row of ``mean`` of every pedestrian slot of the crowd table, -1 none.
    """

    name = "pcg_cached"

    def __init__(self, core) -> None:
        super().__init__(core)
        spec = core.spec
        crowd, scenarios = core.crowd.table, core.scenario_table
        scn = np.repeat(np.arange(len(crowd.rows)), crowd.rows)  # scenario of each crowd row
        window_row = np.arange(crowd.num_rows) - crowd.offsets[scn]
        frames = scenarios.first_frame[scn] + window_row
        cars = scenarios.column[scn]
        ids = np.take_along_axis(crowd.agent_ids[scn], np.maximum(crowd.agent, 0).astype(np.int64), 1)
        peds = crowd.present & crowd.is_pedestrian
        scene_of_row = scenarios.scene[scn]
        self.tables: dict[int, PCGForecastTable] = {}
        self.row_index = np.full(crowd.present.shape, -1, np.int64)
        means, covs, base = [], [], 0
        for scene in np.unique(scenarios.scene).tolist():  # once per scene, at construction
            rec = spec.recordings[scene]
            table = PCGForecastTable(rec, spec.predictor, cache_dir=core.forecast_cache_dir, progress=core.progress)
            self.tables[scene] = table
            rows = np.nonzero(scene_of_row == scene)[0]
            order = np.argsort(rec.agent_ids, kind="stable")
            at = np.minimum(np.searchsorted(rec.agent_ids[order], ids[rows]), len(order) - 1)
            cols = np.where(peds[rows], order[at], -1)  # recording column of each pedestrian slot
            idx = table.rows_for(frames[rows], cars[rows], cols)
            self.row_index[rows] = np.where(idx >= 0, idx + base, -1)
            means.append(table.mean)
            covs.append(table.cov)
            base += len(table.mean)
        one = len(means) == 1  # a single scene: its table's arrays, no copy
        self.mean = means[0] if one else np.concatenate(means)
        self.cov = covs[0] if one else np.concatenate(covs)

    @property
    def table(self) -> "PCGForecastTable":
        """The table of the first scene (the only one of a single-recording dataset)."""
        return self.tables[min(self.tables)]

    def request(self, scene):
        R, H = len(scene.row_env), self.horizon
        ped = scene.row_is_pedestrian
        idx = self.row_index[scene.crowd.row[scene.row_env[ped]], scene.row_slot[ped]]
        if (idx < 0).any():
            r = int(np.nonzero(idx < 0)[0][0])
            e = scene.row_env[ped][r]
            agent = int(scene.crowd.agent[e, scene.row_slot[ped][r]])
            raise RuntimeError(f"env {int(scene.envs[e])}: no precomputed forecast for agent {agent} "
                               f"at crowd row {int(scene.crowd.row[e])}")
        mean = np.empty((R, H, 2))
        mean[ped] = self.mean[idx]
        cov = None
        if self.want_covariance:
            cov = np.zeros((R, H, 2, 2))
            cov[ped] = self.cov[idx]
        moved = self.core.crowd.deviated(scene.crowd)  # a reactive crowd left the recording: forecast afresh
        if moved.any():
            self._afresh(scene, moved, mean, cov)
        return {"mean": self._with_vehicles(scene, mean), "cov": cov}

    def _afresh(self, scene, moved: np.ndarray, mean: np.ndarray, cov: np.ndarray | None) -> None:
        """The pedestrian rows of the envs ``moved (n,)`` forecast from the crowd as it actually was, without
        the ego (the single env's ``CachedPCGForecaster`` does the same, and memoises neither)."""
        if getattr(self, "_batch", None) is None:
            self._batch = BatchPredictor(self.core.spec.predictor)
        envs = np.nonzero(moved)[0]
        st = _subset(scene.crowd, envs)
        hist, hpres = self.core.crowd.history(st, OBS_LEN)
        ctx = st.present  # every agent present at the frame is the scene the model sees
        is_ped = st.agent_class == int(AgentClass.PEDESTRIAN)
        classes = np.where(ctx, st.agent_class, -1).astype(np.int64)
        m, c = self._batch.predict(hist, hpres & ctx[:, None, :], classes, ctx & is_ped)
        where = np.full(len(scene.envs), -1)
        where[envs] = np.arange(len(envs))
        rows = np.nonzero(scene.row_is_pedestrian & (where[scene.row_env] >= 0))[0]
        b, slot = where[scene.row_env[rows]], scene.row_slot[rows]
        mean[rows] = np.asarray(m, np.float64)[b, slot].astype(np.float32)  # the memo's float32, as the single env
        if cov is not None:
            cov[rows] = np.asarray(c, np.float64)[b, slot].astype(np.float32)


class OnlinePCGBatchForecaster(_PCGBase):
    """``pcg``: the model on every env's scene around the ego (the ego added as a vehicle), all envs
    in one :class:`BatchPredictor` call per step."""

    name = "pcg"

    def __init__(self, core) -> None:
        super().__init__(core)
        self.batch = BatchPredictor(core.spec.predictor)
        for attr, want in (("obs_len", OBS_LEN), ("pred_len", FORECAST_HORIZON)):
            if getattr(self.batch, attr) != want:
                raise ValueError(f"PCG predictor has {attr}={getattr(self.batch, attr)}, the env needs {want}")
        self.context_range = float(core.spec.context_range)

    def request(self, scene):
        st = scene.crowd
        n, K = st.present.shape
        ped = scene.row_is_pedestrian
        targets = np.zeros((n, K), bool)
        targets[scene.row_env[ped], scene.row_slot[ped]] = True  # the observed pedestrians
        active = np.nonzero(targets.any(1))[0]  # envs with a pedestrian to forecast
        where = np.full(n, -1)
        where[active] = np.arange(len(active))
        st_a = _subset(st, active)
        rel = st_a.positions - scene.ego_position[active][:, None, :]
        near = st_a.present & ((rel[..., 0] * rel[..., 0] + rel[..., 1] * rel[..., 1]) < self.context_range**2)
        ctx = near | targets[active]  # the agents the model sees: all within the context range
        hist, hpres = self.core.crowd.history(st_a, OBS_LEN)  # (b, O, K, 2)
        b = len(active)
        pos = np.empty((b, OBS_LEN, K + 1, 2))
        pres = np.empty((b, OBS_LEN, K + 1), bool)
        pos[:, :, :K] = hist
        pres[:, :, :K] = hpres & ctx[:, None, :]
        pos[:, :, K] = scene.ego_history[active]  # the ego, as a vehicle the model sees
        pres[:, :, K] = True
        classes = np.full((b, K + 1), -1, np.int64)
        classes[:, :K] = np.where(ctx, st_a.agent_class, -1)
        classes[:, K] = int(AgentClass.VEHICLE)
        tg = np.zeros((b, K + 1), bool)
        tg[:, :K] = targets[active]
        R = len(scene.row_env)
        mean = self._with_vehicles(scene, np.zeros((R, self.horizon, 2)))
        return {"positions": pos, "present": pres, "classes": classes, "targets": tg, "mean": mean,
                "row_scene": np.where(ped, where[scene.row_env], -1), "row_slot": scene.row_slot}

    @staticmethod
    def join(requests: list[dict]) -> dict:
        """Requests joined into one predictor batch (each request's scenes numbered after the previous)."""
        shifted, base = [], 0
        for r in requests:
            shifted.append({**r, "row_scene": np.where(r["row_scene"] >= 0, r["row_scene"] + base, -1)})
            base += len(r["positions"])
        return BatchForecaster.join(shifted)

    def compute(self, request):
        mean = request["mean"].copy()
        R, H = mean.shape[:2]
        cov = np.zeros((R, H, 2, 2)) if self.want_covariance else None
        if len(request["positions"]):
            m, c = self.batch.predict(request["positions"], request["present"], request["classes"], request["targets"])
            ped = request["row_scene"] >= 0
            scene, slot = request["row_scene"][ped], request["row_slot"][ped]
            mean[ped] = m[scene, slot]
            if cov is not None:
                cov[ped] = c[scene, slot]
        return mean, cov


def _subset(state, idx):
    from .crowd import CrowdState

    return CrowdState(**{k: getattr(state, k)[idx] for k in state.__dataclass_fields__})


#: registry: forecaster name (the env's ``"forecaster"``) -> batched class(core)
BATCH_FORECASTERS: dict[str, type[BatchForecaster]] = {
    "none": NoBatchForecaster,
    "constant_velocity": ConstantVelocityBatchForecaster,
    "ground_truth": GroundTruthBatchForecaster,
    "pcg": OnlinePCGBatchForecaster,
    "pcg_cached": CachedPCGBatchForecaster,
}
