"""Every command line reports a missing dataset or a malformed file in one line, never a traceback."""

from __future__ import annotations

import pytest

from agents.cli import main as sharedspace


@pytest.fixture
def no_data(tmp_path, monkeypatch):
    import sharedspace_env.env

    monkeypatch.setenv("SHAREDSPACE_DATA", str(tmp_path / "nowhere"))
    monkeypatch.setattr(sharedspace_env.env, "_RECORDINGS", {})  # recordings other tests loaded stay out of reach
    return tmp_path


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--policy", "constant-speed", "--split", "test", "--no-progress", "--out-dir", "OUT"],
        ["train", "--run-dir", "RUN", "--total-timesteps", "256", "--vec-env", "subproc"],
        ["predictor", "evaluate", "--runs", "linear=L.pt", "--out", "OUT"],
        ["env", "human", "--no-progress"],
        ["env", "scenarios"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_missing_hbs_is_one_clear_line(no_data, argv):
    argv = [str(no_data / a) if a in ("RUN", "OUT", "L.pt") else a for a in argv]
    with pytest.raises(SystemExit) as exc:
        sharedspace(argv)
    message = str(exc.value.code)
    assert message.startswith("error: ") and "SHAREDSPACE_DATA=" in message and "hbs.csv" in message


def test_malformed_recording_names_file_line_and_column(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("frame_id,agent_id,pos_x,pos_y,label,timestamp\n0,1,x,0,ped,0\n")
    with pytest.raises(SystemExit, match=r"bad.csv, line 2, column 'pos_x'"):
        sharedspace(
            [
                "train",
                "--run-dir",
                str(tmp_path / "run"),
                "--env-config",
                f'{{"recording": "{bad}"}}',
                "--vec-env",
                "subproc",
            ]
        )


# ---------------------------------------------------------------------------------------------
# The agents' commands: one line "error: ..." and a non-zero exit for every user mistake
# ---------------------------------------------------------------------------------------------
def _error(argv) -> str:
    """The one line a user mistake ends ``sharedspace ARGV`` with."""
    with pytest.raises(SystemExit) as exc:
        sharedspace(argv)
    message = str(exc.value.code)
    assert message.startswith("error: ") and "\n" not in message and "Traceback" not in message, message
    return message


@pytest.fixture
def bundled_copy(tmp_path):
    """A copy of the bundled ppo_paper_cv policy directory, to break."""
    import shutil

    from agents.policy import resolve_policy_path

    dest = tmp_path / "policy"
    shutil.copytree(resolve_policy_path("ppo_paper_cv").parent, dest)
    return dest


@pytest.mark.parametrize("command", ["evaluate", "demo"])
def test_a_corrupt_model_zip_is_one_line_naming_it(bundled_copy, command):
    (bundled_copy / "policy.zip").write_bytes(b"PK\x03\x04 truncated")
    message = _error(
        [command, "--policy", str(bundled_copy), *(["--out", str(bundled_copy / "x.gif")] if command == "demo" else [])]
    )
    assert f"{bundled_copy / 'policy.zip'}: cannot be read as a policy network" in message


def test_a_corrupt_normalization_json_is_one_line_naming_it(bundled_copy):
    (bundled_copy / "normalization.json").write_text('{"format": "sharedspace.MaskedVecNormalize/1", "obs_rms": ')
    message = _error(["evaluate", "--policy", str(bundled_copy)])
    assert f"{bundled_copy / 'normalization.json'}: not valid JSON (line 1" in message
    (bundled_copy / "normalization.json").write_text('{"format": "sharedspace.MaskedVecNormalize/1"}')
    assert f"{bundled_copy / 'normalization.json'}: missing or malformed entry 'norm_obs'" in _error(
        ["evaluate", "--policy", str(bundled_copy)]
    )


STANDIN = ["--env-id", "test_agents_standin_env:StandIn-v0", "--rules", "highway", "--no-progress"]


def test_evaluate_names_a_scenario_outside_the_split_and_a_misspelt_split(tmp_path):
    import test_agents_standin_env  # noqa: F401 - registers the stand-in env

    base = ["evaluate", "--policy", "constant-speed", *STANDIN, "--out-dir", str(tmp_path)]
    assert (
        _error(base + ["--scenarios", "14,9999"])
        == "error: --scenarios: scenario 9999 not in the test split (4 scenarios, ids 14-17)"
    )
    assert _error(base + ["--split", "tset"]) == (
        "error: --split 'tset': expected one of train, validation, test, all (did you mean 'test'?)"
    )
    assert not list(tmp_path.iterdir())  # refused before any episode


def test_a_misspelt_env_config_key_is_one_line_from_evaluate_and_train(tmp_path):
    message = _error(
        ["evaluate", "--policy", "constant-speed", "--env-config", '{"forcaster": "pcg"}', "--out-dir", str(tmp_path)]
    )
    assert "env config" in message and "'forcaster'" in message
    message = _error(["train", "--run-dir", str(tmp_path / "run"), "--env-config", '{"forcaster": "pcg"}'])
    assert "env config of the run" in message and "'forcaster'" in message and not (tmp_path / "run").exists()
    assert "--env-config: not valid JSON" in _error(
        ["evaluate", "--policy", "constant-speed", "--env-config", "{forecaster"]
    )


def test_demo_refuses_a_bad_forecaster_size_or_video_format_before_any_work(tmp_path, monkeypatch):
    out = str(tmp_path / "d.gif")
    assert _error(["demo", "--forecaster", "bogus", "--out", out]).startswith(
        "error: --forecaster 'bogus': expected one of "
    )
    assert _error(["demo", "--forecaster", "pcg_cahced", "--out", out]).endswith("(did you mean 'pcg_cached'?)")
    assert _error(["demo", "--size", "abc", "--out", out]) == (
        "error: --size 'abc': expected WIDTHxHEIGHT in pixels, each at least 16, e.g. 640x480"
    )
    assert "expected a .gif or .mp4 file" in _error(["demo", "--out", str(tmp_path / "d.avi")])
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a)
    )
    message = _error(["demo", "--out", str(tmp_path / "d.mp4")])
    assert 'needs imageio-ffmpeg, the video extra: pip install "sharedspace[video]"' in message
    assert "--video-format mp4" in _error(
        ["evaluate", "--policy", "constant-speed", "--video", "248", "--video-format", "mp4"]
    )
    assert not list(tmp_path.iterdir())


def test_argparse_mistakes_are_one_line_too(capsys):
    with pytest.raises(SystemExit) as exc:
        sharedspace(["evaluate", "--scenarios", "a,b"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: python -m agents.evaluate: argument --scenarios: expected comma-separated integers")
    assert err.count("\n") == 1
    with pytest.raises(SystemExit):
        sharedspace(["train", "--env-config", "{bad"])
    assert "argument --env-config: not valid JSON" in capsys.readouterr().err


def test_device_and_split_mistakes_are_one_line(tmp_path, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert "--device cuda: CUDA is not available here" in _error(
        ["evaluate", "--policy", "constant-speed", "--device", "cuda"]
    )
    assert "--device 'gpu': expected cpu, cuda" in _error(["demo", "--device", "gpu", "--out", str(tmp_path / "d.gif")])
    assert "train_split and val_split must be one of" in _error(
        ["train", "--run-dir", str(tmp_path), "--val-split", "valid"]
    )
    assert "--resume" in _error(["train", "--resume", str(tmp_path / "nothing")])


def test_a_policy_name_typo_suggests_the_bundled_one(tmp_path):
    message = _error(["evaluate", "--policy", "ppo_paper_pgc", "--out-dir", str(tmp_path)])
    assert (
        message.startswith("error: no trained policy at 'ppo_paper_pgc'")
        and "(did you mean 'ppo_paper_pcg'?)" in message
    )
