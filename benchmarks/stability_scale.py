"""The stability check on fine meshes: the projected preconditioner and fixed step against the defaults.

    python benchmarks/stability_scale.py [--resolution 4] [--levels 2] [--old-max-vertices 50000]
                                         [--out benchmarks/results]

Relaxes the (1, 1, 2) ellipsoid at v = 0.8 (L-BFGS, stability off), then Loop-subdivides and
relaxes each finer level with Newton, as ``relax_coarse_to_fine`` does. On every level it runs
``helfrich.stability`` (k = STABILITY_MODES, the run's multipliers) twice:

* "as it was": the check before 2026-12-24, every rotation's normal field excluded (normalized,
  however small), the preconditioner T projected onto the complement of the excluded fields
  and a fixed difference step of 1e-4 edges;
* "projected": rotations about an axis of symmetry no longer excluded (``ROTATION_TOL``), T
  projected, and ``helfrich.hessian.balanced_relative_step``;
* "deflated only": T deflated T-orthogonally off the excluded fields, without the coarse space,
  and the balanced step;
* "default": the deflated T with the coarse space, and the balanced step.

Then the same four on the saddle that Newton reaches from ``torus(1.6, 1.0, 48)`` at v = 0.75
(3696 vertices, two negative modes), where the deflated model alone does not converge.

It also gives each preconditioner's largest eigenvalue on the complement (power iteration, 40
steps), the conditioning that decides LOBPCG's rate. All but the default are skipped
above ``--old-max-vertices`` (the check as it was: 1220 s at 163842 vertices without a verdict,
RESULTS.md). Prints a
Markdown table and writes stability_scale.json. One BLAS thread; one process, so the ratios
are what counts.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import helfrich
from helfrich import spectrum
from helfrich.hessian import LagrangianHessian, balanced_relative_step
from helfrich.optimize import STABILITY_MODES
from helfrich.remesh import loop_subdivide, quality
from common import machine


class _Projected(spectrum._ReducedProblem):
    """The preconditioner as it was: T R, left to LOBPCG to project."""

    def preconditioner(self, R):
        return self._inverse_biharmonic(R.reshape(self.n, -1))


class _DeflatedOnly(spectrum._ReducedProblem):
    """T_P without the coarse space."""

    def preconditioner(self, R):
        return self._deflated(R.reshape(self.n, -1))


class _AsItWas(_Projected):
    """T projected, and every rotation's normal field excluded, normalized, however small."""

    def _excluded(self, mesh, constraint_gradients):
        X, nrm = mesh.vertices - mesh.vertices.mean(axis=0), self.normals
        cols = [np.einsum("id,id->i", c, nrm) / self.s for c in constraint_gradients]
        cols += [self.s * nrm[:, d] for d in range(3)]
        cols += [self.s * np.einsum("id,id->i", np.cross(np.eye(3)[d], X), nrm) for d in range(3)]
        Y = np.stack(cols, axis=1)
        Q, sv, _ = np.linalg.svd(Y / np.linalg.norm(Y, axis=0), full_matrices=False)
        return Q[:, sv > 1e-8 * sv[0]]


VARIANTS = {"as it was": (_AsItWas, 1e-4), "projected": (_Projected, None), "deflated only": (_DeflatedOnly, None),
            "default": (spectrum._ReducedProblem, None)}


def largest_preconditioned(prob, steps=40):
    x = prob.project(np.random.default_rng(1).standard_normal((prob.n, 1)))
    mu = 0.0
    for _ in range(steps):
        y = prob.project(prob.preconditioner(prob.operator(x)))
        mu = float(np.linalg.norm(y))
        x = y / mu
    return mu


def check(mesh, result, variant):
    problem, step = VARIANTS[variant]
    saved = spectrum._ReducedProblem
    spectrum._ReducedProblem = problem  # stability() builds its problem by this name
    try:
        t = time.perf_counter()
        st = helfrich.stability(mesh, result.options, k=STABILITY_MODES, multipliers=result.multipliers,
                                relative_step=step)
        seconds = time.perf_counter() - t
    finally:
        spectrum._ReducedProblem = saved
    hess = LagrangianHessian(mesh, result.options, result.multipliers,
                             step if step is not None else balanced_relative_step(mesh))
    mu = largest_preconditioned(problem(mesh, hess, result.options.kappa_b))
    return {"variant": variant, "vertices": mesh.n_vertices, "checked": st.checked, "stable": st.stable,
            "iterations": st.iterations, "seconds": seconds, "step": hess.relative_step,
            "lowest": [float(x) for x in st.eigenvalues / st.unit],
            "largest_residual": float(np.nanmax(st.residuals)), "largest_preconditioned": mu}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=int, default=4)
    ap.add_argument("--levels", type=int, default=2)
    ap.add_argument("--old-max-vertices", type=int, default=50000)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    rows = []
    with threadpool_limits(1):
        result = helfrich.relax(helfrich.ellipsoid(1, 1, 2, resolution=args.resolution), reduced_volume=0.8,
                                stability=False)
        for level in range(args.levels + 1):
            if level:
                result = helfrich.relax(loop_subdivide(result.mesh), result.options.replace(optimizer="newton"),
                                        stability=False)
            for variant in VARIANTS:
                if variant != "default" and result.mesh.n_vertices > args.old_max_vertices:
                    continue
                rows.append({"case": "prolate v = 0.8", **check(result.mesh, result, variant),
                             "relax_status": result.status, "min_angle_deg": quality(result.mesh)["min_angle_deg"]})
                print(rows[-1], flush=True)
        saddle = helfrich.relax(helfrich.torus(1.6, 1.0, 48), reduced_volume=0.75, optimizer="newton", stability=False)
        for variant in VARIANTS:
            rows.append({"case": "torus saddle v = 0.75", **check(saddle.mesh, saddle, variant),
                         "relax_status": saddle.status, "min_angle_deg": quality(saddle.mesh)["min_angle_deg"]})
            print(rows[-1], flush=True)
    print("| case | vertices | check | step (edges) | largest eigenvalue of the preconditioned operator "
          "| LOBPCG iterations | largest residual | verdict | lowest eigenvalues (κ_b/R0⁴) | s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        verdict = ("stable" if r["stable"] else "unstable") if r["checked"] else "none"
        print(f"| {r['case']} | {r['vertices']} | {r['variant']} | {r['step']:.2g} | {r['largest_preconditioned']:.3g} "
              f"| {r['iterations']} "
              f"| {r['largest_residual']:.1e} | {verdict} | {', '.join(f'{x:.3f}' for x in r['lowest'])} "
              f"| {r['seconds']:.1f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "stability_scale.json").write_text(json.dumps({"machine": machine(), "args": vars(args), "rows": rows},
                                                         indent=2))


if __name__ == "__main__":
    main()
