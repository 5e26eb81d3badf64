"""Curvature accuracy against time: every helfrich estimator and the peers that install here,
on structured and irregular spheres, ellipsoids and tori from ~1k to >1M faces.

    python benchmarks/accuracy_vs_time.py [--max-faces 1400000] [--repeat 3] [--out benchmarks/results]

For each mesh and method: relative L2 error of the nodal H (area-weighted), max error of H
(relative to max |H_exact|), relative error of the bending energy (exact values of
docs/references.md) and the median wall time of ``--repeat`` runs of "mean curvature +
bending energy" (peers: their curvature + the same energy sum): the minimum over ``--blocks``
blocks of the median of ``--repeat`` runs, so that one slow block (a busy machine) cannot put a
spike into the chart. Everything timed in one run,
BLAS on one thread. Writes accuracy_vs_time.{json,md} and one Pareto chart per surface family,
accuracy_vs_time_{sphere,ellipsoid,torus}.png (energy error and L2(H) error against time,
structured and irregular).

``fit`` and ``fit_deg3`` are helfrich.fit_curvature (local polynomial fits of degree 4 and 3 over
2 rings: pointwise recovery for analysis, with the same energy sum as the peers).
Peers ``libigl_cotan``, ``libigl_quadric`` (2-ring fit) and ``trimesh_ball`` (ball of radius
max(2h, sqrt(h R0)/2), which converges; a fixed 2h does not), converted to H = (k1 + k2)/2 with outward normals by helfrich.peers.peer_mean_curvature;
their energies use W = 2 sum_i A_i H_i^2 with barycentric vertex areas A_i. trimesh queries an
r-tree per vertex and is timed once (not ``--repeat`` times) above ``--trimesh-repeat-faces``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from helfrich.peers import peer_mean_curvature
from helfrich.geometry import vertex_areas
from helfrich.reference_data import EXACT_INT_H2, exact_mean_curvature
from common import machine

OURS = ("regularized", "consistent", "lumped", "cotan")
FITS = {"fit": 4, "fit_deg3": 3}  # helfrich.fit_curvature: pointwise recovery, no energy gradient
PEERS = ("libigl_cotan", "libigl_quadric", "trimesh_ball")
TARGET_VERTICES = (642, 2562, 10242, 40962, 163842, 655362)


def helfrich_job(mesh, method):
    def run():
        st = helfrich.curvature_state(mesh, method, cache=False)  # a timing: solve afresh every repeat
        W = helfrich.energy(mesh, state=st).bending
        return st.kappa, W
    return run


def nodal_energy(mesh, H):
    """(H, W = 2 sum_i A_i H_i^2) with barycentric vertex areas: the energy of a pointwise H."""
    return H, float(2.0 * np.sum(vertex_areas(mesh.vertices, mesh.faces) * H * H))


def fit_job(mesh, degree):
    return lambda: nodal_energy(mesh, helfrich.fit_curvature(mesh, degree).mean)


def peer_job(mesh, name):
    return lambda: nodal_energy(mesh, peer_mean_curvature(mesh, name))


def available_peers():
    out = []
    for name, module in (("libigl_cotan", "igl"), ("libigl_quadric", "igl"), ("trimesh_ball", "rtree")):
        try:
            __import__(module)
            out.append(name)
        except ImportError:
            print(f"skipping {name}: {module} is not installed (pip install '.[bench]')")
    return out


def measure(job, repeat, blocks=1):
    """(result, minimum over blocks of the block medians, all times)."""
    times, medians, out = [], [], None
    for _ in range(blocks):
        block = []
        for _ in range(repeat):
            t = time.perf_counter()
            out = job()
            block.append(time.perf_counter() - t)
        medians.append(statistics.median(block))
        times += block
    return out, min(medians), times


def errors(mesh, family, H, W):
    He = exact_mean_curvature(family, mesh.vertices)
    A = vertex_areas(mesh.vertices, mesh.faces)
    return {"l2_H": math.sqrt(np.sum(A * (H - He) ** 2) / np.sum(A * He**2)),
            "max_H": float(np.abs(H - He).max() / np.abs(He).max()),
            "energy": W / (2 * EXACT_INT_H2[family]) - 1}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-faces", type=int, default=1_400_000)
    ap.add_argument("--repeat", type=int, default=3, help="runs per block (median)")
    ap.add_argument("--blocks", type=int, default=3, help="blocks (minimum of their medians)")
    ap.add_argument("--trimesh-repeat-faces", type=int, default=100_000,
                    help="above this many faces trimesh_ball is timed once")
    ap.add_argument("--families", default="sphere,ellipsoid,torus")
    ap.add_argument("--kinds", default="structured,irregular")
    ap.add_argument("--methods", default=None, help="comma-separated subset of the methods (default: all)")
    ap.add_argument("--min-faces", type=int, default=0)
    ap.add_argument("--name", default="accuracy_vs_time",
                    help="stem of the output files (a subset run should not overwrite the full one)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    peers = available_peers()
    methods = OURS + tuple(FITS) + tuple(peers)
    if args.methods:
        wanted = args.methods.split(",")
        unknown = set(wanted) - set(methods)
        if unknown:
            ap.error(f"unknown or unavailable method(s) {', '.join(sorted(unknown))}; choose from {', '.join(methods)}")
        methods = tuple(m for m in methods if m in wanted)
    kinds = args.kinds.split(",")
    rows = []
    with threadpool_limits(1):
        for family in args.families.split(","):
            for irregular in (False, True):
                if ("irregular" if irregular else "structured") not in kinds:
                    continue
                for nv in TARGET_VERTICES:
                    if not args.min_faces <= 2 * nv <= args.max_faces:
                        continue
                    mesh = helfrich.generators.reference_surface(family, nv, irregular=irregular, seed=11)
                    mesh.topology.pattern  # built once per mesh, as in a relaxation; not timed
                    for method in methods:
                        job = (helfrich_job(mesh, method) if method in OURS else fit_job(mesh, FITS[method])
                               if method in FITS else peer_job(mesh, method))
                        once = method == "trimesh_ball" and mesh.n_faces > args.trimesh_repeat_faces
                        rep, blocks = (1, 1) if once else (args.repeat, args.blocks)
                        (H, W), t, times = measure(job, rep, blocks)
                        row = {"family": family, "kind": "irregular" if irregular else "structured", "method": method,
                               "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces, "seconds": t, "times": times,
                               "repeats": rep, "blocks": blocks, **errors(mesh, family, H, W)}
                        rows.append(row)
                        print(f"{family:9s} {row['kind']:10s} {mesh.n_faces:8d} {method:15s} {t:8.3f} s  "
                              f"E {row['energy']:+.2e}  L2(H) {row['l2_H']:.2e}  max(H) {row['max_H']:.2e}", flush=True)
    meta = machine(repeat=args.repeat, blocks=args.blocks, peers=peers, methods=list(methods),
                   command="python benchmarks/accuracy_vs_time.py " + " ".join(argv if argv is not None else sys.argv[1:]))
    (out / f"{args.name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    table = markdown(rows)
    (out / f"{args.name}.md").write_text(table)
    print("\n" + table)
    for family in dict.fromkeys(r["family"] for r in rows):
        chart([r for r in rows if r["family"] == family], family, out / f"{args.name}_{family}.png")


def markdown(rows):
    lines = ["| surface | faces | method | s (median) | energy error | L2(H) error | max H error |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['kind']} {r['family']} | {r['n_faces']} | {r['method']} | {r['seconds']:.4f} | "
                     f"{r['energy']:+.1e} | {r['l2_H']:.1e} | {r['max_H']:.1e} |")
    return "\n".join(lines) + "\n"


STYLE = {"regularized": ("C0", "o", 2.6), "consistent": ("C1", "s", 1.2), "lumped": ("C2", "^", 1.2),
         "cotan": ("C3", "v", 1.2), "libigl_cotan": ("C4", "D", 1.2), "libigl_quadric": ("C5", "P", 1.2),
         "trimesh_ball": ("C6", "X", 1.2), "fit": ("C8", "*", 2.0), "fit_deg3": ("C9", "h", 1.2)}


def chart(rows, family, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 9), sharex=True)
    for i, kind in enumerate(("structured", "irregular")):
        for j, (key, label) in enumerate((("energy", "|relative energy error|"), ("l2_H", "relative L2 error of H"))):
            ax = axes[j, i]
            for method in STYLE:
                pts = sorted((r["seconds"], abs(r[key])) for r in rows if r["kind"] == kind and r["method"] == method)
                if pts:
                    color, marker, lw = STYLE[method]
                    ax.loglog(*zip(*pts), marker=marker, color=color, lw=lw, ms=5,
                              label=("helfrich " if method in OURS or method in FITS else "") + method
                              + {"regularized": " (default)", "fit": " (pointwise, degree 4)",
                                 "fit_deg3": " (pointwise)"}.get(method, ""))
            ax.set_title(f"{kind} {family}: {label}")
            ax.grid(True, which="both", alpha=0.3)
            ax.set_ylabel(label)
            if j == 1:
                ax.set_xlabel("wall time of curvature + energy (s, min of block medians)")
    # one legend for the figure, below the panels: inside a panel it hid the libigl quadric line
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=9, frameon=False)
    sizes = sorted({r["n_faces"] for r in rows})
    fig.suptitle(f"{family}: accuracy against time, {sizes[0]}-{sizes[-1]} faces (one marker per size); "
                 "lower left is better")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
