"""The machine a result was produced on: training records and benchmarks name the CPU and the
versions of the numerical packages, because throughput differs several-fold between machines of
one kind, and a seeded training run that is bit-identical on one machine can come out a different
policy on another (another CPU family's float kernels, or other package versions)."""

from __future__ import annotations

import platform
from importlib import metadata

#: the packages whose versions can change a training run's numbers
PACKAGES = ("torch", "numpy", "stable-baselines3", "gymnasium", "highway-env")


def cpu_model() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str | None]:
    """``{distribution name: installed version}``; ``None`` for one that is not installed."""
    versions: dict[str, str | None] = {}
    for name in packages:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions
