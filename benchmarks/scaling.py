"""Time per relaxation iteration against mesh size (log-log, fitted exponent) and peak memory.

    python benchmarks/scaling.py [--max-level 7] [--iterations 12]

Prolate v = 0.9 from the (1, 1, 1.6) ellipsoid at icosphere levels 3 .. max-level; each run does
``--iterations`` L-BFGS iterations at the target (the homotopy is skipped by starting at the
target volume). Peak memory is tracemalloc's peak during 2 further iterations. BLAS one thread.
"""

from __future__ import annotations

import argparse
import json
import tracemalloc
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from common import machine


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--max-level", type=int, default=7)
    ap.add_argument("--iterations", type=int, default=12)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    rows = []
    with threadpool_limits(1):
        for s in range(3, args.max_level + 1):
            start = helfrich.ellipsoid(1, 1, 1.6, resolution=s)
            r = helfrich.relax(start, max_iter=args.iterations, gtol=0, ftol=0, redistribute_every=0)
            per_it = r.wall_time_s / max(r.iterations, 1)
            tracemalloc.start()
            helfrich.relax(start, max_iter=2, gtol=0, ftol=0, redistribute_every=0)
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            rows.append({"faces": start.n_faces, "vertices": start.n_vertices, "s_per_iteration": per_it,
                         "iterations": r.iterations, "peak_MiB": peak})
            print(rows[-1], flush=True)
    f = np.array([r["faces"] for r in rows], float)
    t = np.array([r["s_per_iteration"] for r in rows])
    fit = np.polyfit(np.log(f[1:]), np.log(t[1:]), 1)[0] if len(rows) > 2 else float("nan")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "scaling.json").write_text(json.dumps({"meta": machine(), "rows": rows, "exponent": fit}, indent=1))
    print("\n| faces | s per iteration | peak MiB |\n|---|---|---|")
    for r in rows:
        print(f"| {r['faces']} | {r['s_per_iteration']:.3f} | {r['peak_MiB']:.0f} |")
    print(f"\nfitted exponent (time per iteration ~ faces^p, sizes above the smallest): p = {fit:.2f}")


if __name__ == "__main__":
    main()
