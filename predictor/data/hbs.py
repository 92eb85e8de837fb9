"""Getting the HBS dataset: a local copy if there is one, otherwise a verified download.

The dataset's licence is unconfirmed, so the project never ships a copy. Resolution order
(:func:`hbs_path`):

1. an explicit ``path`` (a file, or a directory holding ``hbs.csv``);
2. the directory named by the environment variable ``SHAREDSPACE_DATA``;
3. the user cache directory (``$XDG_CACHE_HOME/sharedspace`` or ``~/.cache/sharedspace``);
4. a download from :data:`HBS_URL` (progress bar, sha256 verified, written atomically into 3).

Data: Pascucci, Rinke, Schiermeyer, Berkhahn, Friedrich, "A discrete choice model for solving
conflict situations between pedestrians and vehicles in shared space", arXiv:1709.09412 (2017),
in the version redistributed with the Polar Collision Grid paper's public code.
"""

from __future__ import annotations

import hashlib
import os
import sys
import urllib.error
import urllib.request
from functools import lru_cache
from pathlib import Path

from .atomic import atomic_path
from .recording import Recording

HBS_FILENAME = "hbs.csv"
HBS_SHA256 = "eccd747886abe3562d4bf4bdb31a3ef098d01c9bc9bd54d61c2bcb1a2222352c"
HBS_SIZE = 4_180_343
HBS_URL = (
    "https://raw.githubusercontent.com/Golchoubian/PolarCollisionGrid-PedestrianTrajectoryPrediction/"
    "master/Data/HBS/hbs.csv"
)
DATA_ENV_VAR = "SHAREDSPACE_DATA"

HBS_CITATION = (
    "F. Pascucci, N. Rinke, C. Schiermeyer, V. Berkhahn, B. Friedrich, 'A discrete choice model for "
    "solving conflict situations between pedestrians and vehicles in shared space', arXiv:1709.09412, 2017."
)


class DatasetNotFound(FileNotFoundError):
    """HBS could not be found locally nor downloaded; the message says how to supply it."""


class ChecksumMismatch(OSError):
    """A downloaded or supplied file does not have the expected sha256."""


def cache_dir() -> Path:
    """The user cache directory for sharedspace data."""
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "sharedspace"


def sha256_of(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _how_to_supply() -> str:
    return (
        f"To supply HBS by hand, download {HBS_URL}\n"
        f"(sha256 {HBS_SHA256}) and either\n"
        f"  - put it at {cache_dir() / HBS_FILENAME}, or\n"
        f"  - set {DATA_ENV_VAR}=/directory/holding/{HBS_FILENAME}, or\n"
        f"  - pass the path explicitly: load_hbs(path=...) / --data PATH."
    )


def _candidate(path: str | os.PathLike) -> Path:
    p = Path(path).expanduser()
    return p / HBS_FILENAME if p.is_dir() else p


def hbs_path(path: str | os.PathLike | None = None, *, download: bool = True, url: str = HBS_URL) -> Path:
    """Locate ``hbs.csv`` (see the module docstring for the order), downloading it if allowed.

    Raises:
        DatasetNotFound: nothing local and the download is disabled or failed; says how to supply it.
        ChecksumMismatch: the download did not match :data:`HBS_SHA256` (nothing is left behind).
    """
    if path is not None:
        p = _candidate(path)
        if not p.is_file():
            raise DatasetNotFound(f"HBS not found at the given path {p}.\n{_how_to_supply()}")
        return p
    env = os.environ.get(DATA_ENV_VAR)
    if env:
        p = _candidate(env)
        if p.is_file():
            return p
        raise DatasetNotFound(f"{DATA_ENV_VAR}={env} but {p} does not exist.\n{_how_to_supply()}")
    cached = cache_dir() / HBS_FILENAME
    if cached.is_file():
        return cached
    if not download:
        raise DatasetNotFound(f"HBS is not in the cache ({cached}) and downloading is disabled.\n{_how_to_supply()}")
    return download_file(url, cached, HBS_SHA256)


def download_file(
    url: str,
    dest: str | os.PathLike,
    sha256: str,
    *,
    timeout: float = 30.0,
    progress: bool = True,
    how_to_supply: str | None = None,
) -> Path:
    """Download ``url`` to ``dest`` atomically, verifying its sha256.

    The data goes to a temporary file beside ``dest`` and is renamed into place only once the
    checksum matches; on any failure no file is left behind.

    Args:
        how_to_supply: one line saying what to do when the download fails (default: HBS's advice).

    Raises:
        DatasetNotFound: the server could not be reached or answered with an error.
        ChecksumMismatch: the content's sha256 differs from ``sha256``.
    """
    from tqdm.auto import tqdm

    dest = Path(dest)
    h = hashlib.sha256()
    with atomic_path(dest, suffix=".part") as tmp:
        try:
            with urllib.request.urlopen(url, timeout=timeout) as resp, open(tmp, "wb") as out:
                total = int(resp.headers.get("Content-Length") or 0) or None
                with tqdm(total=total, unit="B", unit_scale=True, desc=f"downloading {dest.name}",
                          disable=not progress) as bar:
                    for chunk in iter(lambda: resp.read(1 << 16), b""):
                        out.write(chunk)
                        h.update(chunk)
                        bar.update(len(chunk))
        except (urllib.error.URLError, OSError, ValueError) as exc:
            advice = f"\n{_how_to_supply()}" if how_to_supply is None else f" {how_to_supply}"
            raise DatasetNotFound(f"could not download {url}: {exc}.{advice}".rstrip()) from exc
        digest = h.hexdigest()
        if digest != sha256:
            raise ChecksumMismatch(
                f"the file downloaded from {url} has sha256 {digest}, expected {sha256}; it was discarded."
            )
    return dest


@lru_cache(maxsize=4)
def _load_cached(path: str, mtime: float, verify: bool) -> Recording:
    from .io import load_csv

    if verify:
        digest = sha256_of(path)
        if digest != HBS_SHA256:
            raise ChecksumMismatch(f"{path} has sha256 {digest}, expected {HBS_SHA256} (is it the HBS file?)")
    return load_csv(path, source="HBS")


def load_hbs(path: str | os.PathLike | None = None, *, download: bool = True, verify: bool = True) -> Recording:
    """The HBS recording (one scene, 3,620 frames at 2 Hz; 1,115 pedestrians, 331 cars, 29 cyclists).

    Args:
        path: an explicit file or directory; otherwise see :func:`hbs_path`.
        download: allow downloading when no local copy exists.
        verify: check the sha256 of the file before reading it.

    Results are memoised per file (recordings are immutable by convention).
    """
    p = hbs_path(path, download=download).resolve()
    return _load_cached(str(p), p.stat().st_mtime, verify)
