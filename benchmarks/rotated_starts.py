"""How often an adaptive run converges when only the rounding changes: a start turned by random
rotations, relaxed on an adaptive mesh.

    python benchmarks/rotated_starts.py [--case prolate|discocyte|stomatocyte] [--optimizer lbfgs|newton]
                                        [--seeds 0-11] [--size-fields 0.3:0.35,0.25:0.35,0.2:0.25]
                                        [--workers 2] [--out benchmarks/results]

A rotation changes nothing but the rounding (seed 0: the start as generated). Each size field is
``edge_angle:h_max``; no stability check, one BLAS thread per worker. The cases:

- ``prolate`` (default): v = 0.85 from the 162-vertex icosphere, L-BFGS, at most 1500
  iterations, the three size fields above by default;
- ``discocyte``: v = 0.6 from the oblate branch start at resolution 2, Newton, at most 1500;
- ``stomatocyte``: v = 0.55 from the stomatocyte start with edges 0.16, Newton, at most 600.

``--optimizer`` runs a case with another optimizer (its file's name then ends in ``_<optimizer>``).

The last two default to the coarse size field 0.3:0.35 (the remeshing tests' own). Each e is
compared with the case's surface of revolution (helfrich.axisymmetric). Prints, per size field,
how many starts converged, their iterations and e, and one row per run (status, iterations,
final vertices, e, how far e ends above the lowest energy at the targets of the run's last mesh,
the remeshing events as iteration and reason); writes rotated_starts.json
(prolate) or rotated_starts_<case>.json, with the size fields appended to the name when they are
not the case's default (rotated_starts_discocyte_0.2-0.25.json).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from helfrich.generators import branch_start, stomatocyte
from helfrich.options import OPTIMIZERS
from helfrich.testing import lowest_on_last_mesh
from common import machine

@dataclass(frozen=True)
class Case:
    """One relaxation to repeat from rotated starts."""

    name: str
    reduced_volume: float
    optimizer: str
    max_iter: int
    size_fields: str  # the default --size-fields
    surface_of_revolution_e: float  # helfrich.axisymmetric at this v (docs/relax.md, tests/test_adapt.py)
    start: Callable[[float], helfrich.Mesh]  # the start mesh, given the reduced volume


CASES = {c.name: c for c in (
    Case("prolate", 0.85, "lbfgs", 1500, "0.3:0.35,0.25:0.35,0.2:0.25", 1.285676, lambda v: helfrich.icosphere(2)),
    Case("discocyte", 0.6, "newton", 1500, "0.3:0.35", 1.955680,
         lambda v: branch_start("oblate", v, resolution=2)),
    Case("stomatocyte", 0.55, "newton", 600, "0.3:0.35", 1.983866, lambda v: stomatocyte(v, edge=0.16)),
)}


def rotated_start(seed: int, case: Case = CASES["prolate"]):
    start = case.start(case.reduced_volume)
    if seed == 0:
        return start
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q[:, 0] *= np.sign(np.linalg.det(q))  # a rotation, not a reflection
    return start.with_vertices(start.vertices @ q.T)


def run(job):
    name, seed, edge_angle, h_max, optimizer = job
    case = CASES[name]
    with threadpool_limits(1):
        t = time.perf_counter()
        r = helfrich.relax(rotated_start(seed, case), reduced_volume=case.reduced_volume, max_iter=case.max_iter,
                           optimizer=optimizer, adaptive=True, edge_angle=edge_angle, h_max=h_max,
                           stability=False)
        seconds = time.perf_counter() - t
    events = [(h["iteration"], h["remesh"]["reason"]) for h in r.history if "remesh" in h]
    return {"case": name, "seed": seed, "edge_angle": edge_angle, "h_max": h_max, "status": r.status,
            "iterations": r.iterations, "vertices": r.mesh.n_vertices, "e": r.e, "branch": r.branch,
            "seconds": seconds, "events": events, "optimizer": optimizer,
            "above_lowest_on_last_mesh": r.energy / lowest_on_last_mesh(r.history) - 1,
            "min_angle_deg": r.quality["min_angle_deg"], "message": r.message}


def seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--case", choices=sorted(CASES), default="prolate")
    ap.add_argument("--optimizer", choices=OPTIMIZERS, default=None, help="the optimizer (default: the case's own)")
    ap.add_argument("--seeds", default="0-11")
    ap.add_argument("--size-fields", default=None, help="edge_angle:h_max pairs (default: the case's own)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    case = CASES[args.case]
    fields_text = args.size_fields or case.size_fields
    fields = [tuple(float(x) for x in f.split(":")) for f in fields_text.split(",")]
    optimizer = args.optimizer or case.optimizer
    jobs = [(case.name, s, ea, hm, optimizer) for ea, hm in fields for s in seeds(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run, jobs))
    print(f"case: {case.name}, v = {case.reduced_volume:g}, {optimizer}; machine: {machine()}\n")
    print("| edge_angle | h_max | converged | iterations (converged) | e (converged) "
          "| e against the surface of revolution |")
    print("|---|---|---|---|---|---|")
    for ea, hm in fields:
        mine = [r for r in rows if (r["edge_angle"], r["h_max"]) == (ea, hm)]
        ok = [r for r in mine if r["status"] == "converged"]
        its = f"{min(r['iterations'] for r in ok)}-{max(r['iterations'] for r in ok)}" if ok else "-"
        es = [r["e"] for r in ok]
        span = f"{min(es):.6f}-{max(es):.6f}" if ok else "-"
        ref = case.surface_of_revolution_e
        rel = f"{min(es) / ref - 1:+.1e} to {max(es) / ref - 1:+.1e}" if ok else "-"
        print(f"| {ea:g} | {hm:g} | {len(ok)} of {len(mine)} | {its} | {span} | {rel} |")
    print("\n| edge_angle | h_max | seed | status | branch | iterations | vertices | e | above the last mesh's lowest "
          "| s | events |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ev = ", ".join(f"{i} {why[0]}" for i, why in r["events"])
        print(f"| {r['edge_angle']:g} | {r['h_max']:g} | {r['seed']} | {r['status']} | {r['branch']} | "
              f"{r['iterations']} | {r['vertices']} | {r['e']:.6f} | {r['above_lowest_on_last_mesh']:.1e} | "
              f"{r['seconds']:.0f} | {ev} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "rotated_starts" + ("" if case.name == "prolate" else f"_{case.name}")
    if fields_text != case.size_fields:  # a run on other size fields keeps the default one's file
        name += "_" + fields_text.replace(":", "-").replace(",", "_")
    if optimizer != case.optimizer:
        name += f"_{optimizer}"
    name += ".json"
    tmp = out / (name + ".tmp")
    tmp.write_text(json.dumps({"machine": machine(), "case": case.name, "rows": rows}, indent=1))
    tmp.replace(out / name)


if __name__ == "__main__":
    main()
