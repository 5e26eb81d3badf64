"""Pointwise H of the local fits on noisy meshes: the irregular (1, 1.5, 0.8) ellipsoid with
vertices moved along their normals by Gaussian noise of standard deviation sigma (in units of
the mesh size h = sqrt(|S| / m)), relative L2 error of H against the exact one, for several
fit degrees and ring counts and the regularized lifting.

    python benchmarks/fit_noise.py [--vertices 40962] [--sigmas 0,0.001,0.01] [--seed 0]

Writes results/fit_noise.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from pathlib import Path

import numpy as np

import helfrich
from helfrich.geometry import vertex_areas, vertex_normals
from helfrich.reference_data import exact_mean_curvature
from common import machine

FITS = ((4, 2), (3, 2), (2, 2), (2, 3), (2, 4))


def rel_l2(mesh, H, exact):
    A = vertex_areas(mesh.vertices, mesh.faces)
    return math.sqrt(np.sum(A * (H - exact) ** 2) / np.sum(A * exact**2))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vertices", type=int, default=40962)
    ap.add_argument("--sigmas", default="0,0.001,0.01")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    clean = helfrich.generators.reference_surface("ellipsoid", args.vertices, irregular=True, seed=11)
    h = math.sqrt(clean.area / clean.n_faces)
    normals = vertex_normals(clean.vertices, clean.faces)
    exact = exact_mean_curvature("ellipsoid", clean.vertices)  # of the unperturbed points
    rng = np.random.default_rng(args.seed)
    rows = []
    for sigma in (float(s) for s in args.sigmas.split(",")):
        moved = clean.vertices + sigma * h * rng.standard_normal(clean.n_vertices)[:, None] * normals
        mesh = helfrich.Mesh(moved, clean.faces)
        row = {"sigma_over_h": sigma}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", helfrich.UnresolvedPatchWarning)
            for degree, rings in FITS:
                row[f"fit_degree{degree}_rings{rings}"] = rel_l2(mesh, helfrich.fit_curvature(mesh, degree, rings).mean, exact)
        row["regularized"] = rel_l2(mesh, helfrich.mean_curvature(mesh), exact)
        rows.append(row)
        print(row, flush=True)
    keys = [k for k in rows[0] if k != "sigma_over_h"]
    table = "| sigma / h | " + " | ".join(keys) + " |\n|" + "---|" * (len(keys) + 1) + "\n"
    table += "".join(f"| {r['sigma_over_h']:g} | " + " | ".join(f"{r[k]:.1e}" for k in keys) + " |\n" for r in rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fit_noise.json").write_text(json.dumps({"meta": machine(vertices=clean.n_vertices, seed=args.seed),
                                                     "rows": rows}, indent=1))
    (out / "fit_noise.md").write_text(table)
    print("\n" + table)


if __name__ == "__main__":
    main()
