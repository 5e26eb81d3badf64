"""Matplotlib charts (headless Agg backend): relaxation history."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["history_chart", "convergence_study", "convergence_chart", "pareto_chart", "phase_diagram_chart",
           "phase_diagram_points", "relaxation_study", "peer_mean_curvature", "peer_bending_energy", "PEERS", "main"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # no display needed
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    """Lay out, write atomically as PNG and close ``fig``."""
    from .io import atomic_path

    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    _pyplot().close(fig)
    return path


def history_chart(history, path, *, title: str | None = None, e_reference: float | None = None) -> Path:
    """Energy, reduced volume and gradient norm per iteration of a relaxation, as a PNG.

    ``history`` is ``RelaxResult.history`` (or the lines of the CLI's ``.history.jsonl``).
    """
    if not history:
        raise ValueError("history is empty: nothing to plot")
    plt = _pyplot()
    it = [h["iteration"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    ax[0].plot(it, [h["e"] for h in history], lw=1.5)
    if e_reference is not None:
        ax[0].axhline(e_reference, color="k", ls="--", lw=1, label=f"reference {e_reference:g}")
        ax[0].legend()
    ax[0].set(xlabel="iteration", ylabel="e = W / (8 pi kappa_b)", title="bending energy")
    ax[1].plot(it, [h["reduced_volume"] for h in history], lw=1.5, color="tab:green")
    ax[1].set(xlabel="iteration", ylabel="reduced volume v", title="constraint")
    ax[2].semilogy(it, [max(h["gradient_norm"], 1e-300) for h in history], lw=1, color="tab:red")
    ax[2].set(xlabel="iteration", ylabel="dual norm of constrained gradient", title="stationarity")
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def convergence_study(family: str = "ellipsoid", irregular: bool = True, methods=("regularized", "consistent", "lumped", "cotan"),
                      sizes=(2562, 10242, 40962), seed: int = 11) -> list:
    """Energy error against mesh size for each estimator on a surface with an exact value.

    Returns rows {family, irregular, method, n_vertices, h, rel_error, seconds}.
    """
    import math
    import time

    from . import generators as g
    from .energy import bending_energy
    from .reference_data import EXACT_INT_H2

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


PEERS = ("libigl_quadric", "trimesh_ball")
"""Peers drawn by ``helfrich-chart --peers``; :func:`peer_mean_curvature` also knows ``"libigl_cotan"``."""


def peer_mean_curvature(mesh, method: str) -> np.ndarray:
    """Nodal H (n,) from a peer library, converted to our convention H = (k1 + k2)/2 > 0 on an
    outward sphere at this boundary. ``"libigl_cotan"``: cotmatrix + Voronoi massmatrix,
    H = -(M^-1 L X) . n / 2 with area-weighted vertex normals (the discrete Laplace-Beltrami of
    the position is -2 H n); ``"libigl_quadric"``: quadric fitting (``principal_curvature`` over
    2 rings, its smallest and least biased fit; its default 5-ring fit is 5-20 % biased below
    10^4 faces), H = (k1 + k2)/2; ``"trimesh_ball"``: trimesh's
    ``discrete_mean_curvature_measure`` over a ball of radius r = 2h, an integral, divided by
    pi r^2. Needs ``pip install libigl`` / ``rtree``."""
    import math

    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    if method == "libigl_cotan":
        import igl

        from .geometry import vertex_normals

        L = igl.cotmatrix(V, F)
        Mv = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
        return -0.5 * np.einsum("ij,ij->i", (L @ V) / Mv[:, None], vertex_normals(V, F))
    if method == "libigl_quadric":
        import igl

        _, _, k1, k2, *_ = igl.principal_curvature(V, F, radius=2)
        return 0.5 * (k1 + k2)
    if method == "trimesh_ball":
        import trimesh

        r = 2.0 * math.sqrt(mesh.area / mesh.n_faces)
        return trimesh.curvature.discrete_mean_curvature_measure(trimesh.Trimesh(V, F, process=False), V, r) / (math.pi * r * r)
    raise ValueError(f"unknown peer {method!r}; choose one of {', '.join(PEERS + ('libigl_cotan',))}")


def peer_bending_energy(mesh, method: str) -> float:
    """W = 2 sum_i A_i H_i^2 (barycentric A_i) with a peer's pointwise H
    (:func:`peer_mean_curvature`)."""
    from .geometry import vertex_areas

    H = peer_mean_curvature(mesh, method)
    return float(2.0 * np.sum(vertex_areas(mesh.vertices, mesh.faces) * H * H))


def _fit_rate(h, err):
    import numpy as np

    return float(np.polyfit(np.log(h), np.log(np.abs(err)), 1)[0])


def convergence_chart(rows, path, *, title: str | None = None) -> Path:
    """``|relative energy error|`` against h (log-log), one line per method, fitted rates in the legend."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = sorted((r["h"], abs(r["rel_error"])) for r in rows if r["method"] == method)
        h, err = zip(*pts)
        ax.loglog(h, err, "o-", label=f"{method} (rate {_fit_rate(h, err):.2f})")
    ax.set(xlabel="h = sqrt(area / faces)", ylabel="|relative energy error|", title=title or "energy convergence")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


def pareto_chart(rows, path, *, title: str | None = None,
                 xlabel: str = "wall time of curvature + energy (s)") -> Path:
    """Accuracy against wall time: one marker per (method, size), lines per method."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = sorted((r["seconds"], abs(r["rel_error"]), r["n_vertices"]) for r in rows if r["method"] == method)
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=method)
        for t, e, n in pts:
            ax.annotate(f"{n}", (t, e), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set(xlabel=xlabel, ylabel="|relative energy error|",
           title=title or "accuracy against time (labels: vertices)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


def phase_diagram_chart(points, path, *, title: str | None = None) -> Path:
    """e against reduced volume: computed points ``[(v, e, branch), ...]`` over Seifert's
    prolate and oblate branches (c0 = 0) and the stomatocyte level."""
    from .reference_data import SEIFERT_OBLATE, SEIFERT_PROLATE, STOMATOCYTE_E

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for ref, name, style in ((SEIFERT_PROLATE, "Seifert prolate", "-"), (SEIFERT_OBLATE, "Seifert oblate", "--")):
        v = sorted(ref)
        ax.plot(v, [ref[x] for x in v], style, color="0.4", lw=1.2, label=name)
    ax.plot([0.5, 0.59], [STOMATOCYTE_E] * 2, ":", color="0.4", lw=1.2, label="stomatocyte (~1.98)")
    markers = {"prolate": "o", "oblate": "s", "discocyte": "s", "stomatocyte": "^"}
    for branch in dict.fromkeys(p[2] for p in points):
        pv = [(p[0], p[1]) for p in points if p[2] == branch]
        ax.plot(*zip(*pv), markers.get(branch, "D"), ms=7, label=f"helfrich {branch}")
    ax.set(xlabel="reduced volume v", ylabel="e = W / (8 pi kappa_b)", title=title or "phase diagram, c0 = 0")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


def relaxation_study(resolutions=(2, 3, 4), optimizers=("lbfgs", "gradient"), reduced_volume: float = 0.8,
                     reference_resolution: int = 5, max_iter: int = 1500) -> list:
    """Relaxation accuracy against cost for prolate v = 0.8 from the (1, 1, 2) ellipsoid:
    every optimizer at every icosphere level, plus coarse-to-fine from level 1; errors are
    relative to a converged run at ``reference_resolution``. Rows as for :func:`pareto_chart`."""
    from .generators import ellipsoid
    from .optimize import relax, relax_coarse_to_fine

    e_ref = relax(ellipsoid(1, 1, 2.0, resolution=reference_resolution), reduced_volume=reduced_volume, gtol=1e-5).e
    rows = []
    for opt in optimizers:
        for s in resolutions:
            r = relax(ellipsoid(1, 1, 2.0, resolution=s), reduced_volume=reduced_volume, optimizer=opt, max_iter=max_iter)
            rows.append({"method": opt, "n_vertices": r.mesh.n_vertices, "seconds": r.wall_time_s,
                         "rel_error": r.e / e_ref - 1, "status": r.status})
    for s in resolutions:
        r = relax_coarse_to_fine(ellipsoid(1, 1, 2.0, resolution=1), levels=s - 1, reduced_volume=reduced_volume, log=None)
        rows.append({"method": "lbfgs coarse-to-fine", "n_vertices": r.mesh.n_vertices,
                     "seconds": sum(x["seconds"] for x in r.levels), "rel_error": r.e / e_ref - 1, "status": r.status})
    return rows


def phase_diagram_points(volumes=(0.9, 0.8, 0.7, 0.6), resolution: int = 3) -> list:
    """Relax prolates and discocytes (oblate starts) at the given reduced volumes: [(v, e, branch)]."""
    from .generators import branch_start
    from .optimize import relax

    return [(v, relax(branch_start(b, v, resolution), reduced_volume=v).e, b) for v in volumes for b in ("prolate", "oblate")]


def main(argv=None) -> int:
    """``helfrich-chart``: the charts from the command line."""
    import argparse
    import json
    import sys

    p = argparse.ArgumentParser(prog="helfrich-chart", description="helfrich charts (PNG, headless)")
    sub = p.add_subparsers(dest="chart", required=True)
    c = sub.add_parser("convergence", help="energy error against h per estimator, fitted rates")
    c.add_argument("--family", default="ellipsoid", choices=("sphere", "ellipsoid", "torus"))
    c.add_argument("--structured", action="store_true", help="structured instead of irregular meshes")
    c.add_argument("--max-vertices", type=int, default=41_000)
    c.add_argument("-o", "--output", default="convergence.png")
    c.add_argument("--peers", action="store_true", help="add libigl's quadric fitting and trimesh's ball measure")
    pa = sub.add_parser("pareto", help="accuracy against time per estimator")
    for a in (pa,):
        a.add_argument("--family", default="ellipsoid", choices=("sphere", "ellipsoid", "torus"))
        a.add_argument("--structured", action="store_true")
        a.add_argument("--max-vertices", type=int, default=41_000)
        a.add_argument("-o", "--output", default="pareto.png")
        a.add_argument("--peers", action="store_true", help="add libigl's quadric fitting and trimesh's ball measure")
    rp = sub.add_parser("relax-pareto", help="relaxation accuracy against time per optimizer and resolution")
    rp.add_argument("--max-resolution", type=int, default=4, help="finest icosphere level (default 4: 2562 vertices)")
    rp.add_argument("-o", "--output", default="relax-pareto.png")
    ph = sub.add_parser("phase", help="e against v for relaxed prolates and discocytes over Seifert's branches")
    ph.add_argument("--volumes", default="0.9,0.8,0.7,0.6", help="comma-separated reduced volumes")
    ph.add_argument("--resolution", type=int, default=3, help="icosphere level of the starts (default 3: 642 vertices)")
    ph.add_argument("-o", "--output", default="phase.png")
    h = sub.add_parser("history", help="energy / constraint / gradient history of a helfrich-relax run")
    h.add_argument("history_file", help="the .history.jsonl written by helfrich-relax")
    h.add_argument("-o", "--output", default="history.png")
    args = p.parse_args(argv)
    try:
        if args.chart in ("convergence", "pareto"):
            sizes = [n for n in (642, 2562, 10242, 40962, 163842) if n <= args.max_vertices]
            if len(sizes) > 3:
                sizes = sizes[1:]  # 642 vertices is pre-asymptotic for some estimators
            if len(sizes) < 2:
                raise ValueError("--max-vertices must allow at least two sizes (>= 2562)")
            methods = ("regularized", "consistent", "lumped", "cotan") + (PEERS if args.peers else ())
            rows = convergence_study(args.family, not args.structured, methods=methods, sizes=sizes)
            kind = "structured" if args.structured else "irregular"
            if args.chart == "convergence":
                convergence_chart(rows, args.output, title=f"{kind} {args.family}")
            else:
                pareto_chart(rows, args.output, title=f"{kind} {args.family}: accuracy against time")
        elif args.chart == "relax-pareto":
            levels = tuple(range(2, args.max_resolution + 1))
            rows = relaxation_study(levels, reference_resolution=args.max_resolution + 1)
            pareto_chart(rows, args.output, title="prolate v = 0.8: relaxation accuracy against time",
                         xlabel="wall time of the relaxation (s)")
        elif args.chart == "phase":
            vols = [float(x) for x in args.volumes.split(",")]
            phase_diagram_chart(phase_diagram_points(vols, args.resolution), args.output)
        else:
            with open(args.history_file) as fh:
                hist = [json.loads(line) for line in fh if line.strip()]
            history_chart(hist, args.output, title=args.history_file)
    except (ValueError, OSError) as exc:
        print(f"helfrich-chart: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}")
    return 0
