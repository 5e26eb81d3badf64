"""Studies behind the charts and benchmarks: energy convergence per estimator, relaxation
accuracy against cost, and the phase-diagram points. They return rows; :mod:`helfrich.charts`
plots them.
"""

from __future__ import annotations

import math
import time

from . import generators as g
from .energy import bending_energy
from .generators import branch_start, ellipsoid
from .optimize import relax, relax_coarse_to_fine
from .peers import PEERS, peer_bending_energy
from .reference_data import EXACT_INT_H2

__all__ = ["convergence_study", "relaxation_study", "phase_diagram_points"]


def convergence_study(family: str = "ellipsoid", irregular: bool = True, methods=("regularized", "consistent", "lumped", "cotan"),
                      sizes=(2562, 10242, 40962), seed: int = 11) -> list:
    """Energy error against mesh size for each estimator on a surface with an exact value.

    Returns rows {family, irregular, method, n_vertices, h, rel_error, seconds}.
    """
    if family not in EXACT_INT_H2:
        raise ValueError(f"family must be one of {', '.join(EXACT_INT_H2)}, got {family!r}")
    rows = []
    for nv in sizes:
        mesh = g.reference_surface(family, nv, irregular, seed)
        h = math.sqrt(mesh.area / mesh.n_faces)
        for method in methods:
            t = time.perf_counter()
            W = peer_bending_energy(mesh, method) if method in PEERS else bending_energy(mesh, method=method)
            rows.append({"family": family, "irregular": irregular, "method": method, "n_vertices": mesh.n_vertices,
                         "h": h, "rel_error": W / (2 * EXACT_INT_H2[family]) - 1, "seconds": time.perf_counter() - t})
    return rows


def relaxation_study(resolutions=(2, 3, 4), optimizers=("lbfgs", "gradient"), reduced_volume: float = 0.8,
                     reference_resolution: int = 5, max_iter: int = 1500) -> list:
    """Relaxation accuracy against cost for prolate v = 0.8 from the (1, 1, 2) ellipsoid:
    every optimizer at every icosphere level, plus coarse-to-fine from level 1; errors are
    relative to a converged run at ``reference_resolution``. Rows as for :func:`pareto_chart`."""
    e_ref = relax(ellipsoid(1, 1, 2.0, resolution=reference_resolution), reduced_volume=reduced_volume, gtol=1e-5).e
    rows = []
    for opt in optimizers:
        for s in resolutions:
            r = relax(ellipsoid(1, 1, 2.0, resolution=s), reduced_volume=reduced_volume, optimizer=opt, max_iter=max_iter)
            rows.append({"method": opt, "n_vertices": r.mesh.n_vertices, "seconds": r.wall_time_s,
                         "rel_error": r.e / e_ref - 1, "status": r.status})
    for s in resolutions:
        r = relax_coarse_to_fine(ellipsoid(1, 1, 2.0, resolution=1), levels=s - 1, reduced_volume=reduced_volume)
        rows.append({"method": "lbfgs coarse-to-fine", "n_vertices": r.mesh.n_vertices,
                     "seconds": sum(x["seconds"] for x in r.levels), "rel_error": r.e / e_ref - 1, "status": r.status})
    return rows


def phase_diagram_points(volumes=(0.9, 0.8, 0.7, 0.6), resolution: int = 3) -> list:
    """Relax prolates and discocytes (oblate starts) at the given reduced volumes:
    [(v, e, branch, unstable)]. Seifert's branches are stationary shapes, stable or not, so the
    runs do not escape saddles; ``unstable`` says whether the second variation has a negative
    eigenvalue there (the oblate branch at v = 0.8 does: one axisymmetric mode)."""
    points = []
    for v in volumes:
        for b in ("prolate", "oblate"):
            r = relax(branch_start(b, v, resolution), reduced_volume=v, escape_saddles=False)
            points.append((v, r.e, b, r.status == "saddle"))
    return points
