"""Adaptive meshes on the shapes that need them: a cup, a bud and, for scale, a prolate.

    python benchmarks/adaptive.py [--cases prolate,stomatocyte,budding,budding-fine] [--optimizer lbfgs|newton]
                                  [--out benchmarks/results]

Cases (lumped estimator, exact constraints, no stability check, one BLAS thread, the adaptive
default optimizer, Newton; ``--optimizer lbfgs`` for the other):

- ``prolate``: v = 0.85 from the 162-vertex icosphere, edge_angle 0.3, h_max 0.35;
- ``stomatocyte``: v = 0.55 from ``generators.stomatocyte(0.55)``, default size field, at most
  300 iterations;
- ``budding``: H0 = 2, v = 0.75, A = 4 pi from ``generators.budded_pear(0.75)``, until the neck
  closes (status budded) or 800 iterations; compared with the two-sphere limit;
- ``budding-fine``: the same with h_min = 0.005 (the neck closes to 2.5 h_min = 0.0125 before
  the run stops).

Prints a Markdown table (status, iterations, remeshing events, time, final vertices, e, the
iteration at which e came within 1e-5 of its final value) and writes adaptive.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from helfrich.generators import budded_pear, stomatocyte
from helfrich.options import OPTIMIZERS, RelaxOptions
from common import machine

CASES = {
    "prolate": (lambda: helfrich.icosphere(2), dict(reduced_volume=0.85, edge_angle=0.3, h_max=0.35, max_iter=1500)),
    "stomatocyte": (lambda: stomatocyte(0.55), dict(reduced_volume=0.55, max_iter=300)),
    "budding": (lambda: budded_pear(0.75), dict(reduced_volume=0.75, H0=2.0, area=4 * math.pi, max_iter=800)),
    "budding-fine": (lambda: budded_pear(0.75), dict(reduced_volume=0.75, H0=2.0, area=4 * math.pi, h_min=0.005,
                                                    max_iter=800)),
}


def run(name, optimizer=None):
    make, opts = CASES[name]
    start = make()
    t = time.perf_counter()
    r = helfrich.relax(start, adaptive=True, stability=False, optimizer=optimizer, **opts)
    seconds = time.perf_counter() - t
    settled = next((h["iteration"] for h in r.history if abs(h["e"] - r.e) < 1e-5 and h["at_target"]), None)
    row = {"case": name, "optimizer": r.options.resolved_optimizer, "status": r.status, "iterations": r.iterations,
           "seconds": seconds, "events": sum("remesh" in h for h in r.history), "vertices_start": start.n_vertices,
           "vertices": r.mesh.n_vertices, "e": r.e, "settled_at": settled, "gradient_norm": r.gradient_norm,
           "min_angle_deg": r.quality["min_angle_deg"], "branch": r.branch, "neck": r.neck}
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", default="prolate,stomatocyte,budding,budding-fine")
    ap.add_argument("--optimizer", choices=OPTIMIZERS, default=None,
                    help=f"default: the adaptive default ({RelaxOptions.default_optimizer(True)})")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    rows = []
    with threadpool_limits(1):
        for name in args.cases.split(","):
            rows.append(run(name, args.optimizer))
            print(rows[-1], flush=True)
    print("| case | optimizer | status | branch | iterations | events | s | vertices | e | within 1e-5 at "
          "| smallest angle |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        e = f"{r['e']:.5f}"
        if r["neck"]:
            e += f" (limit {r['neck']['limit_e']:.5f}, {100 * r['neck']['e_over_limit']:+.1f} %)"
        print(f"| {r['case']} | {r['optimizer']} | {r['status']} | {r['branch']} | {r['iterations']} | {r['events']} | "
              f"{r['seconds']:.0f} | "
              f"{r['vertices_start']} → {r['vertices']} | {e} | {r['settled_at']} | {r['min_angle_deg']:.1f}° |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    other = args.optimizer not in (None, RelaxOptions.default_optimizer(True))
    name = "adaptive" + (f"_{args.optimizer}" if other else "") + ".json"
    (out / name).write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
