"""Time of mean curvature + bending energy from 10^4 to >10^6 faces, and the same job
done by libigl's compiled cotangent mean curvature in the same run.

    python benchmarks/curvature_speed.py [--max-faces 1400000] [--repeat 5] [--out benchmarks/results]

BLAS is limited to one thread for the whole run (threadpoolctl), as helfrich does inside
its solvers. Timings are medians of ``--repeat`` runs; ratios are per size, same run.
Prints a Markdown table and writes curvature_speed.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from common import have_igl, igl_cotan_job, machine, median_time, peak_mib


def helfrich_job(mesh, method):
    def run():
        st = helfrich.curvature_state(mesh, method, cache=False)  # a timing: solve afresh every repeat
        helfrich.energy(mesh, state=st)
        return st.kappa
    return run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--max-faces", type=int, default=1_400_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    igl_here = have_igl()
    rows = []
    with threadpool_limits(1):
        for s in range(5, 9):
            for kind in ("icosphere", "irregular"):
                mesh = helfrich.icosphere(s) if kind == "icosphere" else helfrich.irregular_icosphere(s, seed=1)
                if mesh.n_faces > args.max_faces:
                    continue
                helfrich_job(mesh, "regularized")()  # warm caches (topology pattern)
                row = {"mesh": kind, "faces": mesh.n_faces}
                for method in ("regularized", "consistent", "lumped"):
                    row[method] = median_time(helfrich_job(mesh, method), args.repeat)
                row["peak_MiB"] = peak_mib(helfrich_job(mesh, "regularized"))
                if igl_here:
                    row["igl_cotan"] = median_time(igl_cotan_job(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
                                                   args.repeat)
                rows.append(row)
                print(row, flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = machine(repeat=args.repeat)
    (out / "curvature_speed.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print()
    print("| mesh | faces | regularized s | s per 1M faces | consistent s | lumped s | peak MiB |"
          + (" libigl cotan s | regularized / libigl |" if igl_here else ""))
    print("|---|---|---|---|---|---|---|" + ("---|---|" if igl_here else ""))
    for r in rows:
        line = (f"| {r['mesh']} | {r['faces']} | {r['regularized']:.3f} | {r['regularized'] / r['faces'] * 1e6:.2f} | "
                f"{r['consistent']:.3f} | {r['lumped']:.3f} | {r['peak_MiB']:.0f} |")
        if igl_here:
            line += f" {r['igl_cotan']:.3f} | {r['regularized'] / r['igl_cotan']:.1f} |"
        print(line)


if __name__ == "__main__":
    main()
