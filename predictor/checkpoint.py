"""Checkpoints: weights and config only, loadable with ``torch.load(weights_only=True)``.

A checkpoint is a dict of plain types and tensors::

    {"format": "sharedspace-predictor", "format_version": 1,
     "kind": "learned" | "constant-velocity" | "linear" | "least-squares",
     "config": {...}, "state_dict": {...}, "meta": {...}, "training": {...} (optional)}

Writing is atomic (temporary file + ``os.replace``). Loading never executes code.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from .data.atomic import atomic_path

FORMAT = "sharedspace-predictor"
FORMAT_VERSION = 1
KINDS = ("learned", "constant-velocity", "linear", "least-squares")


class CheckpointError(ValueError):
    """A checkpoint file that is missing, corrupt, of another format or not matching its model."""


def save_checkpoint(
    path: str | os.PathLike,
    *,
    kind: str,
    config: dict,
    state_dict: dict[str, torch.Tensor] | None = None,
    meta: dict | None = None,
    training: dict | None = None,
) -> Path:
    """Write a checkpoint atomically; returns the path."""
    if kind not in KINDS:
        raise ValueError(f"unknown checkpoint kind {kind!r}; expected one of {KINDS}")
    obj: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "config": dict(config),
        "state_dict": {k: v.detach().cpu().clone() for k, v in (state_dict or {}).items()},
        "meta": dict(meta or {}),
    }
    if training is not None:
        obj["training"] = training
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return path


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read and validate a checkpoint (``weights_only=True``: no code runs).

    Raises:
        CheckpointError: naming the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated, tampered, pickled code, not a torch file...
        raise CheckpointError(
            f"checkpoint {path} cannot be read safely (corrupt or not a weights-only file): {exc}"
        ) from exc
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a {FORMAT} checkpoint (missing or wrong 'format' field)")
    if obj.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has format_version {obj.get('format_version')!r}, this code reads {FORMAT_VERSION}"
        )
    if obj.get("kind") not in KINDS:
        raise CheckpointError(f"{path} has unknown kind {obj.get('kind')!r}; expected one of {KINDS}")
    for key, typ in (("config", dict), ("state_dict", dict), ("meta", dict)):
        if not isinstance(obj.get(key), typ):
            raise CheckpointError(f"{path}: field {key!r} is missing or not a {typ.__name__}")
    obj["path"] = str(path)
    return obj


def build_model(ckpt: dict):
    """The :class:`~predictor.models.TrajectoryLSTM` of a learned checkpoint, weights loaded, in eval mode.

    Raises:
        CheckpointError: when the config is invalid or the weights do not match it.
    """
    from .models import ModelConfig, TrajectoryLSTM

    where = ckpt.get("path", "<checkpoint>")
    if ckpt["kind"] != "learned":
        raise CheckpointError(f"{where} holds a {ckpt['kind']!r} model, not a learned one")
    try:
        config = ModelConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{where}: invalid model config: {exc}") from exc
    model = TrajectoryLSTM(config)
    want = model.state_dict()
    got = ckpt["state_dict"]
    missing = sorted(set(want) - set(got))
    extra = sorted(set(got) - set(want))
    bad = [k for k in want if k in got and tuple(got[k].shape) != tuple(want[k].shape)]
    if missing or extra or bad:
        detail = []
        if missing:
            detail.append(f"missing {missing}")
        if extra:
            detail.append(f"unexpected {extra}")
        if bad:
            detail.append("shape mismatch "
                          + ", ".join(f"{k}: file {tuple(got[k].shape)} vs model {tuple(want[k].shape)}" for k in bad))
        raise CheckpointError(f"{where}: weights do not match the {config.model!r} config: " + "; ".join(detail))
    model.load_state_dict(got)
    model.eval()
    return model
