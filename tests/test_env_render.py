"""Rendering: headless rgb_array frames with the expected content, and RecordVideo's intermediate frames."""

from __future__ import annotations

import numpy as np

from predictor.data import AgentClass
from predictor.data.synthetic import SceneBuilder
from sharedspace_env import rendering
from sharedspace_env.env import SharedSpaceEnv


def scene():
    b = SceneBuilder(30)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    for i in range(6):
        b.add((4.0 + 3 * i, -6.0), (0.0, 1.0))  # a row of walkers crossing ahead
    b.add((40.0, 8.0), (-3.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((0.0, 12.0), (3.0, -0.5), cls=AgentClass.CYCLIST)
    return b.build()


def count(frame, color, tol=3):
    return int((np.abs(frame.astype(int) - np.array(color)).max(-1) <= tol).sum())


def test_rgb_array_frame_has_the_scene():
    env = SharedSpaceEnv(
        config={"recording": scene(), "scenario_protocol": "all", "split": "all", "forecaster": "constant_velocity",
                "screen_width": 400, "screen_height": 300},
        render_mode="rgb_array",
    )
    env.reset(options={"scenario_id": 0})
    env.step(np.array([0.0, 0.0], dtype=np.float32))
    frame = env.render()
    assert frame.shape == (300, 400, 3) and frame.dtype == np.uint8
    assert frame.std() > 5, "blank frame"
    assert count(frame, rendering.EGO_COLOR) > 20  # the ego sprite
    assert count(frame, rendering.OBSERVED_PEDESTRIAN_COLOR) + count(frame, rendering.PEDESTRIAN_COLOR) > 10
    assert count(frame, rendering.CAR_COLOR) > 5 and count(frame, rendering.CYCLIST_COLOR) > 5
    assert count(frame, rendering.SENSOR_COLOR) > 20 and count(frame, rendering.GOAL_COLOR) > 5
    assert count(frame, rendering.FORECAST_COLOR, tol=40) > 3
    # replayed road objects mirror the crowd for highway-env's APIs
    assert len(env.road.objects) == 1 + len(env._crowd_idx)
    # frames change as the scene moves
    env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert not np.array_equal(frame, env.render())
    env.close()


def test_recorder_captures_intermediate_frames(tmp_path):
    env = SharedSpaceEnv(config={"recording": scene(), "scenario_protocol": "all", "split": "all", "screen_width": 200,
                                 "screen_height": 150}, render_mode="rgb_array")
    rec = rendering.FrameRecorder(env)
    env.reset(seed=0, options={"scenario_id": 0})
    rec.capture()
    env.step(np.zeros(2, dtype=np.float32))
    rec.capture()
    assert len(rec.frames) == 1 + 5  # reset frame, 4 intermediate sub-steps, the decision frame (10 Hz / 2 Hz)
    assert not np.array_equal(rec.frames[1], rec.frames[2])
    rec.recording = False
    env.step(np.zeros(2, dtype=np.float32))
    assert len(rec.frames) == 6
    out = rec.save(tmp_path / "clip.gif", fps=10)
    assert (tmp_path / "clip.gif").stat().st_size > 0 and out.endswith(".gif")


def test_no_intermediate_rendering_without_a_recorder():
    plain = SharedSpaceEnv(config={"recording": scene(), "scenario_protocol": "all", "split": "all",
                                   "screen_width": 200, "screen_height": 150}, render_mode="rgb_array")
    plain.reset(options={"scenario_id": 0})
    plain.render()
    calls = []
    plain.viewer.display = lambda: calls.append(1)
    plain.step(np.zeros(2, dtype=np.float32))
    assert calls == []  # without a recorder, no intermediate re-rendering


def test_rendering_does_not_change_the_episode():
    """The tick-by-tick path used while recording gives bit-identical results to the batched path."""
    cfg = {"recording": scene(), "scenario_protocol": "all", "split": "all", "screen_width": 120, "screen_height": 90,
           "forecaster": "constant_velocity"}
    a = SharedSpaceEnv(config=cfg, render_mode="rgb_array")
    b = SharedSpaceEnv(config=cfg)
    rec = rendering.FrameRecorder(a)
    rng = np.random.default_rng(1)
    oa, _ = a.reset(seed=0, options={"scenario_id": 0})
    ob, _ = b.reset(seed=0, options={"scenario_id": 0})
    rec.capture()
    for _ in range(12):
        act = rng.uniform(-1, 1, 2).astype(np.float32)
        ra = a.step(act)
        rec.capture()
        rb = b.step(act)
        for k in oa:
            assert ra[0][k].tobytes() == rb[0][k].tobytes()
        assert ra[1:4] == rb[1:4] and ra[4] == rb[4]
        if ra[2] or ra[3]:
            break
    assert len(rec.frames) > 12  # intermediate frames were rendered on every step


def test_closing_one_viewer_does_not_break_another():
    cfg = {"recording": scene(), "scenario_protocol": "all", "split": "all", "screen_width": 120, "screen_height": 90}
    a = SharedSpaceEnv(config=cfg, render_mode="rgb_array")
    b = SharedSpaceEnv(config=cfg, render_mode="rgb_array")
    a.reset(seed=0)
    b.reset(seed=0)
    a.render()
    b.render()
    b.close()  # highway-env's viewer close() calls pygame.quit()
    a.step(np.zeros(2, dtype=np.float32))
    assert a.render().std() > 0
    a.close()


def _env(**config):
    base = {"recording": scene(), "scenario_protocol": "all", "split": "all", "forecaster": "constant_velocity",
            "screen_width": 400, "screen_height": 300}
    return SharedSpaceEnv(config={**base, **config}, render_mode="rgb_array")


def test_legend_is_drawn_in_its_corner_with_every_colour():
    with_legend, without = _env(render_reference_path=True), _env(render_reference_path=True, render_legend=False)
    for env in (with_legend, without):
        env.reset(options={"scenario_id": 0})
    a, b = with_legend.render(), without.render()
    changed = np.nonzero((a != b).any(-1))
    assert changed[0].size > 0
    top, right = changed[0].min(), changed[1].max()
    assert top > 300 // 2 and right < 400 // 2  # only the bottom-left corner differs
    box = a[top:, : right + 1]
    entries = with_legend.viewer.legend_entries()
    labels = [label for label, _ in entries]
    assert labels[:3] == ["ego", "pedestrian", "observed pedestrian"]
    assert {"forecast", "goal", "sensor range", "recorded path"} <= set(labels)
    for _, color in entries:
        assert count(box, color, tol=0) >= 50, color  # a 10 x 10 swatch each (partly behind nothing)
    plain = _env(forecaster="none")
    plain.reset(options={"scenario_id": 0})
    plain.render()
    labels = [label for label, _ in plain.viewer.legend_entries()]
    assert "forecast" not in labels and "recorded path" not in labels  # only what the frame can show


def test_a_blank_first_frame_is_refused_with_the_fix():
    import pytest

    env = _env()
    env.reset(options={"scenario_id": 0})
    env.viewer = rendering.SharedSpaceViewer(env)
    env.viewer.display = lambda: None  # a driver that draws nothing
    with pytest.raises(RuntimeError, match="all black.*SDL_VIDEODRIVER=offscreen"):
        env.render()


def test_dummy_video_driver_frames_are_not_black_and_human_mode_is_refused():
    """With SDL_VIDEODRIVER=dummy highway-env draws nothing; the viewer switches to offscreen (fresh process:
    the driver is read when pygame opens its display)."""
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, os\n"
        "from tests.test_env_render import _env\n"
        "env = _env(); env.reset(options={'scenario_id': 0})\n"
        "frame = env.render(); print('std', float(frame.std()), os.environ['SDL_VIDEODRIVER'])\n"
        "from sharedspace_env.env import SharedSpaceEnv\n"
        "os.environ['SDL_VIDEODRIVER'] = 'dummy'\n"
        "human = SharedSpaceEnv(config=env.config, render_mode='human')\n"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
                         env={**os.environ, "SDL_VIDEODRIVER": "dummy"}, timeout=120)
    out = run.stdout.split()
    assert out[0] == "std" and float(out[1]) > 5 and out[2] == "offscreen", run.stdout + run.stderr
    assert run.returncode != 0
    assert "RuntimeError: render_mode='human' needs a display, but SDL_VIDEODRIVER=dummy shows nothing" in run.stderr


def test_record_video_gets_every_simulation_tick_at_the_simulation_rate(tmp_path):
    import gymnasium as gym
    from gymnasium.wrappers import RecordVideo

    import sharedspace_env  # noqa: F401

    for hz, fps in ((10, None), (20, None), (10, 5)):
        config = {"recording": scene(), "scenario_protocol": "all", "split": "all", "forecaster": "constant_velocity",
                  "screen_width": 160, "screen_height": 120, "simulation_frequency": hz}
        env = gym.make("SharedSpace-v0", render_mode="rgb_array", config=config)
        assert env.metadata["render_fps"] == hz
        video = RecordVideo(env, str(tmp_path / f"{hz}_{fps}"), episode_trigger=lambda _: True, fps=fps)
        assert video.frames_per_sec == (fps or hz)  # the simulation's rate unless the user chose one
        video.reset(seed=0, options={"scenario_id": 0})
        for _ in range(3):
            video.step(np.zeros(2, dtype=np.float32))
        frames = list(video.recorded_frames)
        assert len(frames) == 1 + 3 * (hz // 2)  # the reset frame, then every tick of each 0.5 s decision
        moved = [not np.array_equal(a, b) for a, b in zip(frames, frames[1:], strict=False)]
        assert sum(moved) > len(moved) / 2  # intermediate frames move (by less than a pixel at times)
        assert video.frames_per_sec == (fps or hz)
        video.close()
        assert len(list((tmp_path / f"{hz}_{fps}").glob("*.mp4"))) == 1
