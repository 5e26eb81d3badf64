"""Helpers shared by the benchmark scripts (run them from the repository root)."""

import importlib.util
import math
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


def account(shape, mesh, v: float, H0: float, modes: int) -> dict:
    """Where a relaxed ``mesh``'s energy stands against the surface of revolution ``shape`` at
    (v, H0 R0), R0 = 1 (``helfrich.axisymmetric``).

    A run holds the polyhedron's area and volume, which lie O(h^2) below those of the smooth
    surface through its vertices; so the mesh stands for a smooth surface at a shifted v and
    H0 R0 ("effective"). Measured on ``mesh`` projected onto ``shape`` (its own connectivity):
    the polyhedral area deficit and the v shift; then the surface of revolution S_eff at the
    effective (v, H0 R0), continued from ``shape``; the mesh's mean and largest vertex distance
    from S_eff; and the lumped and regularized energies on the mesh projected onto S_eff (P)
    and on the relaxed mesh itself (R), both at A = 4 pi. The vertices' mean and largest
    distance from ``shape`` itself come with them ("shape_distance_mean", "shape_distance_max"),
    from the same projection."""
    import helfrich
    from helfrich.axisymmetric import axisymmetric_shape

    s = math.sqrt(4 * math.pi / mesh.area)  # the run keeps its start's polyhedral area
    unit = mesh.with_vertices(s * mesh.vertices)
    on = shape.project(unit)
    d_shape = np.linalg.norm(on.vertices - unit.vertices, axis=1)
    short_area = 1 - on.area / (4 * math.pi)  # the polyhedron's deficit on this connectivity
    v_eff = v - (on.reduced_volume - v)
    H0_eff = H0 / s * (1 + short_area / 2)  # H0 R0 of the smooth surface through the mesh's vertices
    eff = axisymmetric_shape(v_eff, shape, H0=H0_eff, modes=modes)
    on_eff = eff.project(unit)
    d = np.linalg.norm(on_eff.vertices - unit.vertices, axis=1)
    row = {"area_short": short_area, "dv": on.reduced_volume - v, "v_eff": v_eff, "H0R0_eff": H0_eff,
           "e_eff": eff.energy, "neck_eff": eff.neck_radius, "distance_mean": float(d.mean()),
           "distance_max": float(d.max()), "shape_distance_mean": float(d_shape.mean()),
           "shape_distance_max": float(d_shape.max())}
    for method in ("lumped", "regularized"):
        row[f"{method}_projected"] = helfrich.energy(on_eff, H0=H0_eff, method=method).e
        row[f"{method}_relaxed"] = helfrich.energy(unit, H0=H0 / s, method=method).e
    return row
