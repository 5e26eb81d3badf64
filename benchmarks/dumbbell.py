"""The c0 = 3 dumbbell branch (H0 = 1.5 on a unit vesicle): surfaces of revolution along v, and
adaptive meshes relaxed from the one at v = 0.70, whose open neck is a soft mode.

    python benchmarks/dumbbell.py [--edge-angles 0.2,0.1] [--max-iter 300] [--out benchmarks/results]

Part 1 continues the symmetric dumbbell of helfrich.axisymmetric from v = 0.70 down to 0.65 and
up towards 1/sqrt(2), where its neck closes, with the lowest eigenvalue of its second variation
at v = 0.70; Seifert, Berndl and Lipowsky (1991) give e ~ 0.057 at v = 0.65 and an end of the
branch near v = 0.706 at e ~ 0.011. Part 2 meshes the v = 0.70 shape (edges 0.06) and relaxes it
adaptively (Newton, h_min = 0.005) at each edge angle: the status, e against the surface of
revolution, the range of e over the last third of the run, the neck and the vertex count.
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
from common import machine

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


def relaxed(shape, edge_angle: float, max_iter: int) -> dict:
    t = time.perf_counter()
    r = helfrich.relax(shape.mesh(0.06), reduced_volume=0.70, H0=H0, adaptive=True, h_min=0.005,
                       edge_angle=edge_angle, optimizer="newton", max_iter=max_iter, stability=False)
    late = [h["e"] for h in r.history[2 * len(r.history) // 3:] if h["at_target"]]
    neck = find_neck(r.mesh)
    return {"edge_angle": edge_angle, "status": r.status, "iterations": r.iterations, "s": time.perf_counter() - t,
            "vertices": r.mesh.n_vertices, "e": r.e, "late_min": min(late), "late_median": sorted(late)[len(late) // 2],
            "neck": None if neck is None else neck.radius, "message": r.message}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modes", type=int, default=160)
    ap.add_argument("--edge-angles", default="0.2,0.1")
    ap.add_argument("--max-iter", type=int, default=300)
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
               "| edge_angle | status | iterations | s | vertices | e | e / revolution − 1 | last third: min, median e | neck |",
               "|---|---|---|---|---|---|---|---|---|"]
        runs = []
        for ea in (float(x) for x in args.edge_angles.split(",")):
            r = relaxed(at70, ea, args.max_iter)
            runs.append(r)
            md.append(f"| {ea} | {r['status']} | {r['iterations']} | {r['s']:.0f} | {r['vertices']} | {r['e']:.6f} | "
                      f"{r['e'] / at70.energy - 1:+.2%} | {r['late_min']:.6f}, {r['late_median']:.6f} | "
                      f"{r['neck']:.4f} |")
            print(md[-1], flush=True)
    text = "\n".join(md) + "\n"
    (out / "dumbbell.md").write_text(text)
    (out / "dumbbell.json").write_text(json.dumps({"machine": machine(), "shapes": {str(v): s.to_dict() for v, s in shapes},
                                                   "runs": runs}, indent=1))
    print(text)


if __name__ == "__main__":
    main()
