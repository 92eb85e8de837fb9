"""The env-facing interface: Predictor / ConstantVelocityPredictor.predict."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from predictor.checkpoint import save_checkpoint
from predictor.data import build_windows
from predictor.data.synthetic import entering_and_leaving, random_plaza, straight_walkers
from predictor.inference import BUNDLED, ConstantVelocityPredictor, Predictor, bundled_checkpoint
from predictor.models import ModelConfig, TrajectoryLSTM
from predictor.train import Tensors, predict_tensors


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch.manual_seed(0)
    m = TrajectoryLSTM(ModelConfig(model="pcg", embedding=8, hidden=16))
    p = save_checkpoint(tmp_path_factory.mktemp("ck") / "tiny.pt", kind="learned", config=m.config.to_dict(),
                        state_dict=m.state_dict(), meta={"obs_len": 6, "pred_len": 6, "dt": 0.5})
    return Predictor.load(str(p))


def _inputs(ws, n=None):
    O = ws.obs_len
    n = len(ws) if n is None else n
    targets = ws.is_target[:n] & ws.present[:n, O - 1]
    return ws.positions[:n, :O], ws.present[:n, :O], ws.agent_class[:n], targets


def test_shapes_zeros_and_determinism(tiny):
    ws = build_windows(random_plaza(40, pedestrians=10, seed=1))
    pos, pres, cls, tg = _inputs(ws)
    mean, cov = tiny.predict(pos, pres, cls, tg)
    B, M = cls.shape
    assert mean.shape == (B, M, 6, 2) and cov.shape == (B, M, 6, 2, 2)
    assert np.all(mean[~tg] == 0) and np.all(cov[~tg] == 0)
    assert np.all(np.isfinite(mean)) and np.all(np.linalg.eigvalsh(cov[tg]) > 0)
    mean2, cov2 = tiny.predict(pos, pres, cls, tg)
    assert np.array_equal(mean, mean2) and np.array_equal(cov, cov2)
    assert (tiny.obs_len, tiny.pred_len, tiny.dt) == (6, 6, 0.5)


@pytest.mark.parametrize("fast", [True, False])
def test_online_api_and_evaluation_path_read_the_same_history(tiny, fast):
    """Predictor.predict (the env's and the examples' path) and the training/evaluation path
    (Tensors + predict_tensors) build their inputs from one definition of the history: same forecasts."""
    ws = build_windows(entering_and_leaving())
    pos, pres, cls, _ = _inputs(ws)
    tg = pres[:, ws.obs_len - 1] & (cls == 0)
    online = Predictor(tiny.model, fast=fast)
    mean, cov = online.predict(pos, pres, cls, tg)
    with torch.inference_mode():
        ref, ref_cov, _ = predict_tensors(tiny.model, Tensors(ws), torch.arange(len(ws)))
    np.testing.assert_allclose(mean[tg], ref[0].numpy()[tg], rtol=1e-6, atol=1e-6)  # float32: positions ~ 10 m
    np.testing.assert_allclose(cov[tg], ref_cov[0].numpy()[tg], rtol=1e-6, atol=1e-6)


def test_no_input_reads_the_future(tiny):
    """Corrupting every frame after the forecast frame (positions of every agent) and every velocity the
    recording carries changes no forecast: velocities come from the observed positions only."""
    import dataclasses

    ws = build_windows(entering_and_leaving())
    O = ws.obs_len
    bad_pos = ws.positions.copy()
    bad_pos[:, O:] = np.random.default_rng(0).normal(0, 50, bad_pos[:, O:].shape)
    bad = dataclasses.replace(ws, positions=bad_pos, velocities=np.full_like(ws.velocities, 99.0))
    with torch.inference_mode():
        ref, ref_cov, _ = predict_tensors(tiny.model, Tensors(ws), torch.arange(len(ws)))
        got, got_cov, _ = predict_tensors(tiny.model, Tensors(bad), torch.arange(len(ws)))
    assert torch.equal(ref, got) and torch.equal(ref_cov, got_cov)
    # the first observed frame of an agent that appears at the forecast frame has no velocity (0), and
    # the window's first frame never has one (nothing before the history is read)
    from predictor.history import history_velocities, velocity_known

    vel = history_velocities(ws.positions[:, :O], ws.present[:, :O], ws.dt)
    known = velocity_known(ws.present[:, :O])
    assert not known[:, 0].any() and np.all(vel[~known] == 0)


def test_partial_presence_and_padding(tiny):
    ws = build_windows(entering_and_leaving())
    pos, pres, cls, _ = _inputs(ws)
    O = ws.obs_len
    tg = pres[:, O - 1] & (cls == 0)  # every pedestrian present now, however short its history
    mean, _ = tiny.predict(pos, pres, cls, tg)
    assert np.all(np.isfinite(mean)) and np.all(mean[~tg] == 0)
    # padding slots and garbage at absent entries change nothing
    pos2 = np.where(pres[..., None], pos, 123.0).astype(np.float32)

    def pad(a, v):
        shape = a.shape[:-1] + (3,) if a.ndim == 2 else a.shape[:2] + (3,) + a.shape[3:]
        return np.concatenate([a, np.full(shape, v, a.dtype)], axis=a.ndim - 1 if a.ndim == 2 else 2)

    mean2, _ = tiny.predict(pad(pos2, 0.0), pad(pres, False), pad(cls, -1), pad(tg, False))
    np.testing.assert_allclose(mean2[:, : mean.shape[1]], mean, atol=1e-5)


def test_bad_inputs_are_named(tiny):
    ws = build_windows(straight_walkers())
    pos, pres, cls, tg = _inputs(ws, 2)
    with pytest.raises(ValueError, match="obs_len=6"):
        tiny.predict(pos[:, 1:], pres[:, 1:], cls, tg)
    with pytest.raises(ValueError, match="targets must have shape"):
        tiny.predict(pos, pres, cls, tg[:, :1])
    bad = tg.copy()
    bad[0, -1] = True
    cls2 = cls.copy()
    cls2[0, -1] = 1
    with pytest.raises(ValueError, match=r"targets\[0, .*not a pedestrian present"):
        tiny.predict(pos, pres, cls2, bad)


def test_constant_velocity_predictor_exact_on_straight_walkers():
    ws = build_windows(straight_walkers())
    pos, pres, cls, tg = _inputs(ws, 3)
    mean, cov = ConstantVelocityPredictor().predict(pos, pres, cls, tg)
    true = np.transpose(ws.positions[:3, ws.obs_len :], (0, 2, 1, 3))
    np.testing.assert_allclose(mean[tg], true[tg], atol=1e-4)
    assert np.all(np.linalg.eigvalsh(cov[tg]) > 0)


@pytest.mark.parametrize("name", ["pv-cg", "pv-cg-env-holdout"])
def test_bundled_checkpoints_beat_constant_velocity_on_hbs_clean_and_under_noise(name, hbs):
    """The bundled (noise-augmented) checkpoints are better than constant velocity on clean HBS test
    windows and under 2 cm of tracking noise on every observed position (a clean-trained model is 3x
    worse than constant velocity there)."""
    from predictor.data import split_windows
    from predictor.history import noisy_windows

    p = Predictor.load(name=name)
    assert bundled_checkpoint(name).is_file()
    ws = build_windows(hbs)
    ws = ws.subset(split_windows(ws, hbs.num_frames).test[:300])
    for sigma in (0.0, 0.02):
        noisy = noisy_windows(ws, sigma, seed=0)
        pos, pres, cls, tg = _inputs(noisy)
        true = np.transpose(ws.positions[:, ws.obs_len :], (0, 2, 1, 3))
        ade = {}
        for k, pr in (("model", p), ("cv", ConstantVelocityPredictor())):
            mean, cov = pr.predict(pos, pres, cls, tg)
            ade[k] = np.linalg.norm(mean[tg] - true[tg], axis=-1).mean()
        assert ade["model"] < 0.95 * ade["cv"], (name, sigma, ade)


def test_the_rotated_checkpoint_keeps_its_accuracy_when_the_plaza_is_turned_and_pv_cg_does_not(hbs):
    """pv-cg has learned HBS's walking directions: on the HBS test windows rotated by 90 degrees it is no
    better than constant velocity. pv-cg-rotated (trained on rotated windows) is as good as there as on
    the windows as recorded."""
    from predictor.data import split_windows
    from predictor.history import rotated_windows

    assert set(BUNDLED) == {"pv-cg", "pv-cg-env-holdout", "pv-cg-rotated"}
    ws = build_windows(hbs)
    ws = ws.subset(split_windows(ws, hbs.num_frames).test[:300])
    ade = {}
    for deg in (0, 90):
        turned = rotated_windows(ws, deg)
        pos, pres, cls, tg = _inputs(turned)
        true = np.transpose(turned.positions[:, ws.obs_len :], (0, 2, 1, 3))
        for k, pr in (("pv-cg", Predictor.load(name="pv-cg")), ("pv-cg-rotated", Predictor.load(name="pv-cg-rotated")),
                      ("cv", ConstantVelocityPredictor())):
            mean, _ = pr.predict(pos, pres, cls, tg)
            ade[k, deg] = np.linalg.norm(mean[tg] - true[tg], axis=-1).mean()
    assert ade["cv", 90] == pytest.approx(ade["cv", 0], rel=1e-4)  # constant velocity turns with the plaza
    assert ade["pv-cg", 90] > 0.95 * ade["cv", 90], ade
    for deg in (0, 90):
        assert ade["pv-cg-rotated", deg] < 0.85 * ade["cv", deg], ade
    assert abs(ade["pv-cg-rotated", 90] - ade["pv-cg-rotated", 0]) < 0.05 * ade["pv-cg-rotated", 0], ade


def test_numpy_fast_path_matches_torch_rollout(tiny):
    ws = build_windows(random_plaza(50, pedestrians=12, vehicles=3, cyclists=1, seed=4))
    pos, pres, cls, tg = _inputs(ws)
    slow = Predictor(tiny.model, fast=False)
    assert tiny._fast is not None and slow._fast is None
    a, b = tiny.predict(pos, pres, cls, tg), slow.predict(pos, pres, cls, tg)
    np.testing.assert_allclose(a[0], b[0], atol=1e-4)
    np.testing.assert_allclose(a[1], b[1], atol=1e-5)
