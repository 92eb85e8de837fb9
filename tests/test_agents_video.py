"""agents.video: the writer checked before the episode, blank frames refused, the status line, frames counted."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from agents.errors import UserError
from agents.video import annotate, check_frames, count_frames, require_writer, write_video


def test_frames_of_one_colour_are_refused_naming_the_offscreen_driver(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    black = [np.zeros((8, 8, 3), np.uint8)] * 3
    with pytest.raises(
        UserError, match=r"one colour \(SDL_VIDEODRIVER=dummy\).*run headless with SDL_VIDEODRIVER=offscreen"
    ):
        check_frames(black)
    with pytest.raises(UserError, match="no frames"):
        check_frames([])
    drawn = black[:2] + [np.pad(np.full((4, 4, 3), 200, np.uint8), ((2, 2), (2, 2), (0, 0)))]
    check_frames(drawn)  # one frame with a drawing in it is enough


def test_the_mp4_writer_is_checked_before_any_episode(monkeypatch, tmp_path):
    require_writer(tmp_path / "x.gif")
    with pytest.raises(UserError, match=r"--out .*x.webm: expected a .gif or .mp4 file"):
        require_writer(tmp_path / "x.webm")
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a)
    )
    with pytest.raises(
        UserError, match=r'writing MP4 needs imageio-ffmpeg, the video extra: pip install "sharedspace\[video\]"'
    ):
        require_writer(tmp_path / "x.mp4")


def test_annotate_draws_the_line_on_a_dark_band_at_the_bottom():
    frame = np.full((120, 160, 3), 100, np.uint8)
    out = annotate(frame, "ppo: success, 11.5 s")
    assert out.shape == frame.shape and (out[:100] == 100).all()  # the picture above the band is untouched
    band = out[-10:]
    assert (band == 20).any() and (band > 200).any()  # dark band, white text


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_write_video_reports_the_frames_in_the_file(tmp_path, suffix):
    frames = [np.full((32, 48, 3), 10 * i, np.uint8) for i in range(12)]
    path = tmp_path / f"v{suffix}"
    written = write_video(frames, path, fps=10, hold_last=0.5)
    assert written == count_frames(path) == (12 if suffix == ".gif" else 17)  # an MP4 repeats the held frame
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary file left
