"""Sample statistics of the benchmarks: one percentile definition for every report.

:func:`percentile` is linear interpolation between the closest ranks (NumPy's default
``method="linear"``, Hyndman & Fan 1996 type 7): for the sorted samples x_0 <= ... <= x_{n-1}
and rank h = (n - 1) p / 100, ``x_⌊h⌋ + (h - ⌊h⌋) (x_⌈h⌉ - x_⌊h⌋)``. So p = 0 is the minimum,
p = 50 the median (the mean of the two middle samples for even n) and p = 100 the maximum; a
p99 of fewer than 100 samples interpolates between the two largest.

Every benchmark under benchmarks/ reports its percentiles through this module (imported with
the benchmarks directory on ``sys.path``: ``from bench_stats import percentile``).
"""

from __future__ import annotations

import math
import platform
from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["median", "percentile"]


def percentile(values: Iterable[float] | np.ndarray, p: float) -> float:
    """The ``p``-th percentile (0 <= p <= 100) of ``values`` (module docstring: linear
    interpolation between the closest ranks). Raises ValueError without samples."""
    a = np.asarray(values if isinstance(values, np.ndarray) else list(values), dtype=float)
    if a.size == 0:
        raise ValueError("percentile of no samples")
    if not (math.isfinite(p) and 0.0 <= p <= 100.0):
        raise ValueError(f"percentile must be in [0, 100], got {p!r}")
    return float(np.percentile(a, p, method="linear"))


def median(values: Iterable[float] | np.ndarray) -> float:
    """The 50th percentile."""
    return percentile(values, 50.0)


def cpu_model() -> str:
    """The CPU model the benchmarks ran on (``/proc/cpuinfo``), recorded with every report."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
