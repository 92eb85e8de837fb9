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
        sharedspace(["train", "--run-dir", str(tmp_path / "run"), "--env-config", f'{{"recording": "{bad}"}}', "--vec-env", "subproc"])
