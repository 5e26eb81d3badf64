"""One solve with the relaxation's H1 metric B = K + M / R0^2 (3 right-hand sides: a gradient's
components) on large meshes: Jacobi-CG ("cg"), smoothed-aggregation AMG-preconditioned CG
("amg", pyamg), both to the metric's rtol 1e-8, and the sparse LU factor with the relaxation's
COLAMD ordering ("direct"), in one run.

    python benchmarks/metric_solve.py [--levels 7,8] [--methods cg,amg] [--name metric_solve]
                                      [--out benchmarks/results]

Level 7: 164k vertices, level 8: 655k vertices. Prints a Markdown table (setup once, then the
solve of the 3 components) and writes NAME.json.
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
    ap.add_argument("--methods", default="cg,amg", help="comma-separated, of cg, amg, direct")
    ap.add_argument("--name", default="metric_solve", help="output stem: NAME.json")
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
            for method in args.methods.split(","):
                t = time.perf_counter()
                S = SPDSolver(B, method, rtol=1e-8, ordering="COLAMD")
                setup = time.perf_counter() - t
                t = time.perf_counter()
                S.solve(G)
                row[method] = {"setup_s": setup, "solve_s": time.perf_counter() - t, "iterations": S.iterations}
                if method == "direct":
                    row[method]["factor_nonzeros"] = int(S._lu.L.nnz + S._lu.U.nnz)
            rows.append(row)
            print(row, flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.name}.json").write_text(json.dumps({"meta": machine(), "rows": rows}, indent=1))
    print()
    print("| vertices | method | setup s | solve s (3 components) | iterations per component |")
    print("|---|---|---|---|---|")
    for r in rows:
        for method in args.methods.split(","):
            x = r[method]
            its = ", ".join(map(str, x["iterations"])) if x["iterations"] else "—"
            print(f"| {r['vertices']} | {method} | {x['setup_s']:.1f} | {x['solve_s']:.2f} | {its} |")


if __name__ == "__main__":
    main()
