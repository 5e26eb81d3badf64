"""The method paper's spontaneous-curvature examples, H0 = 1.2 and 1.5 on a unit vesicle
(Seifert's c0 = 2.4 and 3.0), where Seifert, Berndl and Lipowsky (1991) have pears and buds.

    python benchmarks/pears.py [--H0 1.2,1.5] [--volumes 0.8,0.75,0.72] [--out benchmarks/results]

Each point relaxes the pear start ``generators.budded_pear(v)`` (two spheres joined by a neck)
with A = 4 pi, adaptive meshes (h_min = 0.005), Newton steps, at most 600 iterations, no
stability check, one BLAS thread. Records status, branch found, e, the neck and, for budded
ends, the two-sphere limit energy. References (read off Seifert's figures, about +-0.01 in e):
c0 = 2.4: pears for 0.706 < v < 0.80, a second prolate branch with e ~ 0.037 at v ~ 0.70;
c0 = 3.0: a dumbbell-like branch ending near v ~ 0.706 at e ~ 0.011. Writes pears.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from helfrich.generators import budded_pear
from common import machine


def run(H0: float, v: float) -> dict:
    t = time.perf_counter()
    r = helfrich.relax(budded_pear(v), reduced_volume=v, H0=H0, area=4 * math.pi, adaptive=True, h_min=0.005,
                       optimizer="newton", max_iter=600, stability=False)
    return {"H0": H0, "v": v, "status": r.status, "branch": r.branch, "iterations": r.iterations,
            "seconds": time.perf_counter() - t, "vertices": r.mesh.n_vertices, "e": r.e,
            "min_angle_deg": r.quality["min_angle_deg"], "neck": r.neck}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--H0", default="1.2,1.5")
    ap.add_argument("--volumes", default="0.8,0.75,0.72")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with threadpool_limits(1):
        for H0 in (float(x) for x in args.H0.split(",")):
            for v in (float(x) for x in args.volumes.split(",")):
                rows.append(run(H0, v))
                print(rows[-1], flush=True)
                (out / "pears.json").write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2))
    print("| H0 | c0 | v | status | branch | iterations | s | vertices | e | two-sphere limit |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        lim = f"{r['neck']['limit_e']:.4f} ({100 * r['neck']['e_over_limit']:+.1f} %)" if r["neck"] else "—"
        print(f"| {r['H0']:g} | {2 * r['H0']:g} | {r['v']:g} | {r['status']} | {r['branch']} | {r['iterations']} | "
              f"{r['seconds']:.0f} | {r['vertices']} | {r['e']:.4f} | {lim} |")


if __name__ == "__main__":
    main()
