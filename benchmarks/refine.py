"""Coarse-to-fine refinement levels: L-BFGS against Newton from the same subdivided equilibrium.

    python benchmarks/refine.py [--resolution 3] [--levels 2] [--cases prolate,discocyte]
                                [--stability] [--out benchmarks/results]

Each case relaxes its ellipsoid start at the given resolution (L-BFGS), then Loop-subdivides and
relaxes every finer level once with each optimizer (targets resolved once on the start, as in
``relax_coarse_to_fine``; stability check off unless ``--stability``). Prints a Markdown table
(vertices, status, iterations, time, e, final dual norm, and the L-BFGS / Newton time ratio per
level) and writes refine_<cases>[_stability].json. One run, one process: the ratios are what counts.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import helfrich
from helfrich.remesh import loop_subdivide
from common import machine

CASES = {"prolate": ((1, 1, 2.0), 0.8), "discocyte": ((1, 1, 0.35), 0.6)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=int, default=3)
    ap.add_argument("--levels", type=int, default=2)
    ap.add_argument("--cases", default="prolate,discocyte")
    ap.add_argument("--stability", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    rows = []
    for name in args.cases.split(","):
        axes, v = CASES[name]
        start = helfrich.ellipsoid(*axes, resolution=args.resolution)
        base = helfrich.RelaxOptions(reduced_volume=v, stability=args.stability)
        base = base.with_targets(base.targets(start))
        coarse = helfrich.relax(start, base)
        for opt in ("lbfgs", "newton"):
            current = coarse
            for level in range(1, args.levels + 1):
                mesh = loop_subdivide(current.mesh)
                t = time.perf_counter()
                current = helfrich.relax(mesh, helfrich.RelaxOptions.coerce(base, optimizer=opt))
                rows.append({"case": name, "level": level, "vertices": mesh.n_vertices, "optimizer": opt,
                             "status": current.status, "iterations": current.iterations,
                             "seconds": time.perf_counter() - t, "e": current.e,
                             "gradient_norm": current.gradient_norm})
                print(rows[-1], flush=True)
    print("| case | level | vertices | optimizer | status | iterations | s | e | final dual norm | "
          "L-BFGS time / Newton time |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        pair = {x["optimizer"]: x for x in rows if x["case"] == r["case"] and x["level"] == r["level"]}
        ratio = pair["lbfgs"]["seconds"] / pair["newton"]["seconds"]
        print(f"| {r['case']} | {r['level']} | {r['vertices']} | {r['optimizer']} | {r['status']} | "
              f"{r['iterations']} | {r['seconds']:.1f} | {r['e']:.6f} | {r['gradient_norm']:.1e} | "
              f"{ratio:.1f} |" if r["optimizer"] == "newton" else
              f"| {r['case']} | {r['level']} | {r['vertices']} | {r['optimizer']} | {r['status']} | "
              f"{r['iterations']} | {r['seconds']:.1f} | {r['e']:.6f} | {r['gradient_norm']:.1e} | |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"refine_{args.cases.replace(',', '_')}{'_stability' if args.stability else ''}.json"
    (out / name).write_text(json.dumps({"machine": machine(), "args": vars(args), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
