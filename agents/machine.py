"""The machine a result was produced on: training records and benchmarks name the CPU, because
throughput differs several-fold between machines of one kind and float kernels differ between CPU
families, so bit-identical training holds on one kind of CPU only."""

from __future__ import annotations

import platform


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
