"""Newton-Krylov against L-BFGS to the same gtol, in one run (the ratio is what counts).

    python benchmarks/newton.py [--resolution 5] [--cases discocyte,prolate] [--out benchmarks/results]

Cases (resolution 5: 10242 vertices, lumped estimator, exact constraints, no stability check):
the discocyte at v = 0.6 from the (1, 1, 0.35) ellipsoid and the prolate at v = 0.8 from the
(1, 1, 2) ellipsoid. Prints a Markdown table (iterations, conjugate-gradient iterations, time,
e, and the L-BFGS / Newton time ratio) and writes newton.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from helfrich.optimize import Relaxation
from common import machine

CASES = {"discocyte": ((1, 1, 0.35), 0.6), "prolate": ((1, 1, 2.0), 0.8)}


def run(start, v, optimizer, gtol):
    opts = helfrich.RelaxOptions(reduced_volume=v, optimizer=optimizer, stability=False, gtol=gtol, max_iter=5000)
    t = time.perf_counter()
    relaxation = Relaxation(start, opts, opts.targets(start))
    r = relaxation.run()
    cg = getattr(relaxation.stepper, "cg_iterations", [])
    return {"optimizer": optimizer, "status": r.status, "iterations": r.iterations, "cg_iterations": sum(cg),
            "seconds": time.perf_counter() - t, "e": r.e, "gradient_norm": r.gradient_norm}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=int, default=5)
    ap.add_argument("--cases", default="discocyte,prolate")
    ap.add_argument("--gtol", type=float, default=1e-4)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    rows = []
    with threadpool_limits(1):
        for name in args.cases.split(","):
            axes, v = CASES[name]
            start = helfrich.ellipsoid(*axes, resolution=args.resolution)
            pair = {opt: run(start, v, opt, args.gtol) for opt in ("lbfgs", "newton")}
            for opt, row in pair.items():
                rows.append({"case": name, "vertices": start.n_vertices, **row,
                             "speedup": pair["lbfgs"]["seconds"] / pair["newton"]["seconds"]})
                print(rows[-1], flush=True)
    print("| case | vertices | optimizer | status | iterations | CG iterations | s | e | L-BFGS time / Newton time |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['vertices']} | {r['optimizer']} | {r['status']} | {r['iterations']} | "
              f"{r['cg_iterations']} | {r['seconds']:.1f} | {r['e']:.5f} | {r['speedup']:.2f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "newton.json").write_text(json.dumps({"machine": machine(), "gtol": args.gtol, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
