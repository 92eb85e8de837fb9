"""The machine a result is produced on: the torch device it runs on, and the CPU and the versions of
the numerical packages that training records and benchmarks name, because throughput differs
several-fold between machines of one kind, and a seeded training run that is bit-identical on one
machine can come out a different policy on another (another CPU family's float kernels, or other
package versions)."""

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


def resolve_device(device: str) -> str:
    """The torch device for ``--device``: ``cpu`` (the default: one torch thread, what the tests and CI
    assume), ``cuda`` / ``cuda:N`` (a :class:`agents.errors.UserError` when torch sees no GPU), ``mps``, or
    ``auto`` (``cuda`` when torch sees a GPU, else ``cpu``)."""
    import re

    import torch

    from agents.errors import UserError

    if re.fullmatch(r"cpu|auto|cuda(:\d+)?|mps", str(device)) is None:
        raise UserError(f"--device {device!r}: expected cpu, cuda, cuda:N, mps or auto")
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise UserError(
            f"--device {device}: CUDA is not available here (torch {torch.__version__}); use --device cpu or auto"
        )
    if device == "mps" and not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        raise UserError("--device mps: not available here; use --device cpu or auto")
    return device
