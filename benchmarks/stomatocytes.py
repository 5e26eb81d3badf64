"""Stomatocytes at c0 = 0 on adaptive meshes, refined: convergence and a Richardson reference.

    python benchmarks/stomatocytes.py [--volumes 0.6,0.55,0.5] [--angles 0.2,0.14,0.1] [--out benchmarks/results]
    python benchmarks/stomatocytes.py --volumes 0.5 --uniform-edges 0.08,0.057,0.04   # and uniform meshes

For each reduced volume v, relaxes ``generators.stomatocyte(v)`` with ``adaptive=True`` at each
``edge_angle`` (the size field's angle per edge; halving it about quadruples the vertex count),
Newton-Krylov, exact constraints, no stability check, one BLAS thread, at most 400 iterations.
Records status, iterations, time, vertices, e and the neck (radius in units of R0 =
sqrt(A / 4 pi), triangles the neck plane cuts), and compares each relaxed mesh with the
stomatocyte of revolution at that v (helfrich.axisymmetric, 128 modes, no shared code): its
energy, and the mean and largest distance of the mesh's vertices from it (the mesh scaled to
A = 4 pi and placed by AxisymmetricShape.project). The reference e* per v is Richardson's extrapolation from the three finest levels
(order fitted from them, assuming e(a) = e* + C a^p in the edge angle a); the table gives each
level's deviation from it, and that of the uniform meshes (the start's edge length kept, no
remeshing), so that the vertex counts for one error can be compared. Writes
stomatocytes_<volumes>.json (rows appended as they finish).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from helfrich.axisymmetric import axisymmetric_shape
from helfrich.branches import cup_neck
from helfrich.generators import stomatocyte
from common import machine


def revolution(v: float):
    """The stomatocyte of revolution at v (R0 = 1), converged in its modes."""
    return axisymmetric_shape(v, axisymmetric_shape(v, "stomatocyte", modes=96), modes=128)


def run(v: float, angle: float | None, edge: float | None = None, out: Path | None = None, shape=None) -> dict:
    """One relaxation: adaptive at ``angle``, or on the uniform start of edge length ``edge``;
    the relaxed mesh is written to ``out`` (a folder) when given, and compared with ``shape``
    (the surface of revolution) when given."""
    start = stomatocyte(v) if edge is None else stomatocyte(v, edge=edge)
    t = time.perf_counter()
    r = helfrich.relax(start, reduced_volume=v, adaptive=edge is None, edge_angle=angle or 0.1, optimizer="newton",
                       stability=False, max_iter=400)
    seconds = time.perf_counter() - t
    if out is not None:
        helfrich.write(out / (f"stomatocyte_v{v:g}_" + (f"uniform{edge:g}" if edge else f"angle{angle:g}") + ".vtu"), r.mesh)
    unit = r.mesh.with_vertices(math.sqrt(4 * math.pi / r.mesh.area) * r.mesh.vertices)  # R0 = 1, as the shape
    neck = cup_neck(unit)
    row = {"v": v, "mesh": "uniform" if edge else "adaptive", "edge_angle": angle, "edge": edge, "status": r.status,
           "iterations": r.iterations, "seconds": seconds, "vertices": r.mesh.n_vertices, "e": r.e, "branch": r.branch,
           "gradient_norm": r.gradient_norm, "min_angle_deg": r.quality["min_angle_deg"],
           "neck": neck.to_dict() if neck else None}
    if shape is not None:
        d = shape.distances(r.mesh)
        row.update(e_revolution=shape.energy, neck_revolution=shape.neck_radius, distance_mean=float(d.mean()),
                   distance_max=float(d.max()))
    return row


def richardson(levels: list) -> tuple:
    """(e*, p) from three (a, e) pairs with a in a constant ratio, finest last; p from the ratio
    of differences, e* = e_3 + (e_3 - e_2) / (q^p - 1), q the ratio of the angles."""
    (a1, e1), (a2, e2), (a3, e3) = levels[-3:]
    q = a2 / a3
    if (e1 - e2) * (e2 - e3) <= 0:
        return math.nan, math.nan
    p = math.log(abs((e1 - e2) / (e2 - e3))) / math.log(q)
    return e3 + (e3 - e2) / (q**p - 1), p


def table(rows: list) -> str:
    out = ["| v | mesh | status | iterations | s | vertices | neck radius / R0 | neck triangles | e | vs e* | "
           "vs revolution | distance from it: mean, max |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for v in dict.fromkeys(r["v"] for r in rows):
        mine = sorted((r for r in rows if r["v"] == v and r["mesh"] == "adaptive"), key=lambda r: -r["edge_angle"])
        ref, p = richardson([(r["edge_angle"], r["e"]) for r in mine]) if len(mine) >= 3 else (math.nan, math.nan)
        uniform = sorted((r for r in rows if r["v"] == v and r["mesh"] == "uniform"), key=lambda r: -r["edge"])
        for r in mine + uniform:
            n = r["neck"] or {}
            dev = f"{100 * (r['e'] / ref - 1):+.3f} %" if math.isfinite(ref) else "—"
            how = f"adaptive, edge_angle {r['edge_angle']:g}" if r["mesh"] == "adaptive" else f"uniform, edge {r['edge']:g}"
            rev = (f"{100 * (r['e'] / r['e_revolution'] - 1):+.3f} % | {r['distance_mean']:.1e}, {r['distance_max']:.1e}"
                   if "e_revolution" in r else "— | —")
            out.append(f"| {v:g} | {how} | {r['status']} | {r['iterations']} | {r['seconds']:.0f} | "
                       f"{r['vertices']} | {n.get('radius', math.nan):.4f} | {n.get('segments', '—')} | {r['e']:.5f} | {dev} | "
                       f"{rev} |")
        out.append(f"| {v:g} | Richardson e* of the adaptive levels (order {p:.2f}) | | | | | | | {ref:.5f} | | | |")
        shaped = [r for r in mine + uniform if "e_revolution" in r]
        if shaped:
            out.append(f"| {v:g} | surface of revolution (128 modes) | | | | | {shaped[0]['neck_revolution']:.4f} | | "
                       f"{shaped[0]['e_revolution']:.5f} | | | |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--volumes", default="0.6,0.55,0.5")
    ap.add_argument("--angles", default="0.2,0.14,0.1")
    ap.add_argument("--uniform-edges", default="", help="also relax uniform starts of these edge lengths (no remeshing)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"stomatocytes_{args.volumes.replace(',', '_')}.json"
    rows = []
    with threadpool_limits(1):
        for v in (float(x) for x in args.volumes.split(",")):
            shape = revolution(v)
            jobs = [(a, None) for a in (float(x) for x in args.angles.split(","))]
            jobs += [(None, float(x)) for x in args.uniform_edges.split(",") if x]
            for a, edge in jobs:
                rows.append(run(v, a, edge, out, shape))
                print(rows[-1], flush=True)
                path.write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2))
    print(table(rows))


if __name__ == "__main__":
    main()
