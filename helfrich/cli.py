"""Command line: ``helfrich-relax``.

The CLI parses, calls the library, reports and returns an exit code; the library never
exits. Errors in the input become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .curvature import DEFAULT_SMOOTHING, METHODS, curvature_state
from .energy import check_parameters, energy
from .errors import HelfrichError, MeshError
from .geometry import vertex_areas
from .io import SUPPORTED_READ, file_sha256, read, write, write_json, write_jsonl, write_text_atomic

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

GENERATORS = ("icosphere", "ellipsoid", "torus", "irregular-icosphere", "irregular-ellipsoid", "irregular-torus")


def _floats(text: str, count: int, name: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name} must be {count} comma-separated numbers, got {text!r}") from None
    if len(vals) != count or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"{name} must be {count} comma-separated positive numbers, got {text!r}")
    return vals


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="helfrich-relax",
        description=(
            "Canham-Helfrich-Evans bending energy of a closed triangle mesh. Conventions: "
            "H = (k1+k2)/2 > 0 on an outward sphere (H = 1/R); W = 2 kappa_b int (H - H0)^2 dA; "
            "e = W / (8 pi kappa_b) (1 for a sphere at H0 = 0); reduced volume "
            "v = 6 sqrt(pi) V / A^(3/2). Lengths are in the mesh's units."
        ),
        epilog=(
            "Examples:\n"
            "  helfrich-relax cell.vtu --reduced-volume 0.6 -o relaxed.vtu\n"
            "  helfrich-relax --generate ellipsoid --axes 1,1,2 --resolution 3 --reduced-volume 0.8\n"
            "  helfrich-relax cell.vtu --max-iter 0 -o cell-H.vtu     (curvature and energy only)\n"
            "Outputs: the mesh (VTU point data H, H_minus_H0, sigma, displacement, vertex_area), a JSON\n"
            "summary, a JSON-lines history and a checkpoint; all written atomically, never over the input.\n"
            "Exit codes: 0 converged (or evaluated), 1 run stopped otherwise (reason on stderr; outputs\n"
            "hold the last good mesh), 2 bad input or options, 130 interrupted (state saved; --resume)."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_argument_group("input (a file, or --generate)")
    src.add_argument("mesh", nargs="?", help=f"closed triangle mesh ({', '.join(sorted(SUPPORTED_READ))})")
    src.add_argument("--generate", choices=GENERATORS, help="use a generated mesh instead of a file")
    src.add_argument("--resolution", type=int, default=4,
                     help="icosphere subdivisions (vertices 10*4^s+2) or torus tube segments (default 4)")
    src.add_argument("--radius", type=_finite, default=1.0, help="sphere radius (default 1)")
    src.add_argument("--axes", type=lambda s: _floats(s, 3, "--axes"), default=(1.0, 1.5, 0.8),
                     help="ellipsoid semi-axes a,b,c (default 1,1.5,0.8)")
    src.add_argument("--radii", type=lambda s: _floats(s, 2, "--radii"), default=(3.0, 1.0),
                     help="torus radii R,r with r < R (default 3,1)")
    src.add_argument("--jitter", type=_finite, default=0.3,
                     help="irregular-*: tangential jitter in mean edge lengths (default 0.3)")
    src.add_argument("--seed", type=int, default=0, help="irregular-*: random seed (default 0)")

    phys = p.add_argument_group("physics")
    phys.add_argument("--kappa-b", type=_finite, default=1.0, help="bending modulus kappa_b > 0, energy units (default 1)")
    phys.add_argument("--H0", type=_finite, default=0.0,
                      help="spontaneous mean curvature H0 in 1/length, sign of H (Seifert's c0 = 2 H0 R0; default 0)")
    phys.add_argument("--reduced-volume", type=_finite,
                      help="target reduced volume v = 6 sqrt(pi) V / A^(3/2) in (0, 1] at the target area")
    phys.add_argument("--area", type=_finite, help="target area A0 (length^2; default: the input area)")
    phys.add_argument("--area-fraction", type=_finite, help="target area as a fraction of the input area")
    phys.add_argument("--volume", type=_finite, help="target volume V0 (length^3; default: the input volume)")
    phys.add_argument("--volume-fraction", type=_finite, help="target volume as a fraction of the input volume")
    phys.add_argument("--constraints", choices=("exact", "penalty"), default="exact",
                      help="exact area/volume (Lagrange multipliers, default) or the seed's penalties")
    phys.add_argument("--c-A", dest="c_A", type=_finite, default=0.0,
                      help="area penalty stiffness >= 0, energy/length^4 (penalty mode and evaluation; default 0)")
    phys.add_argument("--c-V", dest="c_V", type=_finite, default=0.0,
                      help="volume penalty stiffness >= 0, energy/length^6 (penalty mode and evaluation; default 0)")

    num = p.add_argument_group("discretization")
    num.add_argument("--method", choices=METHODS,
                     help="mean-curvature estimator. Default: 'lumped' when relaxing (coercive: wrinkles cost "
                          "energy), 'regularized' with --max-iter 0 (accurate on irregular meshes)")
    num.add_argument("--smoothing", type=_finite, default=DEFAULT_SMOOTHING,
                     help=f"dimensionless smoothing c of the regularized lifting, alpha = c h R0 (default {DEFAULT_SMOOTHING})")
    num.add_argument("--max-iter", type=int, default=2000,
                     help="relaxation iterations; 0 evaluates curvature and energy only (default 2000)")
    num.add_argument("--refine", type=int, default=0,
                     help="coarse-to-fine: after relaxing, Loop-subdivide and relax again up to N times (default 0)")
    num.add_argument("--accuracy", type=_finite,
                     help="with --refine: stop refining once the estimated relative error of e is below (e.g. 0.01)")
    num.add_argument("--optimizer", choices=("lbfgs", "gradient"), default="lbfgs",
                     help="L-BFGS in the H1 metric (default) or the seed's plain H1 gradient descent")
    num.add_argument("--max-step", type=_finite, default=0.3,
                     help="largest vertex move per iteration, in mean edge lengths (default 0.3; larger only costs "
                          "rejected trials)")
    num.add_argument("--gtol", type=_finite, default=1e-4,
                     help="stop when the dual norm of the constrained gradient (dimensionless) is below (default 1e-4)")
    num.add_argument("--ftol", type=_finite, default=1e-9,
                     help="... or the relative energy change over 10 iterations is below (default 1e-9)")

    out = p.add_argument_group("output")
    out.add_argument("-o", "--output", help="mesh with point data H, H-H0, vertex_area (VTU recommended; "
                     "default <input stem>-helfrich.vtu in the current folder)")
    out.add_argument("--summary", help="JSON summary (default: output path with .json)")
    out.add_argument("--snapshot", help="PNG picture of the result coloured by H (off-screen; needs a GL library, "
                     "see docs/getting-started.md)")
    out.add_argument("--views", default="iso,side", help="snapshot panels: comma-separated iso, top, side, end (default iso,side)")
    out.add_argument("--chart", help="PNG chart of the energy, reduced volume and gradient-norm history")
    out.add_argument("--history", help="per-iteration history as JSON lines (default: output path with .history.jsonl)")
    out.add_argument("--series", help="folder for a VTU time series with a .pvd index (off by default)")
    out.add_argument("--series-every", type=int, default=10, help="iterations between time-series frames (default 10)")
    out.add_argument("--checkpoint", help="resumable checkpoint (.npz; default: output path with .checkpoint.npz)")
    out.add_argument("--checkpoint-every", type=int, default=50, help="iterations between checkpoints (default 50)")
    out.add_argument("--resume", help="continue from a checkpoint written by an earlier run on the same input")
    out.add_argument("--progress", type=int, default=25, help="print a progress line every N iterations (default 25)")
    out.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--version", action="version", version=f"helfrich {__version__}")
    return p


def _load(args):
    from . import generators as g

    if args.mesh and args.generate:
        raise MeshError("give either a mesh file or --generate, not both")
    if args.mesh:
        return read(args.mesh), {"path": str(Path(args.mesh).resolve()), "sha256": file_sha256(args.mesh)}
    if not args.generate:
        raise MeshError("no input: give a mesh file or --generate KIND (see --help)")
    kind, s = args.generate, args.resolution
    R, r = args.radii
    make = {
        "icosphere": lambda: g.icosphere(s, args.radius),
        "ellipsoid": lambda: g.ellipsoid(*args.axes, resolution=s),
        "torus": lambda: g.torus(R, r, s),
        "irregular-icosphere": lambda: g.irregular_icosphere(s, args.radius, args.jitter, args.seed),
        "irregular-ellipsoid": lambda: g.irregular_ellipsoid(*args.axes, resolution=s, jitter=args.jitter, seed=args.seed),
        "irregular-torus": lambda: g.irregular_torus(R, r, s, args.jitter, args.seed),
    }[kind]
    params = {"generate": kind, "resolution": s, "radius": args.radius, "axes": list(args.axes),
              "radii": list(args.radii), "jitter": args.jitter, "seed": args.seed}
    return make(), params


def _summary_common(args, mesh, source, out, terms, status, message, iterations, t0, method, H):
    return {
        "status": status,
        "message": message,
        "version": __version__,
        "input": source,
        "output": str(Path(out).resolve()),
        "n_vertices": mesh.n_vertices,
        "n_faces": mesh.n_faces,
        "parameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(args).items()},
        "method": method,
        "smoothing": args.smoothing if method == "regularized" else None,
        "kappa_b": terms.kappa_b,
        "H0": terms.H0,
        "energy": terms.bending,
        "total": terms.total,
        "terms": terms.as_dict(),
        "e": terms.e,
        "area": terms.area,
        "volume": terms.volume,
        "reduced_volume": terms.reduced_volume,
        "iterations": iterations,
        "wall_time_s": time.perf_counter() - t0,
        "mean_curvature": {"min": float(H.min()), "max": float(H.max()), "mean": float(np.mean(H))},
    }


class _Series:
    """VTU frames every N iterations and a ParaView .pvd index, rewritten atomically."""

    def __init__(self, folder: Path, every: int):
        self.folder, self.every, self.frames = Path(folder), max(1, every), []
        self.folder.mkdir(parents=True, exist_ok=True)

    def __call__(self, it, mesh, rec):
        if it % self.every == 0:
            name = f"frame_{it:06d}.vtu"
            write(self.folder / name, mesh)
            self.frames.append((it, name))
            body = "".join(f'    <DataSet timestep="{i}" file="{n}"/>\n' for i, n in self.frames)
            text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                    f"{body}  </Collection>\n</VTKFile>\n")
            write_text_atomic(self.folder / "series.pvd", text)
        return False


def run(args) -> int:
    t0 = time.perf_counter()
    check_parameters(args.kappa_b, args.H0, args.area, args.volume, args.c_A, args.c_V)
    if args.max_iter < 0:
        raise ValueError(f"--max-iter must be >= 0, got {args.max_iter}")
    if args.reduced_volume is not None and not 0 < args.reduced_volume <= 1:
        raise ValueError(f"--reduced-volume must be in (0, 1] (1 is a sphere), got {args.reduced_volume}")
    mesh, source = _load(args)
    stem = Path(args.mesh).stem if args.mesh else args.generate
    out = Path(args.output) if args.output else Path.cwd() / f"{stem}-helfrich.vtu"
    summary_path = Path(args.summary) if args.summary else out.with_suffix(".json")
    relaxing = args.max_iter > 0
    method = args.method or ("lumped" if relaxing else "regularized")
    if not relaxing:
        st = curvature_state(mesh, method, args.smoothing)
        terms = energy(mesh, args.kappa_b, args.H0, args.area, args.volume, args.c_A, args.c_V, state=st)
        write(out, mesh, point_data={"H": st.kappa, "H_minus_H0": st.kappa - args.H0, "vertex_area": st.vertex_areas})
        summary = _summary_common(args, mesh, source, out, terms, "evaluated", "curvature and energy evaluated",
                                  0, t0, method, st.kappa)
        write_json(summary_path, summary)
        _pictures(args, mesh, None, f"e = {terms.e:.4f}, v = {terms.reduced_volume:.4f}", H0=args.H0)
        if not args.quiet:
            print(f"{mesh.n_vertices} vertices, {mesh.n_faces} faces: W = {terms.bending:.10g}, e = {terms.e:.8f}, "
                  f"A = {terms.area:.8g}, V = {terms.volume:.8g}, v = {terms.reduced_volume:.6f}")
            print(f"wrote {out} and {summary_path}")
        return EXIT_OK

    from .optimize import relax, relax_coarse_to_fine

    history_path = Path(args.history) if args.history else out.with_suffix(".history.jsonl")
    checkpoint = Path(args.checkpoint) if args.checkpoint else out.with_suffix(".checkpoint.npz")
    series = _Series(Path(args.series), args.series_every) if args.series else None
    log = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    # a kill (SIGTERM) ends the run like Ctrl-C: the last accepted mesh and a checkpoint are written
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    if args.refine < 0:
        raise ValueError(f"--refine must be >= 0, got {args.refine}")
    if args.accuracy is not None and not args.accuracy > 0:
        raise ValueError(f"--accuracy must be > 0, got {args.accuracy}")
    if args.refine and args.resume:
        raise ValueError("--resume continues a single-level run; it cannot be combined with --refine")
    driver = relax
    extra = {}
    if args.refine:
        driver = relax_coarse_to_fine
        extra = {"levels": args.refine, "accuracy": args.accuracy, "log": log}
    try:
        res = driver(mesh, kappa_b=args.kappa_b, H0=args.H0, area=args.area, volume=args.volume,
                    reduced_volume=args.reduced_volume, area_fraction=args.area_fraction,
                    volume_fraction=args.volume_fraction, method=method, smoothing=args.smoothing,
                    optimizer=args.optimizer, max_iter=args.max_iter, gtol=args.gtol, ftol=args.ftol,
                    max_step=args.max_step, constraints=args.constraints, c_A=args.c_A, c_V=args.c_V, callback=series,
                    checkpoint=checkpoint, checkpoint_every=args.checkpoint_every, resume=args.resume,
                    progress_every=0 if args.quiet else args.progress, **({"log": log} if not args.refine else {}),
                    **extra)
    finally:
        signal.signal(signal.SIGTERM, previous)
    m = res.mesh
    moved = m.vertices - mesh.vertices if m.n_vertices == mesh.n_vertices else np.full((m.n_vertices, 3), np.nan)
    write(out, m, point_data={"H": res.H, "H_minus_H0": res.H - args.H0,
                              "sigma": res.sigma if res.sigma is not None else np.full(m.n_vertices, np.nan),
                              "displacement": moved,
                              "vertex_area": vertex_areas(m.vertices, m.faces)})
    write_jsonl(history_path, res.history)
    summary = _summary_common(args, m, source, out, res.terms, res.status, res.message, res.iterations, t0, method,
                              res.H)
    summary.update({
        "targets": {"area": res.targets.area, "volume": res.targets.volume, "reduced_volume": res.targets.reduced_volume},
        "area_error": res.area_error, "volume_error": res.volume_error,
        "gradient_norm": res.gradient_norm, "relative_energy_change": res.relative_energy_change,
        "multipliers": {"area": res.multipliers[0], "volume": res.multipliers[1]},
        "e_check": res.e_check, "quality": res.quality,
        "history": str(history_path.resolve()), "checkpoint": str(checkpoint.resolve()),
        "optimizer": args.optimizer, "constraints": args.constraints,
        "levels": getattr(res, "levels", None), "warnings": res.warnings,
    })
    write_json(summary_path, summary)
    _pictures(args, m, res.history, f"e = {res.e:.4f}, v = {res.reduced_volume:.4f}", H0=args.H0)
    if not args.quiet:
        print(f"{res.status}: {res.message}")
        print(f"e = {res.e:.6f} (check {res.e_check:.6f}), v = {res.reduced_volume:.8f}, "
              f"{res.iterations} iterations, {res.wall_time_s:.1f} s")
        print(f"wrote {out}, {summary_path}, {history_path}")
    for w in res.warnings:
        print(f"helfrich-relax: warning: {w}", file=sys.stderr)
    if res.status == "converged":
        return EXIT_OK
    print(f"helfrich-relax: {res.status}: {res.message} (last good mesh in {out}; resume with --resume {checkpoint})",
          file=sys.stderr)
    return EXIT_INTERRUPTED if res.status == "interrupted" else EXIT_FAILED


def _pictures(args, mesh, history, title, H0=0.0):
    """--snapshot and --chart. A picture that cannot be made is reported, not fatal: the
    numbers are already on disk."""
    if args.snapshot:
        from .viz import RenderError, snapshot

        try:
            snapshot(mesh, args.snapshot, views=tuple(v.strip() for v in args.views.split(",")), title=title, H0=H0)
            if not args.quiet:
                print(f"wrote {args.snapshot}")
        except RenderError as exc:
            print(f"helfrich-relax: warning: no snapshot: {exc}", file=sys.stderr)
    if args.chart and history:
        from .charts import history_chart

        history_chart(history, args.chart, title=title)
        if not args.quiet:
            print(f"wrote {args.chart}")


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    """Entry point of ``helfrich-relax``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (HelfrichError, ValueError) as exc:
        print(f"helfrich-relax: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("helfrich-relax: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
