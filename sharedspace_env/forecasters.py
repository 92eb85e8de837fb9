"""Forecasters: where the observed agents will be over the next ``horizon`` data frames.

Chosen by the env config entry ``"forecaster"``, a name from the registry :data:`FORECASTERS` or
``{"type": name, **options}`` (each class's ``SCHEMA`` lists its options):

- ``"pcg"``: the bundled trained Polar Collision Grid model (``predictor.inference.Predictor``),
  run online every step on the last 6 frames of every agent within ``context_range`` of the
  ego, with the ego itself added as a vehicle; batched over all observed pedestrians of the step.
  The model forecasts pedestrians only: observed cars and cyclists get constant-velocity means
  (zero covariance).
- ``"pcg_cached"``: the same model on the recorded scene *without* the ego (ego-independent
  forecasts), each decision frame of a scenario forecast once and memoised across episodes
  (``precompute=True`` computes the whole episode at reset). Much faster over many episodes;
  the forecasts do not react to the ego's own motion.
- ``"constant_velocity"``: last recorded velocity held for the horizon.
- ``"ground_truth"``: the recording's true future (upper-bound studies only: it leaks the future
  by design); frames where the agent has left are extrapolated at constant velocity.
- ``"none"``: no forecasts; the forecast columns of the observation are zero.

The default (:data:`DEFAULT_FORECASTER`) is ``"pcg"``: the observation then carries the forecasts
the benchmark's agents were designed around, from the trained model shipped with the package. It
costs about 2 ms per step (``benchmarks/bench_env.py``); ``"constant_velocity"`` is the fast
alternative (about 0.05 ms) and ``"pcg_cached"`` the fast PCG one for many episodes of the same
scenarios. Switching the default is the one line :data:`DEFAULT_FORECASTER`. The PCG forecasters
load the checkpoint named by their ``checkpoint`` option: a bundled name or a path; or they use the
object given as ``predictor`` (Predictor's interface). The default, ``"auto"``, picks by the env's
dataset (:func:`default_checkpoint`): ``"pv-cg-env-holdout"`` on HBS (trained without the env's
test-scenario frames: no leakage into test episodes), ``"pv-cg-rotated"`` on any other recording
(trained on randomly rotated windows: no HBS walking directions built in).

All forecasts are in world coordinates: ``mean (K, H, 2)`` metres and ``cov (K, H, 2, 2)`` m^2 or
``None`` for point forecasts.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .config import Boolean, Described, Nullable, Number, Option, Schema

if TYPE_CHECKING:  # pragma: no cover
    from .env import SharedSpaceEnv

#: The forecaster used when the config does not choose one (the issue's choice: the trained PCG model).
DEFAULT_FORECASTER = "pcg"

FORECAST_HORIZON = 6
OBS_LEN = 6


class Forecaster:
    """Base class. Subclasses implement :meth:`forecast`; :meth:`reset` may precompute per scenario.

    ``options``: the forecaster's complete options (``"type"`` and every entry of its ``SCHEMA``)."""

    name = "base"
    SCHEMA = Schema("config['forecaster']", ())
    #: the forecaster a policy trained with this one is tested with (see :func:`evaluation_forecaster`)
    evaluated_with: str | None = None
    provides_forecasts = True  # False: the forecast columns are zeros and forecast-based terms are off
    provides_covariance = False
    horizon = FORECAST_HORIZON

    def __init__(self, options: dict | None = None) -> None:
        self.options = {**self.SCHEMA.defaults(), **(options or {})}

    def reset(self, env: "SharedSpaceEnv") -> None:
        """Called at every env reset, after the scenario's replay window is built."""

    def forecast(self, env: "SharedSpaceEnv", cols: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Forecasts for window agents ``cols (K,)`` at the env's current data row."""
        raise NotImplementedError


class NoForecaster(Forecaster):
    """No forecasts: the observation's forecast columns are 0 and the forecast reward term is off."""

    name = "none"
    provides_forecasts = False

    def forecast(self, env, cols):
        return None, None


class ConstantVelocityForecaster(Forecaster):
    """The last recorded velocity held for the horizon."""

    name = "constant_velocity"

    def forecast(self, env, cols):
        r = env.data_row
        steps = env.data_dt * np.arange(1, self.horizon + 1)
        pos, vel = env.crowd_positions[r, cols], env.crowd_velocities[r, cols]
        return pos[:, None, :] + vel[:, None, :] * steps[None, :, None], None


class GroundTruthForecaster(Forecaster):
    """The recording's true future (an upper bound: it reads the future by design).

    Under a reactive pedestrian model it is the recorded future (where the pedestrian was going), not
    what it will do: that depends on the ego's actions still to come."""

    name = "ground_truth"

    def forecast(self, env, cols):
        w, r, H = env.replay, env.data_row, self.horizon
        truth = w.positions[r + 1 : r + 1 + H, cols]  # (H, K, 2)
        there = w.present[r + 1 : r + 1 + H, cols]  # (H, K)
        vel = w.velocities[r, cols]
        prev = w.positions[r, cols]
        still = np.ones(len(cols), dtype=bool)
        out = np.empty((len(cols), H, 2))
        for k in range(H):  # loop over the 6 horizon steps only; vectorised over agents
            still &= there[k]
            # once an agent has left the recording, continue at its current velocity
            prev = np.where(still[:, None], truth[k], prev + vel * env.data_dt)
            out[:, k] = prev
        return out, None


_PREDICTORS: dict[tuple, object] = {}


def load_predictor(name: str, path: str | None):
    """The trained PCG predictor (cached per process). Raises a clear error when it is not available."""
    key = (name, path)
    if key not in _PREDICTORS:
        try:
            from predictor.inference import Predictor
        except ImportError as exc:  # the predictor package has not shipped its inference module
            raise RuntimeError(
                "forecaster 'pcg' needs predictor.inference.Predictor, which is not available "
                f"({exc}); use forecaster='constant_velocity' or pass config['forecaster']['predictor']"
            ) from exc
        try:
            _PREDICTORS[key] = Predictor.load(path=path, name=name)
        except Exception as exc:  # noqa: BLE001 - any load failure gets the same guidance
            where = f"checkpoint {path}" if path else f"bundled checkpoint {name!r}"
            raise RuntimeError(
                f"forecaster 'pcg' could not load the {where}: {exc}; use forecaster='constant_velocity', "
                "set config['forecaster']['checkpoint'] to a checkpoint file, or pass config['forecaster']['predictor']"
            ) from exc
    return _PREDICTORS[key]


def load_checkpoint_option(checkpoint: str | os.PathLike):
    """The predictor of a ``checkpoint`` option: a bundled name (:data:`predictor.inference.BUNDLED`) or a path;
    ``"auto"`` left unresolved (a forecaster built without an env config) is HBS's default."""
    from predictor.inference import BUNDLED

    if checkpoint == AUTO_CHECKPOINT:
        checkpoint = default_checkpoint(None)

    if isinstance(checkpoint, str) and checkpoint in BUNDLED:
        return load_predictor(checkpoint, None)
    return load_predictor("", os.fspath(checkpoint))


def _is_checkpoint(value: Any) -> bool:
    return isinstance(value, (str, os.PathLike)) and bool(os.fspath(value))


def _is_predictor(value: Any) -> bool:
    return callable(getattr(value, "predict", None))


AUTO_CHECKPOINT = "auto"
_CHECKPOINT = Option("checkpoint", AUTO_CHECKPOINT,
                     Described("'auto', a bundled checkpoint name ('pv-cg', 'pv-cg-env-holdout', 'pv-cg-rotated') "
                               "or a checkpoint path", _is_checkpoint),
                     "the PCG model; 'auto': pv-cg-env-holdout on HBS (trained without the env's test-scenario "
                     "frames), pv-cg-rotated on any other dataset (no HBS walking directions built in)")


def default_checkpoint(dataset: Any = None) -> str:
    """The bundled checkpoint ``checkpoint="auto"`` loads for a ``config["dataset"]`` value.

    ``"pv-cg-env-holdout"`` on HBS (the dataset named ``hbs``; None is HBS): trained without the frames
    of the env's test scenarios, so test episodes never replay what it learned from.
    ``"pv-cg-rotated"`` on every other dataset: trained on HBS windows turned by random angles, it has
    no HBS walking directions built in and is the better zero-shot model elsewhere
    (``docs/predictor_study.md``, "The heading prior")."""
    if dataset is None or (isinstance(dataset, str) and dataset.strip().lower() == "hbs"):
        return "pv-cg-env-holdout"
    from .env import resolve_dataset  # lazy: env imports this module

    return "pv-cg-env-holdout" if resolve_dataset(dataset).name == "hbs" else "pv-cg-rotated"


def forecaster_options(config: dict) -> dict:
    """The complete forecaster options of env config ``config``: ``{"type": name, **options}`` with the
    defaults filled and ``checkpoint="auto"`` resolved against ``config["dataset"]``."""
    from .config import FORECASTER

    options = FORECASTER.options(config["forecaster"])
    if options.get("checkpoint") == AUTO_CHECKPOINT:
        options["checkpoint"] = default_checkpoint(config.get("dataset"))
    return options
_PREDICTOR = Option("predictor", None,
                    Nullable(Described("an object with Predictor's interface (predict, obs_len, pred_len)",
                                       _is_predictor), "load checkpoint"),
                    "a predictor object used instead of loading checkpoint")


class PCGForecaster(Forecaster):
    """The trained PCG model online every step; the ego is an extra vehicle in the scene the model sees."""

    name = "pcg"
    provides_covariance = True
    SCHEMA = Schema("config['forecaster']", (
        _CHECKPOINT,
        _PREDICTOR,
        Option("context_range", 30.0, Number(0.0, lo_open=True), "agents within this distance of the ego are the "
               "scene the model sees", "m"),
    ))

    def __init__(self, options: dict | None = None) -> None:
        super().__init__(options)
        options = self.options
        self.predictor = options["predictor"] or load_checkpoint_option(options["checkpoint"])
        for attr, want in (("obs_len", OBS_LEN), ("pred_len", FORECAST_HORIZON)):
            got = getattr(self.predictor, attr, None)
            if got != want:
                raise ValueError(f"PCG predictor has {attr}={got}, the env needs {want}")
        import torch  # lazy: only PCG users pay for it

        self._torch = torch

    def _predict(self, positions, present, classes, targets):
        with self._torch.inference_mode():
            mean, cov = self.predictor.predict(positions, present, classes, targets)
        return np.asarray(mean, dtype=np.float64), np.asarray(cov, dtype=np.float64)

    def forecast(self, env, cols):
        """Pedestrians in ``cols`` get PCG forecasts; vehicles (the model predicts pedestrians only)
        get constant-velocity means with zero covariance."""
        w, r, H = env.replay, env.data_row, self.horizon
        mean = np.zeros((len(cols), H, 2))
        cov = np.zeros((len(cols), H, 2, 2))
        is_ped = w.is_pedestrian[cols]
        if (~is_ped).any():
            mean[~is_ped], _ = ConstantVelocityForecaster.forecast(self, env, cols[~is_ped])
        peds = cols[is_ped]
        if len(peds) == 0:
            return mean, cov
        ego = env.ego_history[-1]
        crowd = env.crowd_positions  # the crowd as it actually was (the recording unless it reacts)
        rel = crowd[r] - ego
        near = w.present[r] & ((rel * rel).sum(1) < self.options["context_range"] ** 2)
        near[peds] = True
        ctx = np.nonzero(near)[0]
        M = len(ctx) + 1
        pos = np.zeros((1, OBS_LEN, M, 2))
        pres = np.zeros((1, OBS_LEN, M), dtype=bool)
        pos[0, :, :-1] = crowd[r - OBS_LEN + 1 : r + 1, ctx]
        pres[0, :, :-1] = w.present[r - OBS_LEN + 1 : r + 1, ctx]
        pos[0, :, -1] = env.ego_history  # the ego, as a vehicle the model sees
        pres[0, :, -1] = True
        classes = np.empty((1, M), dtype=np.int64)
        classes[0, :-1] = w.agent_class[ctx]
        classes[0, -1] = 1
        targets = np.zeros((1, M), dtype=bool)
        where = np.searchsorted(ctx, peds)
        targets[0, where] = True
        m, c = self._predict(pos, pres, classes, targets)
        mean[is_ped] = m[0, where]
        cov[is_ped] = c[0, where]
        return mean, cov


class CachedPCGForecaster(PCGForecaster):
    """PCG forecasts of the recorded scene without the ego (ego-independent), memoised per scenario.

    Each decision row of a scenario is forecast once, from the recorded agents only (the replaced
    car is not in the scene), and reused by every later episode of that scenario. With
    ``precompute`` the whole episode's rows are computed at reset; otherwise a row is computed
    the first time an episode reaches it (the same call either way, so the forecasts are identical).
    The memo is shared by every instance in the process that uses the same predictor object (the
    envs of a ``DummyVecEnv``, successive envs of an evaluation), so each row is computed once per
    process. Memory: float32 forecasts of the pedestrians present at each row, for the last
    ``MAX_SCENARIOS`` scenarios.

    Under a reactive pedestrian model (``config["pedestrians"]``) the forecasts stay those of the PCG
    model on the crowd without the ego, but of the crowd as it actually was: a row whose history (the
    last 6 decision frames) has a pedestrian off its recording is forecast afresh from the actual
    positions (and not memoised, since it depends on the ego); rows where the crowd still is the
    recording come from the memo. The forecasts are then ego-independent only while nobody reacted.
    """

    name = "pcg_cached"
    evaluated_with = "pcg"  # a training-speed stand-in: the test sees the online model, which sees the ego
    MAX_SCENARIOS = 512
    SCHEMA = Schema("config['forecaster']", (
        _CHECKPOINT,
        _PREDICTOR,
        Option("precompute", False, Boolean(), "forecast every row of the episode at reset (else on first use)"),
    ))

    #: (predictor id, recording id, scenario id) -> (predictor, recording, {row: (cols, mean, cov)});
    #: the objects are held so that their ids cannot be reused while the entry lives
    _MEMO: "OrderedDict[tuple, tuple]" = OrderedDict()

    def reset(self, env):
        memo = CachedPCGForecaster._MEMO
        key = (id(self.predictor), id(env.recording), env.scenario.scenario_id)
        if key not in memo:
            memo[key] = (self.predictor, env.recording, {})
            while len(memo) > self.MAX_SCENARIOS:
                memo.popitem(last=False)
        memo.move_to_end(key)
        self._rows = memo[key][2]
        if self.options["precompute"]:
            for r in range(env.start_frame, env.start_frame + env.max_steps + 1):
                self._row(env, r)

    def _row(self, env, r: int):
        got = self._rows.get(r)
        if got is None:
            got = self._compute(env, r, env.replay.positions)
            self._rows[r] = got
        return got

    def _compute(self, env, r: int, positions: np.ndarray):
        """(pedestrian columns, float32 means, float32 covariances) of every pedestrian present at row ``r``,
        from the agents' ``positions (W, M, 2)`` without the ego."""
        w = env.replay
        ctx = np.nonzero(w.present[r])[0]
        peds = ctx[w.is_pedestrian[ctx]]
        if len(peds) == 0:
            return peds, np.zeros((0, self.horizon, 2), np.float32), np.zeros((0, self.horizon, 2, 2), np.float32)
        pos = positions[r - OBS_LEN + 1 : r + 1, ctx][None]
        pres = w.present[r - OBS_LEN + 1 : r + 1, ctx][None]
        classes = w.agent_class[ctx].astype(np.int64)[None]
        targets = w.is_pedestrian[ctx][None]
        mean, cov = self._predict(pos, pres, classes, targets)
        where = np.searchsorted(ctx, peds)
        return peds, mean[0, where].astype(np.float32), cov[0, where].astype(np.float32)

    def forecast(self, env, cols):
        r = env.data_row
        crowd = getattr(env, "crowd", None)
        if crowd is not None and crowd.deviated(slice(max(r - OBS_LEN + 1, 0), r + 1)):
            peds, pmean, pcov = self._compute(env, r, env.crowd_positions)  # depends on the ego: not memoised
        else:
            peds, pmean, pcov = self._row(env, r)
        mean = np.zeros((len(cols), self.horizon, 2))
        cov = np.zeros((len(cols), self.horizon, 2, 2))
        is_ped = env.replay.is_pedestrian[cols]
        if is_ped.any():
            where = np.searchsorted(peds, cols[is_ped])
            mean[is_ped] = pmean[where]
            cov[is_ped] = pcov[where]
        if (~is_ped).any():
            mean[~is_ped], _ = ConstantVelocityForecaster.forecast(self, env, cols[~is_ped])
        return mean, cov


#: registry: config name -> factory(config) -> Forecaster
FORECASTERS: dict[str, Callable[[dict], Forecaster]] = {
    "none": NoForecaster,
    "constant_velocity": ConstantVelocityForecaster,
    "ground_truth": GroundTruthForecaster,
    "pcg": PCGForecaster,
    "pcg_cached": CachedPCGForecaster,
}


def _registered(name: str) -> Callable[[dict], Forecaster]:
    """The registry's factory for ``name``; an unknown name is a ``ValueError`` listing the known ones."""
    from .config import FORECASTER

    return FORECASTER.type_of(name, "config['forecaster']")


def evaluation_forecaster(forecaster: str | dict) -> str | dict:
    """The forecaster a policy trained with ``forecaster`` is tested with: ``"pcg"`` for
    ``"pcg_cached"`` (ego-independent forecasts are for training speed only), the forecaster itself
    otherwise. Takes a name (returns a name) or ``{"type": name, **options}`` (returns the test
    forecaster's dict with the options it shares). The driving study's scripts
    (``studies/driving/driving_study.sh``, ``safety_study.sh``, ``agents.analysis``) all read this one rule."""
    if isinstance(forecaster, dict):
        name = evaluation_forecaster(forecaster.get("type"))
        keep = getattr(_registered(name), "SCHEMA", Forecaster.SCHEMA).names
        return {"type": name, **{k: v for k, v in forecaster.items() if k in keep}}
    return getattr(_registered(forecaster), "evaluated_with", None) or forecaster


def forecaster_name(forecaster: str | dict) -> str:
    """The type name of a ``config["forecaster"]`` value (a name or ``{"type": name, ...}``)."""
    return forecaster if isinstance(forecaster, str) else forecaster["type"]


def make_forecaster(config: dict) -> Forecaster:
    """The forecaster of env config ``config`` (its ``"forecaster"`` entry, a name or an options dict;
    ``checkpoint="auto"`` resolved against its ``"dataset"``)."""
    options = forecaster_options(config)
    return _registered(options["type"])(options)
