"""Stomatocytes at c0 = 0 on adaptive meshes, refined: convergence and a Richardson reference.

    python benchmarks/stomatocytes.py [--volumes 0.6,0.55,0.5] [--angles 0.2,0.14,0.1] [--out benchmarks/results]

For each reduced volume v, relaxes ``generators.stomatocyte(v)`` with ``adaptive=True`` at each
``edge_angle`` (the size field's angle per edge; halving it about quadruples the vertex count),
Newton-Krylov, exact constraints, no stability check, one BLAS thread, at most 400 iterations.
Records status, iterations, time, vertices, e and the neck (radius, triangles the neck plane
cuts). The reference e* per v is Richardson's extrapolation from the three finest levels
(order fitted from them, assuming e(a) = e* + C a^p in the edge angle a); the table gives each
level's deviation from it. Writes stomatocytes.json (rows appended as they finish).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from helfrich.branches import cup_neck
from helfrich.generators import stomatocyte
from common import machine


def run(v: float, angle: float) -> dict:
    start = stomatocyte(v)
    t = time.perf_counter()
    r = helfrich.relax(start, reduced_volume=v, adaptive=True, edge_angle=angle, optimizer="newton",
                       stability=False, max_iter=400)
    seconds = time.perf_counter() - t
    neck = cup_neck(r.mesh)
    return {"v": v, "edge_angle": angle, "status": r.status, "iterations": r.iterations, "seconds": seconds,
            "vertices": r.mesh.n_vertices, "e": r.e, "branch": r.branch, "gradient_norm": r.gradient_norm,
            "min_angle_deg": r.quality["min_angle_deg"], "neck": neck.to_dict() if neck else None}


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
    out = ["| v | edge_angle | status | iterations | s | vertices | neck radius | neck triangles | e | vs e* |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for v in dict.fromkeys(r["v"] for r in rows):
        mine = sorted((r for r in rows if r["v"] == v), key=lambda r: -r["edge_angle"])
        ref, p = richardson([(r["edge_angle"], r["e"]) for r in mine]) if len(mine) >= 3 else (math.nan, math.nan)
        for r in mine:
            n = r["neck"] or {}
            dev = f"{100 * (r['e'] / ref - 1):+.3f} %" if math.isfinite(ref) else "—"
            out.append(f"| {v:g} | {r['edge_angle']:g} | {r['status']} | {r['iterations']} | {r['seconds']:.0f} | "
                       f"{r['vertices']} | {n.get('radius', math.nan):.4f} | {n.get('segments', '—')} | {r['e']:.5f} | {dev} |")
        out.append(f"| {v:g} | Richardson e* (order {p:.2f}) | | | | | | | {ref:.5f} | |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--volumes", default="0.6,0.55,0.5")
    ap.add_argument("--angles", default="0.2,0.14,0.1")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"stomatocytes_{args.volumes.replace(',', '_')}.json"
    rows = []
    with threadpool_limits(1):
        for v in (float(x) for x in args.volumes.split(",")):
            for a in (float(x) for x in args.angles.split(",")):
                rows.append(run(v, a))
                print(rows[-1], flush=True)
                path.write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2))
    print(table(rows))


if __name__ == "__main__":
    main()
