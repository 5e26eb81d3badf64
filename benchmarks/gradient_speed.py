"""Cost of the shape gradient: energy alone against energy + gradient, 10^4 to >10^6 faces.

    python benchmarks/gradient_speed.py [--max-faces 1400000] [--repeat 3] [--method regularized] [--keep-freed-memory]

BLAS limited to one thread for the run. Medians of ``--repeat``; the ratio is per size in
the same run. Prints a Markdown table and writes gradient_speed.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from threadpoolctl import threadpool_limits

import helfrich
from common import machine, median_time




def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--max-faces", type=int, default=1_400_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--method", default="regularized")
    ap.add_argument("--keep-freed-memory", action="store_true",
                    help="call helfrich.keep_freed_memory() first, as the command-line tools do")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    kept = helfrich.keep_freed_memory() if args.keep_freed_memory else False
    kw = dict(H0=0.3, area=13.0, volume=4.0, c_A=1.0, c_V=1.0, method=args.method)
    rows = []
    with threadpool_limits(1):
        for s in range(5, 9):
            mesh = helfrich.irregular_icosphere(s, seed=1)
            if mesh.n_faces > args.max_faces:
                break
            helfrich.energy_and_gradient(mesh, **kw)  # build cached topology / patterns once
            # a fresh Mesh (same topology) per call: the state cached on a mesh would skip the solve
            e = median_time(lambda: helfrich.energy(mesh.with_vertices(mesh.vertices), **kw), args.repeat)
            g = median_time(lambda: helfrich.energy_and_gradient(mesh.with_vertices(mesh.vertices), **kw), args.repeat)
            rows.append({"faces": mesh.n_faces, "energy_s": e, "energy_gradient_s": g, "ratio": g / e,
                         "s_per_Mfaces": g / mesh.n_faces * 1e6})
            print(rows[-1], flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = machine(keep_freed_memory=kept, repeat=args.repeat, method=args.method)
    (out / f"gradient_speed_{args.method}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"\nmethod {args.method}, irregular icospheres\n")
    print("| faces | energy s | energy + gradient s | ratio | (energy + gradient) s per 1M faces |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['faces']} | {r['energy_s']:.3f} | {r['energy_gradient_s']:.3f} | {r['ratio']:.2f} | {r['s_per_Mfaces']:.2f} |")


if __name__ == "__main__":
    main()
