"""Helpers shared by the benchmark scripts (run them from the repository root)."""

import os
import platform
import statistics
import time

import numpy as np


def median_time(fn, repeat):
    """Median wall time of ``repeat`` calls of ``fn()``."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def machine(**extra):
    """What the figures were measured on."""
    return {"machine": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "numpy": np.__version__, "blas_threads": 1, **extra}


def time_to_band(history, e_ref, band):
    """First (iteration, seconds) after which every at-target record of a relaxation history
    stays within ``band`` (relative) of ``e_ref``; None if that never happens."""
    hit = None
    for h in history:
        inside = h["at_target"] and abs(h["e"] / e_ref - 1) <= band
        if inside and hit is None:
            hit = (h["iteration"], h["time_s"])
        elif not inside:
            hit = None
    return hit
