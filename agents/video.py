"""Videos of evaluated episodes: the writer checked before an episode runs, blank frames refused, a
status line drawn on every frame, and the count of frames actually written.

- GIF needs only imageio (a dependency); MP4 needs imageio-ffmpeg, the ``video`` extra
  (``pip install "sharedspace[video]"``). :func:`require_writer` says so before any episode runs.
- highway-env draws with pygame; with ``SDL_VIDEODRIVER=dummy`` every frame is black. Headless
  rendering needs ``SDL_VIDEODRIVER=offscreen``. :func:`check_frames` refuses frames of one colour.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Sequence

import numpy as np

from agents.errors import UserError

VIDEO_SUFFIXES = (".gif", ".mp4")
#: the pip extra that brings the MP4 writer
VIDEO_EXTRA = 'pip install "sharedspace[video]"'


def require_writer(path: str | Path, option: str = "--out") -> None:
    """A :class:`UserError` before any work when ``path``'s format cannot be written here."""
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise UserError(f"{option} {path}: expected a .gif or .mp4 file")
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise UserError(f"{option} {path}: writing MP4 needs imageio-ffmpeg, the video extra: {VIDEO_EXTRA} "
                        "(or write a .gif, which needs nothing more)")


def check_frames(frames: Sequence[np.ndarray]) -> None:
    """A :class:`UserError` when there are no frames or every frame is one colour (what pygame renders with
    ``SDL_VIDEODRIVER=dummy``), naming the fix."""
    import os

    if not frames:
        raise UserError("the env rendered no frames")
    if all((np.asarray(f) == np.asarray(f)[0, 0]).all() for f in frames):
        driver = os.environ.get("SDL_VIDEODRIVER", "unset")
        raise UserError(f"every rendered frame is one colour (SDL_VIDEODRIVER={driver}); pygame draws nothing with "
                        "the dummy driver: run headless with SDL_VIDEODRIVER=offscreen")


def annotate(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with ``text`` on a dark band along its bottom edge."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    height = max(14, image.height // 24)
    try:
        font = ImageFont.load_default(size=height - 4)
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        font = ImageFont.load_default()
    draw = ImageDraw.Draw(image)
    draw.rectangle([0, image.height - height, image.width, image.height], fill=(20, 20, 20))
    draw.text((4, image.height - height + 1), text, fill=(255, 255, 255), font=font)
    return np.asarray(image)


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float, hold_last: float = 0.0) -> int:
    """Write ``frames`` to ``path`` (.gif or .mp4) atomically, the last frame shown ``hold_last`` seconds
    longer; returns the number of frames the file holds, read back from it."""
    import imageio.v2 as imageio

    from predictor.data.atomic import atomic_path

    require_writer(path)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = [np.asarray(f) for f in frames]
    with atomic_path(path, suffix=path.suffix) as tmp:
        if path.suffix.lower() == ".gif":
            durations = [1000.0 / fps] * len(frames)
            durations[-1] += 1000.0 * hold_last
            imageio.mimsave(tmp, frames, duration=durations, loop=0)
        else:
            extra = [frames[-1]] * int(round(hold_last * fps))
            imageio.mimsave(tmp, frames + extra, fps=fps, macro_block_size=1)
    return count_frames(path)


def count_frames(path: str | Path) -> int:
    """The number of frames in the video file ``path``."""
    import imageio.v3 as iio

    return sum(1 for _ in iio.imiter(path))
