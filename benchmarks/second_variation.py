"""Cost and accuracy of the second-order check (helfrich.stability), in one run.

    python benchmarks/second_variation.py [--levels 2,3,4,5] [--out benchmarks/results]

Spheres (icospheres, lumped estimator, zero tension): the 12 lowest eigenvalues against the
exact l = 2 and l = 3 values 24 and 120 kappa_b / R^4, LOBPCG iterations, gradient evaluations
and time. Relaxations (the prolate at v = 0.8 from the (1, 1, 1.6) ellipsoid): the run with the
default check after convergence against the run without, as a time ratio. Prints Markdown tables
and writes second_variation.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from helfrich.spectrum import stability
from common import machine


def sphere_rows(levels):
    rows = []
    for s in levels:
        m = helfrich.icosphere(s)
        t = time.perf_counter()
        r = stability(m, k=12, multipliers=(0.0, 0.0))
        dt = time.perf_counter() - t
        rows.append({"vertices": m.n_vertices, "l2_error": float(np.mean(r.eigenvalues[:5]) / 24 - 1),
                     "l3_error": float(np.mean(r.eigenvalues[5:12]) / 120 - 1), "checked": r.checked,
                     "iterations": r.iterations, "gradient_evaluations": r.gradient_evaluations, "seconds": dt})
    return rows


def relax_rows(levels):
    rows = []
    for s in levels:
        start = helfrich.ellipsoid(1, 1, 1.6, resolution=s)
        t = time.perf_counter()
        helfrich.relax(start, reduced_volume=0.8, stability=False)
        t_off = time.perf_counter() - t
        t = time.perf_counter()
        on = helfrich.relax(start, reduced_volume=0.8)
        t_on = time.perf_counter() - t
        rows.append({"vertices": start.n_vertices, "status": on.status, "n_negative": on.stability.n_negative,
                     "relax_s": t_off, "relax_with_check_s": t_on, "ratio": t_on / t_off})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--levels", default="2,3,4,5")
    ap.add_argument("--relax-levels", default="3,4")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    with threadpool_limits(1):
        spheres = sphere_rows([int(x) for x in args.levels.split(",")])
        relaxes = relax_rows([int(x) for x in args.relax_levels.split(",")])
    print("| vertices | l=2 error | l=3 error | checked | LOBPCG iterations | gradient evaluations | s |")
    print("|---|---|---|---|---|---|---|")
    for r in spheres:
        print(f"| {r['vertices']} | {r['l2_error']:.1e} | {r['l3_error']:.1e} | {r['checked']} | {r['iterations']} | "
              f"{r['gradient_evaluations']} | {r['seconds']:.1f} |")
    print("\n| vertices | status | negative | relax s | relax + check s | ratio |\n|---|---|---|---|---|---|")
    for r in relaxes:
        print(f"| {r['vertices']} | {r['status']} | {r['n_negative']} | {r['relax_s']:.1f} | "
              f"{r['relax_with_check_s']:.1f} | {r['ratio']:.2f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "second_variation.json").write_text(json.dumps({"machine": machine(), "spheres": spheres,
                                                           "relax": relaxes}, indent=2))


if __name__ == "__main__":
    main()
