"""One solve with the relaxation's H1 metric B = K + M / R0^2 (3 right-hand sides: a gradient's
components) where relax() no longer factors it (above 250k vertices): Jacobi-CG against
smoothed-aggregation AMG-preconditioned CG (pyamg), both to the metric's rtol 1e-8, in one run.

    python benchmarks/metric_solve.py [--levels 7,8] [--out benchmarks/results]

Level 7: 164k vertices (the direct factor is still used there; listed for the trend), level 8:
655k vertices. Prints a Markdown table and writes metric_solve.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from helfrich.assembly import mass_matrix, stiffness_matrix
from helfrich.solvers import SPDSolver
from common import machine


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--levels", default="7,8")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    rows = []
    with threadpool_limits(1):
        for s in (int(x) for x in args.levels.split(",")):
            m = helfrich.ellipsoid(1, 1, 2, resolution=s)
            R0 = np.sqrt(m.area / (4 * np.pi))
            B = (stiffness_matrix(m.vertices, m.topology) + mass_matrix(m.vertices, m.topology) / R0**2).tocsr()
            G = helfrich.energy_and_gradient(m, method="lumped").gradient  # a real right-hand side
            row = {"vertices": m.n_vertices}
            for method in ("cg", "amg"):
                t = time.perf_counter()
                S = SPDSolver(B, method, rtol=1e-8)
                setup = time.perf_counter() - t
                t = time.perf_counter()
                S.solve(G)
                row[method] = {"setup_s": setup, "solve_s": time.perf_counter() - t, "iterations": S.iterations}
            rows.append(row)
            print(row, flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metric_solve.json").write_text(json.dumps({"meta": machine(), "rows": rows}, indent=1))
    print()
    print("| vertices | Jacobi-CG s (iterations per rhs) | AMG setup s | AMG solve s (iterations) | CG / (AMG setup + solve) |")
    print("|---|---|---|---|---|")
    for r in rows:
        cg, amg = r["cg"], r["amg"]
        print(f"| {r['vertices']} | {cg['solve_s']:.1f} ({', '.join(map(str, cg['iterations']))}) | "
              f"{amg['setup_s']:.1f} | {amg['solve_s']:.1f} ({', '.join(map(str, amg['iterations']))}) | "
              f"{cg['solve_s'] / (amg['setup_s'] + amg['solve_s']):.1f} |")


if __name__ == "__main__":
    main()
