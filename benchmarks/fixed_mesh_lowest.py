"""Where a fixed-mesh run ends against the lowest energy it passed through at its targets.

    python benchmarks/fixed_mesh_lowest.py [--resolutions 3,4] [--volumes 0.95,0.9,0.8,0.7,0.6]
                                           [--workers 2] [--out benchmarks/results] [--name NAME]

Each case is ``helfrich.relax`` with default options (L-BFGS, scheduled redistributions, the
stability check) from the branch starts of the sweeps (``helfrich.generators.branch_start``,
prolate and oblate) and from two ellipsoids, the (1, 1, 2) prolate at v = 0.8 and the
(1, 1, 0.35) oblate at v = 0.6, at each icosphere resolution. One BLAS thread per worker.

Per run: status, iterations, seconds, the final e, how far it ends above the lowest energy at
the targets of its history (``helfrich.testing.lowest_on_last_mesh``: the iterates and the
states just before each redistribution; relative, 0 when it ends there), what the run did at
its end (polished from that state, returned to its converged state, or neither), the branch,
the smallest angle, and e against the surface of revolution of its branch at that v
(``results/axisymmetric_references.json``, ``python benchmarks/axisymmetric_references.py``).
Writes ``<out>/<name>.json`` (default name ``fixed_mesh_lowest``).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from helfrich.generators import branch_start
from helfrich.testing import lowest_on_last_mesh
from common import machine

REFERENCES = Path(__file__).parent / "results" / "axisymmetric_references.json"


def cases(resolutions, volumes):
    out = []
    for res in resolutions:
        out += [("prolate", v, res) for v in volumes] + [("oblate", v, res) for v in volumes]
        out += [("ellipsoid 1,1,2", 0.8, res), ("ellipsoid 1,1,0.35", 0.6, res)]
    return out


def start(name: str, v: float, res: int) -> helfrich.Mesh:
    if name.startswith("ellipsoid"):
        a, b, c = (float(x) for x in name.split()[1].split(","))
        return helfrich.ellipsoid(a, b, c, resolution=res)
    return branch_start(name, v, res)


def run(case):
    name, v, res = case
    with threadpool_limits(1):
        mesh = start(name, v, res)
        t = time.perf_counter()
        r = helfrich.relax(mesh, reduced_volume=v)
        seconds = time.perf_counter() - t
    lowest = lowest_on_last_mesh(r.history)
    if r.polished_from is not None:
        end = f"polished from {r.polished_from}"
    elif r.returned_iteration is not None:
        end = f"returned {r.returned_iteration}"
    else:
        end = "-"
    return {"start": name, "v": v, "resolution": res, "vertices": r.mesh.n_vertices, "status": r.status,
            "iterations": r.iterations, "seconds": seconds, "e": r.e, "energy": r.energy,
            "above_lowest": (r.energy - lowest) / abs(lowest), "end": end, "branch": r.branch,
            "min_angle_deg": r.quality["min_angle_deg"], "message": r.message}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolutions", default="3,4")
    ap.add_argument("--volumes", default="0.95,0.9,0.8,0.7,0.6")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--name", default="fixed_mesh_lowest")
    args = ap.parse_args(argv)
    todo = cases([int(x) for x in args.resolutions.split(",")], [float(x) for x in args.volumes.split(",")])
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run, todo))
    refs = {}
    if REFERENCES.exists():
        for row in json.loads(REFERENCES.read_text())["rows"]:
            if row["case"] == "c0=0":
                for branch in ("prolate", "oblate"):
                    refs[(branch, round(row["v"], 4))] = row[branch]["energy"]
    print("| start | v | vertices | status | iterations | s | e | above its lowest | end | branch | e / surface of "
          "revolution - 1 | smallest angle |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ref = refs.get((r["branch"], round(r["v"], 4)))
        r["e_vs_surface_of_revolution"] = None if ref is None else r["e"] / ref - 1
        rel = "—" if ref is None else f"{100 * r['e_vs_surface_of_revolution']:+.3f} %"
        print(f"| {r['start']} | {r['v']:g} | {r['vertices']} | {r['status']} | {r['iterations']} | {r['seconds']:.1f} | "
              f"{r['e']:.6f} | {r['above_lowest']:.1e} | {r['end']} | {r['branch']} | {rel} | {r['min_angle_deg']:.1f}° |")
    out = Path(args.out) / f"{args.name}.json"
    out.write_text(json.dumps({"machine": machine(workers=args.workers), "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
