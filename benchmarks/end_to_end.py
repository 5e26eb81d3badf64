"""What a user does with a big mesh, timed end to end: build the Mesh from arrays (validation and
topology), then mean curvature, then bending energy (the state is solved once: the second call
reuses it). Against libigl doing its part of the same job from the same arrays, in the same run.

    python benchmarks/end_to_end.py [--levels 7,8] [--repeat 3] [--out benchmarks/results] [--keep-freed-memory]

Rows: structured and irregular icospheres (level 8: 1.3M faces), and the irregular one with its
vertices renumbered at random ("scrambled": what a mesh from another tool often looks like, with
no locality in its numbering; ``--kinds`` picks rows). Columns: Mesh construction
alone; end to end for the regularized (default) and lumped estimators; libigl's cotangent H and
its energy (cotmatrix + Voronoi massmatrix, no validation of the mesh); ratios to libigl (of the
medians, and the range of the ratios within a round); the peak Python heap of the regularized job
(tracemalloc). Medians of --repeat rounds, each of which runs every job once, interleaved; BLAS
one thread.
Writes end_to_end.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from common import have_igl, igl_cotan_job, machine, median_time, peak_mib


def user_job(V, F, method):
    def run():
        mesh = helfrich.Mesh(V, F)
        helfrich.mean_curvature(mesh, method)
        return helfrich.bending_energy(mesh, method=method)
    return run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--levels", default="7,8")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--kinds", default="icosphere,irregular,scrambled")
    ap.add_argument("--keep-freed-memory", action="store_true",
                    help="call helfrich.keep_freed_memory() first, as the command-line tools do")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    kept = helfrich.keep_freed_memory() if args.keep_freed_memory else False
    igl_here = have_igl()
    rows = []
    with threadpool_limits(1):
        for s in (int(x) for x in args.levels.split(",")):
            for kind in args.kinds.split(","):
                m = helfrich.icosphere(s) if kind == "icosphere" else helfrich.irregular_icosphere(s, seed=1)
                V, F = np.array(m.vertices), np.array(m.faces)
                del m
                if kind == "scrambled":
                    perm = np.random.default_rng(0).permutation(V.shape[0])
                    V, F = V[perm], np.argsort(perm)[F]
                jobs = {"mesh_s": lambda: helfrich.Mesh(V, F), "regularized": user_job(V, F, "regularized"),
                        "lumped": user_job(V, F, "lumped")}
                if igl_here:
                    jobs["igl"] = igl_cotan_job(V, F)
                # interleaved rounds, each job once per round: the machine's slow and fast phases
                # (tens of seconds, +-30 %) then meet every job alike
                times = {name: [] for name in jobs}
                for _ in range(args.repeat):
                    for name, job in jobs.items():
                        times[name].append(median_time(job, 1))
                row = {"mesh": kind, "faces": int(F.shape[0]), **{k: statistics.median(v) for k, v in times.items()}}
                if igl_here:
                    for method in ("regularized", "lumped"):
                        ratios = [a / b for a, b in zip(times[method], times["igl"])]
                        row[f"{method}_over_igl_rounds"] = [min(ratios), max(ratios)]
                row["rounds"] = times
                row["peak_MiB"] = peak_mib(user_job(V, F, "regularized"))
                rows.append(row)
                print(row, flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "end_to_end.json").write_text(json.dumps({"meta": machine(keep_freed_memory=kept, repeat=args.repeat), "rows": rows}, indent=1))
    print()
    print("| mesh | faces | Mesh() s | regularized end to end s | lumped end to end s | peak MiB |"
          + (" libigl s | regularized / libigl | per round | lumped / libigl | per round |" if igl_here else ""))
    print("|---|---|---|---|---|---|" + ("---|---|---|---|---|" if igl_here else ""))
    for r in rows:
        line = (f"| {r['mesh']} | {r['faces']} | {r['mesh_s']:.2f} | {r['regularized']:.2f} | {r['lumped']:.2f} | "
                f"{r['peak_MiB']:.0f} |")
        if igl_here:
            lo, hi = r["regularized_over_igl_rounds"]
            lo2, hi2 = r["lumped_over_igl_rounds"]
            line += (f" {r['igl']:.2f} | {r['regularized'] / r['igl']:.1f} | {lo:.1f}-{hi:.1f} |"
                     f" {r['lumped'] / r['igl']:.1f} | {lo2:.1f}-{hi2:.1f} |")
        print(line)


if __name__ == "__main__":
    main()
