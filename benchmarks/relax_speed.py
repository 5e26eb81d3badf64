"""Time to an accurate equilibrium: prolate v = 0.8 from the (1, 1, 2) ellipsoid.

    python benchmarks/relax_speed.py [--resolution 5] [--gradient-max-iter 1500] [--out benchmarks/results]

For each optimizer at the given icosphere level (5: 10 242 vertices): iterations and wall
time until e enters, and stays within, 0.5 % of the converged value (constraints at
target), time per iteration, and the full run. Then the coarse-to-fine path (levels 2 ->
resolution) against starting at full resolution, and the 1 % accuracy target. BLAS limited
to one thread. Prints Markdown tables and writes relax_speed.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from common import time_to_band


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=int, default=5)
    ap.add_argument("--gradient-max-iter", type=int, default=1500)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    s = args.resolution
    start = helfrich.ellipsoid(1, 1, 2.0, resolution=s)
    rows = {}
    with threadpool_limits(1):
        ref = helfrich.relax(start, reduced_volume=0.8, gtol=1e-6, ftol=1e-12, max_iter=5000)
        e_ref = ref.e
        for opt, cap in (("lbfgs", 5000), ("gradient", args.gradient_max_iter)):
            r = ref if opt == "lbfgs" else helfrich.relax(start, reduced_volume=0.8, optimizer=opt, max_iter=cap)
            if opt == "lbfgs":  # the default stopping rule, timed on its own
                r = helfrich.relax(start, reduced_volume=0.8, optimizer=opt)
            hit = time_to_band(r.history, e_ref, 5e-3)
            rows[opt] = {"status": r.status, "iterations": r.iterations, "seconds": r.wall_time_s,
                         "ms_per_iteration": 1e3 * r.wall_time_s / max(r.iterations, 1), "e": r.e,
                         "iterations_to_0.5%": hit[0] if hit else None, "seconds_to_0.5%": hit[1] if hit else None}
            print(opt, rows[opt], flush=True)
        t = time.perf_counter()
        c2f = helfrich.relax_coarse_to_fine(helfrich.ellipsoid(1, 1, 2.0, resolution=2), levels=s - 2,
                                            reduced_volume=0.8)
        rows["coarse_to_fine"] = {"seconds": time.perf_counter() - t, "e": c2f.e, "levels": c2f.levels,
                                  "within_0.5%": abs(c2f.e / e_ref - 1) <= 5e-3}
        print("coarse_to_fine", rows["coarse_to_fine"], flush=True)
        t = time.perf_counter()
        acc = helfrich.relax_coarse_to_fine(helfrich.ellipsoid(1, 1, 2.0, resolution=1), levels=s - 1,
                                            accuracy=0.01, reduced_volume=0.8)
        rows["accuracy_1%"] = {"seconds": time.perf_counter() - t, "e": acc.e, "vertices": acc.mesh.n_vertices,
                               "error_vs_reference": acc.e / e_ref - 1, "levels": acc.levels}
        print("accuracy_1%", rows["accuracy_1%"], flush=True)
    meta = {"machine": platform.platform(), "cpus": __import__("os").cpu_count(), "python": platform.python_version(),
            "blas_threads": 1, "vertices": start.n_vertices, "e_converged": e_ref, "seifert": 1.387}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "relax_speed.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"\nprolate v = 0.8, {start.n_vertices} vertices, converged e = {e_ref:.6f} (Seifert 1.387)\n")
    print("| run | status | iterations | s | ms / iteration | iterations to 0.5 % | s to 0.5 % | e |")
    print("|---|---|---|---|---|---|---|---|")
    for opt in ("lbfgs", "gradient"):
        r = rows[opt]
        print(f"| {opt} | {r['status']} | {r['iterations']} | {r['seconds']:.1f} | {r['ms_per_iteration']:.0f} | "
              f"{r['iterations_to_0.5%'] or 'not reached'} | "
              f"{'%.1f' % r['seconds_to_0.5%'] if r['seconds_to_0.5%'] else 'not reached'} | {r['e']:.5f} |")
    c = rows["coarse_to_fine"]
    print(f"| coarse-to-fine 162 -> {start.n_vertices} | converged | "
          f"{sum(x['iterations'] for x in c['levels'])} (all levels) | {c['seconds']:.1f} | | | | {c['e']:.5f} |")
    a = rows["accuracy_1%"]
    print(f"| accuracy 1 % (stops at {a['vertices']} vertices) | converged | "
          f"{sum(x['iterations'] for x in a['levels'])} | {a['seconds']:.1f} | | | | {a['e']:.5f} |")
    print("\nspeed-up of L-BFGS over the plain H1 descent to 0.5 %: "
          + (f"{rows['gradient']['seconds_to_0.5%'] / rows['lbfgs']['seconds_to_0.5%']:.1f}x"
             if rows["gradient"]["seconds_to_0.5%"] else
             f"> {rows['gradient']['seconds'] / rows['lbfgs']['seconds_to_0.5%']:.1f}x (descent never got there)"))


if __name__ == "__main__":
    main()
