"""Checkpoint round trip; refusal of tampered, corrupt and mismatched files."""

from __future__ import annotations

import os

import pytest
import torch

from predictor.checkpoint import CheckpointError, build_model, load_checkpoint, save_checkpoint
from predictor.models import ModelConfig, TrajectoryLSTM


def _save(tmp_path, name="pcg", **kw):
    torch.manual_seed(0)
    m = TrajectoryLSTM(ModelConfig(model=name, embedding=8, hidden=16))
    p = save_checkpoint(tmp_path / "m.pt", kind="learned", config=m.config.to_dict(), state_dict=m.state_dict(),
                        meta={"seed": 0}, **kw)
    return m, p


def test_round_trip_weights_only(tmp_path):
    m, p = _save(tmp_path, training={
        "epoch": 3,
        "optimizer": torch.optim.RMSprop(TrajectoryLSTM(ModelConfig(embedding=8, hidden=16)).parameters()).state_dict(),
    })
    raw = torch.load(p, weights_only=True)  # no code runs
    assert raw["format"] == "sharedspace-predictor" and raw["training"]["epoch"] == 3
    m2 = build_model(load_checkpoint(p))
    assert not m2.training
    for (k, a), (_, b) in zip(m.state_dict().items(), m2.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert m2.config == m.config
    assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves no temporary file


def test_refuses_pickled_code(tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    p = tmp_path / "evil.pt"
    torch.save({"format": "sharedspace-predictor", "x": Evil()}, p)
    with pytest.raises(CheckpointError, match="evil.pt.*cannot be read safely"):
        load_checkpoint(p)


def test_refuses_truncated_and_garbage(tmp_path):
    _, p = _save(tmp_path)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(p)
    g = tmp_path / "g.pt"
    g.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="g.pt"):
        load_checkpoint(g)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_refuses_other_formats(tmp_path):
    p = tmp_path / "sd.pt"
    torch.save({"weight": torch.zeros(2)}, p)
    with pytest.raises(CheckpointError, match="not a sharedspace-predictor checkpoint"):
        load_checkpoint(p)
    torch.save({"format": "sharedspace-predictor", "format_version": 99, "kind": "learned", "config": {},
                "state_dict": {}, "meta": {}}, p)
    with pytest.raises(CheckpointError, match="format_version 99"):
        load_checkpoint(p)


def test_refuses_mismatched_weights(tmp_path):
    m, p = _save(tmp_path)
    ck = load_checkpoint(p)
    ck["config"]["hidden"] = 32  # config says 32, weights are 16
    with pytest.raises(CheckpointError, match="shape mismatch"):
        build_model(ck)
    ck = load_checkpoint(p)
    ck["config"]["model"] = "vanilla-lstm"  # weights carry grid embeddings the config lacks
    with pytest.raises(CheckpointError, match="unexpected"):
        build_model(ck)
    ck = load_checkpoint(p)
    ck["config"]["dropout"] = 0.5
    with pytest.raises(CheckpointError, match="invalid model config"):
        build_model(ck)


def test_checkpoints_without_sample_scale_load_with_one(tmp_path):
    m, _ = _save(tmp_path)
    cfg = m.config.to_dict()
    assert cfg["sample_scale"] == 1.0
    del cfg["sample_scale"]  # a checkpoint written before the field existed
    p = save_checkpoint(tmp_path / "old.pt", kind="learned", config=cfg, state_dict=m.state_dict(), meta={})
    assert build_model(load_checkpoint(p)).config.sample_scale == 1.0
    cfg["sample_scale"] = "big"
    p = save_checkpoint(tmp_path / "bad.pt", kind="learned", config=cfg, state_dict=m.state_dict(), meta={})
    with pytest.raises(CheckpointError, match="sample_scale"):
        build_model(load_checkpoint(p))
