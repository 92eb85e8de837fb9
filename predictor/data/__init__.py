"""The data layer: recordings of shared-space scenes, datasets, loaders, prediction windows and splits.

>>> from predictor.data import load_dataset, build_windows, split_windows
>>> ds = load_dataset("hbs")              # or "dut", a registered name, a CSV path; downloads on first use
>>> windows = build_windows(ds)           # 6 + 6 frames at 2 Hz, over every scene
>>> splits = split_windows(windows, ds)   # by time (HBS) or by scene (DUT), as the dataset says
"""

from .datasets import (
    DATASETS,
    Dataset,
    add_data_arguments,
    as_dataset,
    dataset_from_args,
    default_scene_splits,
    load_dataset,
    register_dataset,
)
from .errors import user_errors
from .exceptions import DataError, RateMismatch
from .hbs import HBS_CITATION, HBS_SHA256, HBS_URL, ChecksumMismatch, DatasetNotFound, download_file, hbs_path, load_hbs
from .io import DEFAULT_LABEL_MAP, load_csv, read_scenes
from .rate import RATE_TOLERANCE, check_rate, fit_uniform_grid, resample, same_rate
from .recording import AgentClass, Recording, backward_velocities, is_vehicle, velocity_known
from .windows import (
    ShortSceneWarning,
    Splits,
    WindowConfig,
    WindowSet,
    build_windows,
    cached_windows,
    split_windows,
    time_split_min_frames,
)

__all__ = [
    "AgentClass",
    "ChecksumMismatch",
    "DATASETS",
    "DEFAULT_LABEL_MAP",
    "DataError",
    "Dataset",
    "DatasetNotFound",
    "HBS_CITATION",
    "HBS_SHA256",
    "HBS_URL",
    "RATE_TOLERANCE",
    "RateMismatch",
    "Recording",
    "ShortSceneWarning",
    "Splits",
    "WindowConfig",
    "WindowSet",
    "add_data_arguments",
    "as_dataset",
    "backward_velocities",
    "build_windows",
    "cached_windows",
    "check_rate",
    "dataset_from_args",
    "default_scene_splits",
    "download_file",
    "fit_uniform_grid",
    "hbs_path",
    "is_vehicle",
    "load_csv",
    "load_dataset",
    "load_hbs",
    "read_scenes",
    "register_dataset",
    "resample",
    "same_rate",
    "split_windows",
    "time_split_min_frames",
    "user_errors",
    "velocity_known",
]
