"""Helpers shared by the benchmark scripts (run them from the repository root)."""

import importlib.util
import os
import platform
import statistics
import time
import tracemalloc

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


def peak_mib(fn):
    """Peak Python heap (tracemalloc, MiB) of one call of ``fn()``."""
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def have_igl() -> bool:
    return importlib.util.find_spec("igl") is not None


def igl_cotan_job(V, F):
    """libigl's part of the curvature job on arrays V (n, 3), F (m, 3): cotangent Laplacian,
    Voronoi mass, H = |M^-1 L V| / 2 and its energy 2 int H^2 (it validates nothing)."""
    import igl

    def run():
        L = igl.cotmatrix(V, F)
        M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
        HN = -(L @ V) / M.diagonal()[:, None]  # libigl: |M^-1 L V| = 2 |H|
        H = 0.5 * np.linalg.norm(HN, axis=1)
        return 2 * H @ (M.diagonal() * H)
    return run
