"""Which lifting should be the default? Energy error of every curvature variant on
structured and irregular spheres, ellipsoids and tori, against exact values.

    python benchmarks/curvature_variants.py [--max-vertices 170000] [--out benchmarks/results]

Prints a Markdown table, writes curvature_variants.json and curvature_variants.png.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path


import helfrich

INT_H2 = {"sphere": 4 * math.pi, "ellipsoid": 14.5942487477, "torus": 31.4048888984}
SIZES = (2_500, 10_000, 40_000, 160_000)


def make(family, kind, nv, seed=11):
    return helfrich.generators.reference_surface(family, nv, irregular=kind == "irregular", seed=seed)


VARIANTS = [("regularized", 0.1), ("regularized", 0.05), ("regularized", 0.2), ("consistent", None),
            ("lumped", None), ("cotan", None)]


def label(method, c):
    return f"{method} c={c}" if c is not None else method


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--max-vertices", type=int, default=170_000)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for kind in ("structured", "irregular"):
        for family in INT_H2:
            for nv in [n for n in SIZES if n <= args.max_vertices]:
                m = make(family, kind, nv)
                for method, c in VARIANTS:
                    t = time.perf_counter()
                    W = helfrich.bending_energy(m, method=method, smoothing=c or 0.1)
                    dt = time.perf_counter() - t
                    rows.append({"kind": kind, "family": family, "n_vertices": m.n_vertices, "method": label(method, c),
                                 "rel_error": W / (2 * INT_H2[family]) - 1, "seconds": dt})
    (out / "curvature_variants.json").write_text(json.dumps(rows, indent=1))
    labels = [label(*v) for v in VARIANTS]
    print("| mesh | vertices | " + " | ".join(labels) + " |")
    print("|---|---|" + "---|" * len(labels))
    keys = sorted({(r["kind"], r["family"], r["n_vertices"]) for r in rows}, key=lambda k: (k[0], k[1], k[2]))
    for k in keys:
        cells = {r["method"]: r["rel_error"] for r in rows if (r["kind"], r["family"], r["n_vertices"]) == k}
        print(f"| {k[0]} {k[1]} | {k[2]} | " + " | ".join(f"{cells[l]:+.1e}" for l in labels) + " |")
    chart(rows, labels, out / "curvature_variants.png")


def chart(rows, labels, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), sharex=True, sharey=True)
    for i, kind in enumerate(("structured", "irregular")):
        for j, family in enumerate(INT_H2):
            ax = axes[i, j]
            for lab in labels:
                pts = sorted((r["n_vertices"], abs(r["rel_error"])) for r in rows
                             if r["kind"] == kind and r["family"] == family and r["method"] == lab)
                if pts:
                    ax.loglog(*zip(*pts), "o-", label=lab, lw=2.5 if lab == "regularized c=0.1" else 1)
            ax.set_title(f"{kind} {family}")
            ax.grid(True, which="both", alpha=0.3)
            if i == 1:
                ax.set_xlabel("vertices")
            if j == 0:
                ax.set_ylabel("|relative energy error|")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Bending energy error of the curvature variants (exact values from references.md)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
