"""How often an adaptive run converges when only the rounding changes: the v = 0.85 prolate
from the 162-vertex icosphere, its start turned by random rotations.

    python benchmarks/rotated_starts.py [--seeds 0-11] [--size-fields 0.3:0.35,0.25:0.35,0.2:0.25]
                                        [--workers 2] [--out benchmarks/results]

A rotation changes nothing but the rounding (seed 0: the start as generated). Each size field is
``edge_angle:h_max``; L-BFGS, at most 1500 iterations, no stability check, one BLAS thread per
worker. Prints, per size field, how many starts converged, their iterations and e, and one row
per run (status, iterations, final vertices, e, the remeshing events as iteration and reason);
writes rotated_starts.json.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from common import machine

SURFACE_OF_REVOLUTION_E = 1.285676  # v = 0.85 prolate, helfrich.axisymmetric (docs/relax.md)


def rotated_start(seed: int):
    start = helfrich.icosphere(2)
    if seed == 0:
        return start
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q[:, 0] *= np.sign(np.linalg.det(q))  # a rotation, not a reflection
    return start.with_vertices(start.vertices @ q.T)


def run(job):
    seed, edge_angle, h_max = job
    with threadpool_limits(1):
        t = time.perf_counter()
        r = helfrich.relax(rotated_start(seed), reduced_volume=0.85, max_iter=1500, adaptive=True,
                           edge_angle=edge_angle, h_max=h_max, stability=False)
        seconds = time.perf_counter() - t
    events = [(h["iteration"], h["remesh"]["reason"]) for h in r.history if "remesh" in h]
    return {"seed": seed, "edge_angle": edge_angle, "h_max": h_max, "status": r.status, "iterations": r.iterations,
            "vertices": r.mesh.n_vertices, "e": r.e, "seconds": seconds, "events": events,
            "min_angle_deg": r.quality["min_angle_deg"], "message": r.message}


def seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", default="0-11")
    ap.add_argument("--size-fields", default="0.3:0.35,0.25:0.35,0.2:0.25")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    fields = [tuple(float(x) for x in f.split(":")) for f in args.size_fields.split(",")]
    jobs = [(s, ea, hm) for ea, hm in fields for s in seeds(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run, jobs))
    print(f"machine: {machine()}\n")
    print("| edge_angle | h_max | converged | iterations (converged) | e (converged) | e against the surface of revolution |")
    print("|---|---|---|---|---|---|")
    for ea, hm in fields:
        mine = [r for r in rows if (r["edge_angle"], r["h_max"]) == (ea, hm)]
        ok = [r for r in mine if r["status"] == "converged"]
        its = f"{min(r['iterations'] for r in ok)}-{max(r['iterations'] for r in ok)}" if ok else "-"
        es = [r["e"] for r in ok]
        span = f"{min(es):.6f}-{max(es):.6f}" if ok else "-"
        rel = f"{min(es) / SURFACE_OF_REVOLUTION_E - 1:+.1e} to {max(es) / SURFACE_OF_REVOLUTION_E - 1:+.1e}" if ok else "-"
        print(f"| {ea:g} | {hm:g} | {len(ok)} of {len(mine)} | {its} | {span} | {rel} |")
    print("\n| edge_angle | h_max | seed | status | iterations | vertices | e | s | events |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ev = ", ".join(f"{i} {why[0]}" for i, why in r["events"])
        print(f"| {r['edge_angle']:g} | {r['h_max']:g} | {r['seed']} | {r['status']} | {r['iterations']} | "
              f"{r['vertices']} | {r['e']:.6f} | {r['seconds']:.0f} | {ev} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "rotated_starts.json.tmp"
    tmp.write_text(json.dumps({"machine": machine(), "rows": rows}, indent=1))
    tmp.replace(out / "rotated_starts.json")


if __name__ == "__main__":
    main()
