"""Where methods fail: the stress meshes for every curvature estimator (and the peers), and the
hard relaxation cases for every optimizer.

    python benchmarks/stability.py [--out benchmarks/results]

Curvature: unit spheres meshed badly on purpose (helfrich.stress.stress_spheres: needles and
valence-48 poles, obtuse/cap triangles, 10x graded sizes, normal noise, valence-14 hubs with
valence-3 neighbours) plus a near-flat case (a subdivided cube with 1e-13 out-of-plane noise,
exact Steiner total mean curvature 6 pi); relative energy error and L2 error of H (exact H = 1).
Relaxation, each with "lbfgs" (default) and "gradient" (the plain H1 descent of the method paper, capped at 1500
iterations): status, iterations, time, e, the check estimator, smallest angle, crossing face
pairs, whether W ever rose between accepted at-target iterations, and the result's warnings.
Writes stability.{json,md}. BLAS one thread.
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
from helfrich.geometry import vertex_areas
from helfrich.intersections import self_intersections
from helfrich.stress import box_start, invaginated_start, stress_spheres
from helfrich.testing import energy_monotone
from accuracy_vs_time import OURS, available_peers, helfrich_job, peer_job
from common import machine


RELAX_CASES = {
    "cube 386 v (v = 0.72)": (lambda: box_start((1, 1, 1), 3), {}),
    "cube 1538 v": (lambda: box_start((1, 1, 1), 4), {}),
    "elongated box 1538 v (v = 0.61)": (lambda: box_start((1, 1, 3), 4), {}),
    "elongated box 6146 v": (lambda: box_start((1, 1, 3), 5), {}),
    "steps 20 edges (prolate v = 0.8, 642 v)": (lambda: helfrich.ellipsoid(1, 1, 1.6, resolution=3),
                                                 dict(reduced_volume=0.8, initial_step=20, max_step=20)),
    "penalty c = 1e-3 (too soft)": (lambda: helfrich.ellipsoid(1, 1, 1.6, resolution=2),
                                    dict(reduced_volume=0.9, constraints="penalty", c_A=1e-3, c_V=1e-3)),
    "penalty c = 1e6 (too stiff)": (lambda: helfrich.ellipsoid(1, 1, 1.6, resolution=2),
                                    dict(reduced_volume=0.9, constraints="penalty", c_A=1e6, c_V=1e6)),
    "stomatocyte neck v = 0.55, 3000 its": (invaginated_start, dict(reduced_volume=0.55, max_iter=3000)),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    curv, relax_rows = [], []
    methods = OURS + tuple(available_peers())
    with threadpool_limits(1):
        cases = stress_spheres()
        for name, m in cases.items():
            for method in methods:
                H, W = (helfrich_job if method in OURS else peer_job)(m, method)()
                A = vertex_areas(m.vertices, m.faces)
                curv.append({"mesh": name, "method": method, "energy": W / (8 * math.pi) - 1,
                             "l2_H": float(math.sqrt(np.sum(A * (H - 1) ** 2) / np.sum(A)))})
        cube = box_start((2, 2, 2), 2)
        rng = np.random.default_rng(1)
        flat = helfrich.Mesh(cube.vertices + 1e-13 * rng.standard_normal(cube.vertices.shape), cube.faces)
        for method in OURS:
            st = helfrich.curvature_state(flat, method)
            curv.append({"mesh": "near_flat (Steiner)", "method": method, "finite": bool(np.all(np.isfinite(st.kappa))),
                         "energy": float(np.sum(st.b)) / (6 * math.pi) - 1, "l2_H": float("nan")})
        for name, (make, kw) in RELAX_CASES.items():
            for opt in ("lbfgs", "gradient"):
                kw2 = dict(kw)
                if opt == "gradient":
                    kw2["max_iter"] = min(kw2.get("max_iter", 1500), 1500)
                t = time.perf_counter()
                r = helfrich.relax(make(), optimizer=opt, **kw2)
                row = {"case": name, "optimizer": opt, "status": r.status, "iterations": r.iterations,
                       "seconds": time.perf_counter() - t, "e": r.e, "e_check": r.e_check,
                       "reduced_volume": r.reduced_volume, "min_angle_deg": r.quality["min_angle_deg"],
                       "crossing_pairs": int(self_intersections(r.mesh).shape[0]), "monotone": energy_monotone(r.history),
                       "finite": bool(np.isfinite(r.e) and np.all(np.isfinite(r.mesh.vertices))),
                       "restarted": "restarted" in r.message, "warnings": r.warnings}
                relax_rows.append(row)
                print({k: row[k] for k in ("case", "optimizer", "status", "iterations", "e", "min_angle_deg")}, flush=True)
    (out / "stability.json").write_text(json.dumps({"meta": machine(), "curvature": curv, "relax": relax_rows}, indent=1))
    table = markdown(curv, relax_rows, methods)
    (out / "stability.md").write_text(table)
    print("\n" + table)


def markdown(curv, relax_rows, methods):
    lines = ["| stress mesh | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for name in dict.fromkeys(r["mesh"] for r in curv):
        cells = {r["method"]: r for r in curv if r["mesh"] == name}
        lines.append(f"| {name} | " + " | ".join(
            (f"{cells[m]['energy']:+.1e}" + (f" / {cells[m]['l2_H']:.1e}" if math.isfinite(cells[m]["l2_H"]) else ""))
            if m in cells else "" for m in methods) + " |")
    lines += ["", "| case | optimizer | status | iterations | s | e | e check | min angle ° | crossings | W monotone | warnings |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in relax_rows:
        status = r["status"] + (" (restarted faired)" if r["restarted"] else "")
        lines.append(f"| {r['case']} | {r['optimizer']} | {status} | {r['iterations']} | {r['seconds']:.1f} | {r['e']:.4f} | "
                     f"{r['e_check']:.4f} | {r['min_angle_deg']:.1f} | {r['crossing_pairs']} | {'yes' if r['monotone'] else 'NO'} | "
                     f"{len(r['warnings'])} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
