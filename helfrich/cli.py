"""Command line: ``helfrich-relax``.

The CLI parses, calls the library, reports and returns an exit code; the library never
exits. Errors in the input become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import __version__
from .curvature import DEFAULT_SMOOTHING, METHODS, curvature_state
from .energy import check_parameters, energy
from .errors import HelfrichError, MeshError
from .io import SUPPORTED_READ, read, write

__all__ = ["main", "build_parser", "write_json"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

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
            "  helfrich-relax cell.vtu --max-iter 0 -o cell-H.vtu --summary cell.json\n"
            "  helfrich-relax --generate ellipsoid --axes 1,1.5,0.8 --resolution 5 --max-iter 0\n"
            "Exit codes: 0 success, 1 run failed (see status in the summary), 2 bad input or options."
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
    phys.add_argument("--area", type=_finite, help="target area A0 (length^2), for the penalty c_A (A - A0)^2")
    phys.add_argument("--volume", type=_finite, help="target volume V0 (length^3), for the penalty c_V (V - V0)^2")
    phys.add_argument("--c-A", dest="c_A", type=_finite, default=0.0, help="area penalty stiffness >= 0 (default 0)")
    phys.add_argument("--c-V", dest="c_V", type=_finite, default=0.0, help="volume penalty stiffness >= 0 (default 0)")

    num = p.add_argument_group("discretization")
    num.add_argument("--method", choices=METHODS, default="regularized",
                     help="mean-curvature estimator (default: regularized lifting, accurate on irregular meshes)")
    num.add_argument("--smoothing", type=_finite, default=DEFAULT_SMOOTHING,
                     help=f"dimensionless smoothing c of the regularized lifting, alpha = c h R0 (default {DEFAULT_SMOOTHING})")
    num.add_argument("--max-iter", type=int, default=0,
                     help="relaxation iterations; 0 evaluates curvature and energy only (default 0)")

    out = p.add_argument_group("output")
    out.add_argument("-o", "--output", help="mesh with point data H, H-H0, vertex_area (VTU recommended; "
                     "default <input stem>-helfrich.vtu in the current folder)")
    out.add_argument("--summary", help="JSON summary (default: output path with .json)")
    out.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--version", action="version", version=f"helfrich {__version__}")
    return p


def write_json(path, obj) -> Path:
    """Write ``obj`` as JSON atomically (temporary file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".json", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(obj, fh, indent=2, sort_keys=True, allow_nan=True)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _load(args):
    from . import generators as g

    if args.mesh and args.generate:
        raise MeshError("give either a mesh file or --generate, not both")
    if args.mesh:
        return read(args.mesh), {"path": str(Path(args.mesh).resolve()), "sha256": _sha256(Path(args.mesh))}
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


def run(args) -> int:
    t0 = time.perf_counter()
    check_parameters(args.kappa_b, args.H0, args.area, args.volume, args.c_A, args.c_V)
    if args.max_iter < 0:
        raise ValueError(f"--max-iter must be >= 0, got {args.max_iter}")
    if args.max_iter > 0:
        raise ValueError("relaxation (--max-iter > 0) is not available in this version yet; use --max-iter 0")
    mesh, source = _load(args)
    st = curvature_state(mesh, args.method, args.smoothing)
    terms = energy(mesh, args.kappa_b, args.H0, args.area, args.volume, args.c_A, args.c_V, state=st)
    stem = Path(args.mesh).stem if args.mesh else args.generate
    out = Path(args.output) if args.output else Path.cwd() / f"{stem}-helfrich.vtu"
    summary_path = Path(args.summary) if args.summary else out.with_suffix(".json")
    write(out, mesh, point_data={"H": st.kappa, "H_minus_H0": st.kappa - args.H0, "vertex_area": st.vertex_areas})
    H = st.kappa
    summary = {
        "status": "evaluated",
        "version": __version__,
        "input": source,
        "output": str(out.resolve()),
        "n_vertices": mesh.n_vertices,
        "n_faces": mesh.n_faces,
        "method": args.method,
        "smoothing": args.smoothing if args.method == "regularized" else None,
        "kappa_b": terms.kappa_b,
        "H0": terms.H0,
        "energy": terms.bending,
        "total": terms.total,
        "terms": terms.as_dict(),
        "e": terms.e,
        "area": terms.area,
        "volume": terms.volume,
        "reduced_volume": terms.reduced_volume,
        "mean_curvature": {"min": float(H.min()), "max": float(H.max()), "mean": float(np.mean(H))},
        "iterations": 0,
        "wall_time_s": time.perf_counter() - t0,
    }
    write_json(summary_path, summary)
    if not args.quiet:
        print(f"{mesh.n_vertices} vertices, {mesh.n_faces} faces: W = {terms.bending:.10g}, e = {terms.e:.8f}, "
              f"A = {terms.area:.8g}, V = {terms.volume:.8g}, v = {terms.reduced_volume:.6f}")
        print(f"wrote {out} and {summary_path}")
    return EXIT_OK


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
