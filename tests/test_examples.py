"""Every script in examples/ runs (tiny settings) and does what it says; so does the demo."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load_example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quickstart(hbs, capsys):
    load_example("quickstart").main(["--scenario", "260"])
    out = capsys.readouterr().out
    assert "observation space" in out and "'pedestrians': (60, 16)" in out
    assert "scripted policy: {'return'" in out and "'is_success': True" in out  # the scripted driver reaches the goal


def test_custom_dataset_on_a_synthetic_csv(capsys):
    load_example("custom_dataset").main(["--steps", "5"])
    out = capsys.readouterr().out
    assert "Recording(" in out and "WindowSet(" in out and "driving scenarios" in out
    assert "4 driving scenarios" in out  # one per synthetic car


def test_custom_dataset_on_a_user_csv(tmp_path, capsys):
    from predictor.data.synthetic import SceneBuilder, write_csv

    b = SceneBuilder(60)
    for i in range(6):
        b.add((10.0 + 2 * i, 0.0), (0.0, 1.0))
    b.add((0.0, 20.0), (3.0, 0.0), first=5, last=40, cls="vehicle")
    rec = b.build()
    path = tmp_path / "mine.csv"
    write_csv(rec, path)
    text = path.read_text().replace(",vehicle,", ",tram,")
    path.write_text(text)
    load_example("custom_dataset").main([str(path), "--label", "tram=vehicle", "--steps", "3"])
    assert "1 driving scenarios" in capsys.readouterr().out


def test_evaluate_predictor(hbs, tmp_path, capsys):
    out = tmp_path / "forecast.png"
    load_example("evaluate_predictor").main(["--window", "500", "--out", str(out)])
    text = capsys.readouterr().out
    assert "ADE" in text and out.stat().st_size > 10_000
    from matplotlib.image import imread

    assert imread(out)[..., :3].std() > 0.01


def test_record_video(hbs, tmp_path):
    load_example("record_video").main(["--out", str(tmp_path / "videos"), "--max-steps", "4"])
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1
    import imageio.v2 as imageio

    frames = imageio.mimread(videos[0])
    assert len(frames) >= 4 * 5  # intermediate (10 Hz) frames while recording, not only the 2 Hz decisions
    assert np.asarray(frames[-1]).std() > 1  # not a blank frame


def test_train_ppo(hbs, tmp_path):
    out = tmp_path / "ppo"
    load_example("train_ppo").main(["--timesteps", "256", "--n-steps", "128", "--n-envs", "1", "--out", str(out)])
    from stable_baselines3 import PPO

    model = PPO.load(str(out) + ".zip", device="cpu")
    assert model.num_timesteps >= 256
    assert (tmp_path / "ppo_vecnormalize.pkl").is_file()
    # evaluated as it was trained: the env's default rules (bicycle), constant-velocity forecasts, its statistics
    from agents import evaluate as ev

    results = ev.main(
        ["--policy", str(out) + ".zip", "--scenarios", "248", "--out-dir", str(tmp_path / "res"), "--no-progress"]
    )
    protocol = results["paper"]["protocol"]
    assert protocol["rules"] == "highway" and protocol["forecaster"] == "constant_velocity"
    assert protocol["action"] == "ContinuousAction" and protocol["normalization"].endswith(".pkl")


def test_demo(hbs, tmp_path, capsys):
    from agents.demo import main

    out = tmp_path / "demo.gif"
    assert main(["--scenario", "271", "--out", str(out), "--size", "320x240"]) == 0
    text = capsys.readouterr().out
    assert "recorded human driver" in text and "ppo_paper_pcg (pcg forecasts)" in text
    assert "forecaster     pcg (bundled checkpoint pv-cg-env-holdout)" in text  # the header says what ran
    import imageio.v2 as imageio

    frames = imageio.mimread(out)
    assert len(frames) > 20 and np.asarray(frames[len(frames) // 2]).std() > 1
    assert f"video: {out} ({len(frames)} frames written, 10 fps;" in text  # the frames in the file, not those captured
    last = np.asarray(frames[-1])[..., :3]
    assert (last[-8:] < 40).mean() > 0.5 and (last[-8:] > 200).any()  # the outcome line on its dark band


def test_demo_refuses_black_frames_from_the_dummy_video_driver(hbs, tmp_path):
    import os
    import subprocess
    import sys

    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    out = tmp_path / "black.gif"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.demo",
            "--policy",
            "human",
            "--forecaster",
            "none",
            "--out",
            str(out),
            "--size",
            "160x120",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert "Traceback" not in proc.stderr
    if proc.returncode == 0:  # the env's viewer may switch to the offscreen driver itself: then the frames are drawn
        import imageio.v2 as imageio

        assert np.asarray(imageio.mimread(out)[-1]).std() > 1
        return
    assert proc.returncode == 1 and not out.exists()
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and "SDL_VIDEODRIVER=offscreen" in last
    assert "Traceback" not in proc.stderr and "recorded human driver" not in proc.stdout  # no episode table after it


def test_demo_human_and_bad_policy(hbs, tmp_path, capsys):
    from agents.demo import main

    assert (
        main(["--policy", "human", "--forecaster", "none", "--out", str(tmp_path / "h.gif"), "--size", "320x240"]) == 0
    )
    lines = capsys.readouterr().out.splitlines()
    human_rows = [
        line for line in lines if line.startswith("human (replay)") or line.startswith("recorded human driver")
    ]
    assert len(human_rows) == 2 and human_rows[0].split()[2:] == human_rows[1].split()[3:]  # same drive, same numbers
    from agents.cli import main as sharedspace

    with pytest.raises(SystemExit, match="^error: no trained policy at .*nothing"):
        sharedspace(["demo", "--policy", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.gif")])


def test_sharedspace_command_dispatch(capsys):
    from agents.cli import main

    assert main([]) == 2
    assert main(["nope"]) == 2
    assert "unknown command 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["data", "--help"])
    assert e.value.code == 0 and "--plot" in capsys.readouterr().out


ROOT = Path(__file__).resolve().parents[1]


def _code_blocks(text: str, language: str) -> list[str]:
    import re

    return re.findall(rf"```{language}\n(.*?)```", text, flags=re.S)


def test_the_readme_python_snippets_run(hbs, dut, capsys, tmp_path, monkeypatch):
    blocks = _code_blocks((ROOT / "README.md").read_text(), "python")
    assert len(blocks) >= 4  # the environment, reactive pedestrians, the predictor, your own data
    monkeypatch.chdir(tmp_path)  # the own-data snippet writes runs/my-pcg
    spaces = []
    for block in blocks:
        namespace: dict = {}
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the README's own code
        spaces.append(namespace)
    assert "(60, 16)" in capsys.readouterr().out  # the environment snippet printed its observation
    assert spaces[1]["env"].unwrapped.config["pedestrians"] == "social_force"
    predictor = next(ns for ns in spaces if "cov" in ns)
    mean, cov = predictor["mean"], predictor["cov"]  # the predictor snippet: (B, M, 6, 2) metres
    assert mean.shape == (1, 2, 6, 2) and cov.shape == (1, 2, 6, 2, 2)
    assert mean[0, 0, -1, 0] > 3.0 and mean[0, 1, -1, 0] < 7.0  # both keep walking on from x = 3 and x = 7
    own = next(ns for ns in spaces if "run_evaluation" in ns)  # trained 2 epochs on DUT, tested on its test clips
    assert (tmp_path / "runs" / "my-pcg" / "best.pt").is_file()
    assert own["results"]["header"]["windows"] == len(own["splits"].test) > 0
    assert 0.0 < own["ade"] < 5.0


def test_the_readme_install_commands_are_what_ci_runs():
    install = _code_blocks((ROOT / "README.md").read_text(), "bash")[0].strip().splitlines()
    ci = [line.replace(" --quiet", "") for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.startswith(("pip install", "python -m pytest"))]
    assert install == ci == ["pip install torch==2.13.0", 'pip install -e ".[dev]"', "python -m pytest"]
