"""The c0 = 3 dumbbell branch (H0 = 1.5 on a unit vesicle): surfaces of revolution along v, and
adaptive meshes relaxed from the one at v = 0.70, whose open neck is a soft mode.

    python benchmarks/dumbbell.py [--edge-angles 0.2,0.1] [--h-max 0.15] [--max-iter 300] [--write-meshes]
                                  [--out benchmarks/results]

Part 1 continues the symmetric dumbbell of helfrich.axisymmetric from v = 0.70 down to 0.65 and
up towards 1/sqrt(2), where its neck closes, with the lowest eigenvalue of its second variation
at v = 0.70; Seifert, Berndl and Lipowsky (1991) give e ~ 0.057 at v = 0.65 and an end of the
branch near v = 0.706 at e ~ 0.011. Part 2 meshes the v = 0.70 shape (edges 0.06) and relaxes it
adaptively (Newton, h_min = 0.005) at each edge angle and h_max: the status, e against the
surface of revolution, the range of e over the last third of the run, the neck and the vertex
count; with --write-meshes each final mesh is written as dumbbell_ea<edge angle>_hmax<h_max>.vtu.

Part 3 accounts for each relaxed mesh's e. The run holds the polyhedron's area and volume, which
lie O(h^2) below those of the smooth surface through its vertices, and at this shape
de/dv is about -1 while e is 0.016, so the shift matters. Scaled to A = 4 pi and projected onto
the surface of revolution (AxisymmetricShape.project), the mesh's polyhedral area and reduced
volume give that shift for its own connectivity; the surface of revolution at the shifted
(v, H0 R0) is what the mesh can at best approximate ("effective"). Then: the mesh's distance
from that shape, each estimator's error on the mesh projected onto it, and the relaxed mesh's
own energies against it.
Writes dumbbell.md and dumbbell.json. One BLAS thread.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from helfrich.axisymmetric import axisymmetric_shape
from helfrich.branches import find_neck
from common import account, machine

H0 = 1.5
DOWN = (0.69, 0.68, 0.66, 0.65)
UP = (0.702, 0.704)


def branch(modes: int):
    """The dumbbell at v = 0.70 and its continuations, (v, shape) sorted by v."""
    start = axisymmetric_shape(0.70, "prolate", H0=H0, modes=96)
    at70 = axisymmetric_shape(0.70, start, H0=H0, modes=modes, eigenvalues=2)
    out = [(0.70, at70)]
    for side in (DOWN, UP):
        prev = at70
        for v in side:
            prev = axisymmetric_shape(v, prev, H0=H0, modes=modes)
            out.append((v, prev))
    return sorted(out, key=lambda p: p[0])


def relaxed(shape, edge_angle: float, max_iter: int, h_max: float = 0.15, out: Path | None = None) -> dict:
    t = time.perf_counter()
    r = helfrich.relax(shape.mesh(0.06), reduced_volume=0.70, H0=H0, adaptive=True, h_min=0.005, h_max=h_max,
                       edge_angle=edge_angle, optimizer="newton", max_iter=max_iter, stability=False)
    late = [h["e"] for h in r.history[2 * len(r.history) // 3:] if h["at_target"]]
    neck = find_neck(r.mesh)
    row = {"edge_angle": edge_angle, "h_max": h_max, "status": r.status, "iterations": r.iterations,
           "s": time.perf_counter() - t, "vertices": r.mesh.n_vertices, "e": r.e, "late_min": min(late),
           "late_median": sorted(late)[len(late) // 2], "neck": None if neck is None else neck.radius,
           "message": r.message}
    if out is not None:
        row["file"] = f"dumbbell_ea{edge_angle:g}_hmax{h_max:g}.vtu"
        helfrich.write(out / row["file"], r.mesh)
    row["mesh"] = r.mesh
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modes", type=int, default=160)
    ap.add_argument("--edge-angles", default="0.2,0.1")
    ap.add_argument("--h-max", default="0.15", help="comma-separated; every edge angle runs at each")
    ap.add_argument("--max-iter", type=int, default=300)
    ap.add_argument("--write-meshes", action="store_true", help="write each relaxed mesh to --out (a few MB)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    helfrich.keep_freed_memory()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    md = []
    with threadpool_limits(1):
        t = time.perf_counter()
        shapes = branch(args.modes)
        md += [f"Surfaces of revolution, {args.modes} modes ({time.perf_counter() - t:.0f} s):", "",
               "| v | e | neck / R0 | converged |", "|---|---|---|---|"]
        md += [f"| {v} | {s.energy:.6f} | {s.neck_radius:.4f} | {s.success} |" for v, s in shapes]
        at70 = dict(shapes)[0.70]
        md += ["", f"At v = 0.70 the lowest eigenvalues of the second variation: "
               + ", ".join(f"{x:.3g}" for x in at70.eigenvalues) + " κ_b/R0⁴.", "",
               "Adaptive meshes from it (edges 0.06, Newton, h_min = 0.005):", "",
               "| edge_angle | h_max | status | iterations | s | vertices | e | e / revolution − 1 | "
               "last third: min, median e | neck |",
               "|---|---|---|---|---|---|---|---|---|---|"]
        runs = []
        for ea in (float(x) for x in args.edge_angles.split(",")):
            for h_max in (float(x) for x in args.h_max.split(",")):
                r = relaxed(at70, ea, args.max_iter, h_max, out if args.write_meshes else None)
                runs.append(r)
                md.append(f"| {ea} | {h_max} | {r['status']} | {r['iterations']} | {r['s']:.0f} | {r['vertices']} | "
                          f"{r['e']:.6f} | {r['e'] / at70.energy - 1:+.2%} | {r['late_min']:.6f}, "
                          f"{r['late_median']:.6f} | {r['neck']:.4f} |")
                print(md[-1], flush=True)
        md += ["", "Where each relaxed mesh's e comes from (part 3; R = the relaxed mesh at A = 4π, S_eff = the "
               "surface of revolution at the smooth surface's constraints, P = R projected onto S_eff):", "",
               "| edge_angle | h_max | polyhedral area short by | v shift | S_eff: v, H0 R0 | e(S_eff) / e(0.70) − 1 | "
               "R to S_eff: mean, max | lumped: on P, on R | regularized: on P, on R |",
               "|---|---|---|---|---|---|---|---|---|"]
        for r in runs:
            a = account(at70, r.pop("mesh"), 0.70, H0, args.modes)
            r["account"] = a
            ee = a["e_eff"]
            md.append(f"| {r['edge_angle']} | {r['h_max']} | {a['area_short']:.2e} | {-a['dv']:+.2e} | "
                      f"{a['v_eff']:.6f}, {a['H0R0_eff']:.6f} | {ee / at70.energy - 1:+.2%} | "
                      f"{a['distance_mean']:.1e}, {a['distance_max']:.1e} | "
                      f"{a['lumped_projected'] / ee - 1:+.2%}, {a['lumped_relaxed'] / ee - 1:+.2%} | "
                      f"{a['regularized_projected'] / ee - 1:+.2%}, {a['regularized_relaxed'] / ee - 1:+.2%} |")
            print(md[-1], flush=True)
    text = "\n".join(md) + "\n"
    (out / "dumbbell.md").write_text(text)
    (out / "dumbbell.json").write_text(json.dumps({"machine": machine(), "shapes": {str(v): s.to_dict() for v, s in shapes},
                                                   "runs": runs}, indent=1))
    print(text)


if __name__ == "__main__":
    main()
