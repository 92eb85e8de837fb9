"""The data layer: recordings of shared-space scenes, loaders, prediction windows and splits.

>>> from predictor.data import load_hbs, build_windows, split_windows
>>> rec = load_hbs()                      # downloads on first use, then cached
>>> windows = build_windows(rec)          # 6 + 6 frames at 2 Hz
>>> splits = split_windows(windows, rec.num_frames)
"""

from .hbs import HBS_CITATION, HBS_SHA256, HBS_URL, ChecksumMismatch, DatasetNotFound, download_file, hbs_path, load_hbs
from .errors import user_errors
from .io import DEFAULT_LABEL_MAP, DataError, load_csv, read_scenes
from .recording import AgentClass, Recording, backward_velocities, is_vehicle
from .windows import Splits, WindowConfig, WindowSet, build_windows, cached_windows, split_windows

__all__ = [
    "AgentClass",
    "is_vehicle",
    "ChecksumMismatch",
    "DEFAULT_LABEL_MAP",
    "DataError",
    "user_errors",
    "DatasetNotFound",
    "HBS_CITATION",
    "HBS_SHA256",
    "HBS_URL",
    "Recording",
    "Splits",
    "WindowConfig",
    "WindowSet",
    "backward_velocities",
    "build_windows",
    "cached_windows",
    "download_file",
    "hbs_path",
    "load_csv",
    "load_hbs",
    "read_scenes",
    "split_windows",
]
