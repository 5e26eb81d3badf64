"""The method paper's spontaneous-curvature examples, H0 = 1.2 and 1.5 on a unit vesicle
(Seifert's c0 = 2.4 and 3.0), where Seifert, Berndl and Lipowsky (1991) have pears and buds.

    python benchmarks/pears.py [--H0 1.2,1.5] [--volumes 0.8,0.75,0.72] [--start pear]
                               [--via 0.72] [--edge-angle 0.1] [--h-max 0.15] [--modes 192]
                               [--workers 1] [--name pears]
                               [--out benchmarks/results]

``--start pear``: each point relaxes the pear start ``generators.budded_pear(v)`` (two spheres
joined by a neck) with A = 4 pi, adaptive meshes (h_min = 0.005), Newton steps, at most 600
iterations, no stability check. ``--start prolate``: from the (1, 1, 2) ellipsoid at 2562
vertices, fixed mesh, L-BFGS, at most 3000 iterations, with the stability check and its escape
from saddles (so that a prolate unstable to a pear leaves it). ``--start prolate-adaptive``:
the prolate from that ellipsoid (fixed mesh, L-BFGS) relaxed at v = ``--via`` (where it is still
stable), then relaxed to each target v on an adaptive mesh (h_min = 0.005) with Newton steps,
at most 400 iterations, no stability check: the continuation that follows the branch past the
end of the fixed mesh's reach, into the neck it forms. One BLAS thread per worker.
Records status, branch found, e, the neck and, for budded ends, the two-sphere limit energy.
A run that ends with an open neck is compared with the surface of revolution at its (H0, v)
(helfrich.axisymmetric, ``--modes`` sine modes, continued from its budded start: Seifert's
pear branch at c0 = 2.4, no code shared with the meshes): its energy, its neck, and the mean and
largest distance of the mesh's vertices from it (the mesh scaled to A = 4 pi, placed by
AxisymmetricShape.project).
References (read off Seifert's figures, about +-0.01 in e): c0 = 2.4: prolates e ~ 0.109
(v 0.90), 0.123 (0.80), 0.109 (0.75), pears for 0.706 < v < 0.80, a second prolate branch with
e ~ 0.037 at v ~ 0.70; c0 = 3.0: prolates e ~ 0.283 (0.85), 0.259 (0.80), 0.211 (0.75), a
dumbbell-like branch ending near v ~ 0.706 at e ~ 0.011. Writes NAME.json.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from helfrich.axisymmetric import axisymmetric_shape
from helfrich.branches import find_neck
from helfrich.generators import budded_pear
from common import account, machine


def _waist(mesh) -> dict | None:
    """The open neck of a converged pear or dumbbell (``find_neck``): radius and each side's
    reduced volume, or None."""
    neck = find_neck(mesh)
    if neck is None:
        return None
    return {"radius": neck.radius, "reduced_volumes": [c["reduced_volume"] for c in neck.compartments]}


def revolution(H0: float, v: float, modes: int):
    """The axisymmetric equilibrium reached from the budded start at (H0, v), R0 = 1: continued
    from 96 modes to ``modes`` (a narrow waist converges slowly in the sine modes)."""
    return axisymmetric_shape(v, axisymmetric_shape(v, "budded", H0=H0, modes=96), H0=H0, modes=modes)


def against_revolution(mesh, H0: float, v: float, modes: int) -> dict:
    """Energy, waist and vertex distances of the surface of revolution at (H0, v) against ``mesh``,
    and under "effective" the same against the one at the smooth surface's shifted constraints
    (``common.account``, whose projection onto this shape gives the distances)."""
    shape = revolution(H0, v, modes)
    effective = account(shape, mesh, v, H0, modes)
    return {"modes": modes, "branch": shape.branch, "e": shape.energy, "success": shape.success,
            "neck": shape.neck_radius, "distance_mean": effective["shape_distance_mean"],
            "distance_max": effective["shape_distance_max"], "effective": effective}


def run(job) -> dict:
    H0, v, start, via, modes, size = job  # size: the adaptive meshes' edge_angle and h_max
    t = time.perf_counter()
    with threadpool_limits(1):
        if start == "pear":
            r = helfrich.relax(budded_pear(v), reduced_volume=v, H0=H0, area=4 * math.pi, adaptive=True, h_min=0.005,
                               optimizer="newton", max_iter=600, **size, stability=False)
        elif start == "prolate-adaptive":
            r0 = helfrich.relax(helfrich.ellipsoid(1, 1, 2, resolution=4), reduced_volume=via, H0=H0,
                                area=4 * math.pi, max_iter=3000, stability=False)
            if r0.status != "converged":
                raise RuntimeError(f"the prolate at v = {via} did not converge ({r0.status}): choose another --via")
            r = helfrich.relax(r0.mesh, reduced_volume=v, H0=H0, area=4 * math.pi, adaptive=True, h_min=0.005,
                               optimizer="newton", max_iter=400, **size, stability=False)
        else:
            r = helfrich.relax(helfrich.ellipsoid(1, 1, 2, resolution=4), reduced_volume=v, H0=H0, area=4 * math.pi,
                               max_iter=3000)
    seconds = time.perf_counter() - t
    waist = _waist(r.mesh)
    return {"H0": H0, "v": v, "start": start, **({} if start == "prolate" else size), "status": r.status,
            "branch": r.branch, "iterations": r.iterations,
            "seconds": seconds, "vertices": r.mesh.n_vertices, "e": r.e,
            "min_angle_deg": r.quality["min_angle_deg"], "neck": r.neck, "waist": waist,
            "lowest_reduced_eigenvalues": None if r.stability is None else [float(x) for x in r.stability.reduced[:3]],
            "n_negative": None if r.stability is None else int(r.stability.n_negative),
            "escapes": len(r.escapes),
            # an open neck only: a closed one's reference is the two-sphere limit in "neck"
            "revolution": (against_revolution(r.mesh, H0, v, modes)
                           if waist is not None and r.status != "budded" and start != "prolate" else None)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--H0", default="1.2,1.5")
    ap.add_argument("--volumes", default="0.8,0.75,0.72")
    ap.add_argument("--start", default="pear", choices=["pear", "prolate", "prolate-adaptive"])
    ap.add_argument("--via", type=float, default=0.72, help="--start prolate-adaptive: v of the fixed-mesh prolate")
    ap.add_argument("--edge-angle", type=float, default=helfrich.RelaxOptions.edge_angle,
                    help="adaptive meshes: the size field's angle per edge")
    ap.add_argument("--h-max", type=float, default=helfrich.RelaxOptions.h_max,
                    help="adaptive meshes: the largest edge (R0 units)")
    ap.add_argument("--modes", type=int, default=192,
                    help="sine modes of the surfaces of revolution that open-necked results are compared with")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--name", default="pears", help="output stem: NAME.json")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    size = {"edge_angle": args.edge_angle, "h_max": args.h_max}
    jobs = [(float(H0), float(v), args.start, args.via, args.modes, size)
            for H0 in args.H0.split(",") for v in args.volumes.split(",")]
    rows = []
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for row in pool.imap(run, jobs):
            rows.append(row)
            print(row, flush=True)
            (out / f"{args.name}.json").write_text(json.dumps({"machine": machine(workers=args.workers), "rows": rows},
                                                              indent=2))
    print("| H0 | c0 | v | start | status | branch | iterations | s | vertices | e | open neck radius | two-sphere limit "
          "| revolution: e, neck | e against it | mean / max distance | shifted v | e against S_eff | "
          "S_eff neck | mean / max distance from S_eff |")
    print("|" + "---|" * 19)
    for r in rows:
        lim = f"{r['neck']['limit_e']:.4f} ({100 * r['neck']['e_over_limit']:+.1f} %)" if r["neck"] else "—"
        waist = f"{r['waist']['radius']:.3f}" if r.get("waist") else "—"
        rev = r.get("revolution")
        eff = rev["effective"] if rev else None
        cmp = (f"{rev['e']:.5f}, {rev['neck']:.4f} | {100 * (r['e'] / rev['e'] - 1):+.2f} % | "
               f"{rev['distance_mean']:.1e} / {rev['distance_max']:.1e} | {eff['v_eff']:.5f} | "
               f"{100 * (r['e'] / eff['e_eff'] - 1):+.2f} % | {eff['neck_eff']:.4f} | "
               f"{eff['distance_mean']:.1e} / {eff['distance_max']:.1e}") if rev else " | ".join("—" * 7)
        print(f"| {r['H0']:g} | {2 * r['H0']:g} | {r['v']:g} | {r['start']} | {r['status']} | {r['branch']} | {r['iterations']} | "
              f"{r['seconds']:.0f} | {r['vertices']} | {r['e']:.4f} | {waist} | {lim} | {cmp} |")


if __name__ == "__main__":
    main()
