"""The command line: train tiny models on a synthetic recording, evaluate them on HBS, draw the figure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from predictor.__main__ import main
from predictor.data import build_windows
from predictor.data.synthetic import random_plaza
from predictor.train import PredictorTrainConfig, train


def _synthetic_splits():
    ws = build_windows(random_plaza(80, pedestrians=14, seed=2))
    n = len(ws)
    return (ws.subset(np.arange(0, int(0.7 * n))), ws.subset(np.arange(int(0.7 * n), n)),
            "synthetic plaza, first 70 % / last 30 % of windows")


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    windows = _synthetic_splits()
    logs: list[str] = []
    paths = {}
    for name in ("pcg", "linear", "constant-velocity"):
        paths[name] = train(name, d / name, PredictorTrainConfig(epochs=2, batch_size=8), progress=False,
                            windows=windows, log=logs.append)
    return d, paths, logs


def test_train_writes_checkpoints_history_and_resumes(tiny_runs):
    d, paths, logs = tiny_runs
    run = d / "pcg"
    assert (run / "last.pt").is_file() and paths["pcg"] == run / "best.pt"
    hist = json.loads((run / "history.json").read_text())
    assert [h["epoch"] for h in hist] == [0, 1] and all("val_ade" in h for h in hist)
    # resume to 3 epochs: continues at epoch 2, does not restart
    out: list[str] = []
    train("pcg", run, PredictorTrainConfig(epochs=3, batch_size=8), resume=True, progress=False,
          windows=_synthetic_splits(), log=out.append)
    assert any("resumed" in s and "epoch 2" in s for s in out)
    assert [h["epoch"] for h in json.loads((run / "history.json").read_text())] == [0, 1, 2]


def test_a_resumed_run_is_the_same_as_an_uninterrupted_one(tmp_path):
    # why the 200-epoch runs could continue the 60-epoch ones: 2 + 1 epochs == 3 epochs, bit for bit
    from predictor.checkpoint import load_checkpoint

    windows = _synthetic_splits()
    train("vanilla-lstm", tmp_path / "straight", PredictorTrainConfig(epochs=3, batch_size=8), progress=False,
          windows=windows, log=lambda _: None)
    train("vanilla-lstm", tmp_path / "resumed", PredictorTrainConfig(epochs=2, batch_size=8), progress=False,
          windows=windows, log=lambda _: None)
    train("vanilla-lstm", tmp_path / "resumed", PredictorTrainConfig(epochs=3, batch_size=8), resume=True,
          progress=False, windows=windows, log=lambda _: None)
    a = load_checkpoint(tmp_path / "straight" / "last.pt")["state_dict"]
    b = load_checkpoint(tmp_path / "resumed" / "last.pt")["state_dict"]
    assert a.keys() == b.keys() and all(bool((a[k] == b[k]).all()) for k in a)


def test_fine_tuning_starts_from_the_checkpoints_weights_and_refuses_another_model(tiny_runs, tmp_path):
    from predictor.checkpoint import load_checkpoint
    from predictor.errors import UsageError

    _, paths, _ = tiny_runs
    source = load_checkpoint(paths["pcg"])
    windows = _synthetic_splits()
    # learning rate 0: the fine-tuned weights are the starting ones, so they must be the checkpoint's
    config = PredictorTrainConfig(epochs=1, batch_size=8, lr=0.0, init=str(paths["pcg"]))
    best = train("pcg", tmp_path / "tuned", config, progress=False, windows=windows, log=lambda _: None)
    tuned = load_checkpoint(best)
    assert tuned["state_dict"].keys() == source["state_dict"].keys()
    assert all(bool((tuned["state_dict"][k] == source["state_dict"][k]).all()) for k in source["state_dict"])
    assert tuned["meta"]["init"].startswith(f"{paths['pcg']} (sha256 ")
    # from random weights the same run ends elsewhere
    fresh = train("pcg", tmp_path / "fresh", PredictorTrainConfig(epochs=1, batch_size=8, lr=0.0), progress=False,
                  windows=windows, log=lambda _: None)
    other = load_checkpoint(fresh)["state_dict"]
    assert not all(bool((other[k] == source["state_dict"][k]).all()) for k in source["state_dict"])
    with pytest.raises(UsageError, match="a 'pcg' checkpoint; fine-tuning --model vanilla-lstm needs"):
        train("vanilla-lstm", tmp_path / "wrong", PredictorTrainConfig(epochs=1, init=str(paths["pcg"])),
              progress=False, windows=windows, log=lambda _: None)
    with pytest.raises(UsageError, match="no such checkpoint file"):
        train("pcg", tmp_path / "missing", PredictorTrainConfig(epochs=1, init=str(tmp_path / "none.pt")),
              progress=False, windows=windows, log=lambda _: None)


def test_evaluate_cli_on_hbs(tiny_runs, hbs, tmp_path, capsys):
    _, paths, _ = tiny_runs
    rc = main(["evaluate", "--runs", f"pcg={paths['pcg']}", f"linear={paths['linear']}",
               f"constant-velocity={paths['constant-velocity']}",
               "--out", str(tmp_path), "--max-windows", "12", "--samples", "3"])
    assert rc == 0
    md = (tmp_path / "tables.md").read_text()
    assert "windows: 12 (test split)" in md and "leak-free" in md and "best-of-3 joint" in md
    res = json.loads((tmp_path / "tables.json").read_text())
    assert set(res["models"]) == {"pcg", "linear", "constant-velocity"}
    for rule in ("deterministic", "joint", "per-agent"):
        assert res["models"]["pcg"]["metrics"][rule]["ade"]["mean"] > 0
    # per-agent selection can only beat joint selection on ADE; a deterministic model is unchanged
    m = res["models"]["pcg"]["metrics"]
    assert m["per-agent"]["ade"]["mean"] <= m["joint"]["ade"]["mean"] + 1e-9
    lin = res["models"]["linear"]["metrics"]
    assert lin["joint"]["ade"]["mean"] == lin["deterministic"]["ade"]["mean"]
    assert (tmp_path / "tables.csv").read_text().startswith("model,rule,metric")
    # the sampling rule and every learned model's sample_scale are stated; ADE by grid occupancy
    from predictor.checkpoint import load_checkpoint

    assert "noise is scaled by the checkpoint's sample_scale, fitted on the validation split" in md
    assert res["models"]["pcg"]["sample_scale"] == [load_checkpoint(paths["pcg"])["config"]["sample_scale"]]
    assert res["models"]["linear"]["sample_scale"] == [None] and "sample_scale of the learned checkpoints" in md
    assert "by interaction-grid occupancy" in md
    assert sum(m["joint"][f"n_{g}"]["mean"] for g in ("pgrid", "vgrid", "nogrid") if f"n_{g}" in m["joint"]) >= 1
    # the model card reads the bundled checkpoints' metadata and their own results files
    import shutil

    from predictor.modelcard import render

    for name in ("pv-cg", "pv-cg-env-holdout"):
        shutil.copy(tmp_path / "tables.json", tmp_path / f"bundled_{name}.json")
    assert main(["evaluate", "--runs", f"pcg={paths['pcg']}", "--out", str(tmp_path), "--max-windows", "12",
                 "--samples", "3", "--noise", "0,0.01", "--name", "bundled_pv-cg"]) == 0
    card = render(tmp_path, "abc123")
    assert "Gaussian tracking noise" in card and "| PV-CollisionGrid |" in card
    assert "## `pv-cg` (pv-cg.pt)" in card and "## `pv-cg-env-holdout`" in card
    assert "## `pv-cg-rotated` (pv-cg-rotated.pt)" in card and card.count(" --rotate`") == 1  # its command
    assert "| best-of-3 joint |" in card and "--holdout env-test" in card and "commit abc123" in card
    assert render(tmp_path, {"pv-cg": "def456"}).count("commit def456") == 1  # per checkpoint


def test_evaluate_rejects_bad_runs(tiny_runs, hbs, tmp_path):
    _, paths, _ = tiny_runs
    # user mistakes end with one line, no traceback
    with pytest.raises(SystemExit, match="error: --runs entry .* MODEL=CKPT"):
        main(["evaluate", "--runs", str(paths["pcg"]), "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="error: .*listed under"):
        main(["evaluate", "--runs", f"vanilla-lstm={paths['pcg']}", "--out", str(tmp_path), "--max-windows", "2"])
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint\n")
    with pytest.raises(SystemExit, match=f"error: checkpoint {text} cannot be read safely"):
        main(["evaluate", "--runs", f"pcg={text}", "--out", str(tmp_path), "--max-windows", "2"])
    with pytest.raises(SystemExit, match="error: --noise: noise levels must be"):
        main(["evaluate", "--runs", f"pcg={paths['pcg']}", "--out", str(tmp_path), "--noise", "-1"])
    with pytest.raises(SystemExit, match="error: --rotate: rotation must be an angle in degrees or 'random'"):
        main(["evaluate", "--runs", f"pcg={paths['pcg']}", "--out", str(tmp_path), "--rotate", "sideways"])


def test_figure_cli(tiny_runs, hbs, tmp_path):
    _, paths, _ = tiny_runs
    out = tmp_path / "fig.png"
    assert main(["figure", "--runs", f"pcg={paths['pcg']}", f"constant-velocity={paths['constant-velocity']}",
                 "--out", str(out), "--samples", "3"]) == 0
    assert out.stat().st_size > 10_000


def test_help(capsys):
    for cmd in ([], ["train"], ["evaluate"], ["figure"]):
        with pytest.raises(SystemExit) as e:
            main(cmd + ["--help"])
        assert e.value.code == 0
    assert "--resume" in capsys.readouterr().out


def test_training_fits_and_stores_sample_scale(tiny_runs):
    from predictor.checkpoint import load_checkpoint
    from predictor.train import SAMPLE_SCALE_GRID

    _, paths, logs = tiny_runs
    ck = load_checkpoint(paths["pcg"])
    assert ck["config"]["sample_scale"] in SAMPLE_SCALE_GRID
    assert ck["meta"]["sample_scale_fitted_on"] == "validation split, best-of-20 joint ADE"
    assert set(json.loads(ck["meta"]["sample_scale_val_ade"])) == {f"{g:g}" for g in SAMPLE_SCALE_GRID}
    assert any("sample scale" in s for s in logs)


def test_calibrate_cli_round_trip(tiny_runs, tmp_path, monkeypatch, capsys):
    import torch

    import predictor.train as T
    from predictor.checkpoint import build_model, load_checkpoint, save_checkpoint

    _, paths, _ = tiny_runs
    ck = load_checkpoint(paths["pcg"])
    # an "old" checkpoint: no sample_scale, unit variance scale, holdout only in train_config
    cfg = {k: v for k, v in ck["config"].items() if k != "sample_scale"}
    cfg["variance_scale"] = [1.0] * 6
    meta = {k: v for k, v in ck["meta"].items() if k != "holdout"}
    old = save_checkpoint(tmp_path / "old.pt", kind="learned", config=cfg, state_dict=ck["state_dict"], meta=meta,
                          training={"epoch": 1})
    train_ws, val_ws, note = _synthetic_splits()
    asked = []

    def fake_splits(holdout="none", data=None, **_):
        asked.append(holdout)
        return None, train_ws, val_ws, val_ws, note

    monkeypatch.setattr(T, "load_splits", fake_splits)
    assert main(["calibrate", str(old)]) == 0
    assert asked == ["none"] and "sample_scale 1 ->" in capsys.readouterr().out
    new = load_checkpoint(old)
    assert new["config"]["sample_scale"] in T.SAMPLE_SCALE_GRID and new["training"] == {"epoch": 1}
    assert new["meta"]["sample_scale_fitted_on"] == "validation split, best-of-20 joint ADE"
    model = build_model(new)
    for k, v in ck["state_dict"].items():
        assert torch.equal(model.state_dict()[k], v), k  # weights untouched
    data = T.Tensors(val_ws, model.config)
    assert new["config"]["variance_scale"] == T.fit_variance_scale(model, data)
    assert new["config"]["sample_scale"] == T.fit_sample_scale(model, data)[0]
    # --keep-variance-scale leaves the calibration alone; non-learned checkpoints are refused
    assert main(["calibrate", "--keep-variance-scale", str(old)]) == 0
    assert load_checkpoint(old)["config"]["variance_scale"] == new["config"]["variance_scale"]
    kept = save_checkpoint(tmp_path / "kept.pt", kind="learned", config=cfg, state_dict=ck["state_dict"], meta=meta)
    assert main(["calibrate", "--keep-variance-scale", str(kept)]) == 0
    assert load_checkpoint(kept)["config"]["variance_scale"] == [1.0] * 6
    with pytest.raises(SystemExit, match="error: .*only learned"):
        main(["calibrate", str(paths["linear"])])
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.dut
def test_every_predictor_command_takes_dut(tiny_runs, dut, tmp_path):
    """train / evaluate / calibrate / figure / noise-gain on DUT (one test clip where a command scores a split)."""
    from predictor.data.dut import DUT_SPLIT

    clip = DUT_SPLIT["test"][0]
    _, paths, _ = tiny_runs
    cv = tmp_path / "cv"
    assert main(["train", "--model", "constant-velocity", "--data", "dut", "--out", str(cv)]) == 0
    assert main(["evaluate", "--runs", f"constant-velocity={cv / 'best.pt'}", f"pcg={paths['pcg']}", "--data", "dut",
                 "--scene", clip, "--out", str(tmp_path), "--name", "dut", "--samples", "3"]) == 0
    header = json.loads((tmp_path / "dut.json").read_text())["header"]
    assert "dut" in header["data"] and header["windows"] > 0
    assert main(["calibrate", "--data", "dut", "--keep-variance-scale", str(paths["pcg"])]) == 0
    assert main(["figure", "--runs", f"pcg={paths['pcg']}", "--data", "dut", "--scene", clip,
                 "--out", str(tmp_path / "f.png"), "--samples", "2"]) == 0
    assert main(["noise-gain", "--runs", f"pcg={paths['pcg']}", "--data", "dut", "--max-targets", "10"]) == 0


@pytest.mark.dut
def test_a_recording_at_another_rate_is_refused_with_how_to_resample(tiny_runs, dut, tmp_path):
    _, paths, _ = tiny_runs
    with pytest.raises(SystemExit, match=r"error: .*4 Hz.*2 Hz.*resample"):
        main(["evaluate", "--runs", f"pcg={paths['pcg']}", "--data", "dut", "--resample", "4", "--out", str(tmp_path),
              "--samples", "2"])
