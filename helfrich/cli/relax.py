"""``helfrich-relax``: evaluate the bending energy of a mesh, or relax it to an equilibrium.

Errors in the input become one line on stderr and exit code 2 (see :mod:`helfrich.cli.common`).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .. import generators as g
from ..charts import history_chart
from .._version import __version__
from ..curvature import curvature_state
from ..energy import energy
from ..errors import MeshError
from ..fitting import FIT_DEGREES, fit_curvature
from ..estimators import DEFAULT_SMOOTHING, METHODS
from ..geometry import vertex_areas
from ..interrupts import deferred_interrupts, first_signal_stops
from ..intersections import self_intersections
from ..branches import classify_shape
from ..io import SUPPORTED_READ, SUPPORTED_WRITE, file_sha256, read, write, write_json, write_jsonl, write_text_atomic
from ..optimize import cross_check_method, relax, relax_coarse_to_fine
from ..options import CONSTRAINTS, FIELDS, OPTIMIZERS, RelaxOptions, read_config
from ..validate import finite_number, integer
from ..viz import VIEWS, RenderError, snapshot
from .common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, add_common_arguments, finite, run_command

__all__ = ["main", "build_parser", "options_from_args"]

logger = logging.getLogger("helfrich.cli")

PROG = "helfrich-relax"
GENERATORS = ("icosphere", "ellipsoid", "torus", "irregular-icosphere", "irregular-ellipsoid", "irregular-torus",
              "stomatocyte", "pear")
DEFAULTS = RelaxOptions()
CLI_PROGRESS_EVERY = 25  # the command line reports progress unless -q; the library is silent by default

# argparse dest -> RelaxOptions field: every option has a flag named after it (--max-iter for
# max_iter, --no-remesh storing remesh), except progress_every, which is --progress
OPTION_FLAGS = {("progress" if f == "progress_every" else f): f for f in FIELDS}


def _floats(text: str, count: int, name: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name} must be {count} comma-separated numbers, got {text!r}") from None
    if len(vals) != count or not all(np.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"{name} must be {count} comma-separated positive numbers, got {text!r}")
    return vals


def _input_arguments(p) -> None:
    src = p.add_argument_group("input (a file, or --generate)")
    src.add_argument("mesh", nargs="?", help=f"closed triangle mesh ({', '.join(sorted(SUPPORTED_READ))})")
    src.add_argument("--generate", choices=GENERATORS, help="use a generated mesh instead of a file")
    src.add_argument("--resolution", type=int, default=4,
                     help="icosphere subdivisions (vertices 10*4^s+2) or torus tube segments (default 4)")
    src.add_argument("--radius", type=finite, default=1.0, help="sphere radius (default 1)")
    src.add_argument("--axes", type=lambda s: _floats(s, 3, "--axes"), default=(1.0, 1.5, 0.8),
                     help="ellipsoid semi-axes a,b,c (default 1,1.5,0.8)")
    src.add_argument("--radii", type=lambda s: _floats(s, 2, "--radii"), default=(3.0, 1.0),
                     help="torus radii R,r with r < R (default 3,1)")
    src.add_argument("--jitter", type=finite, default=0.3,
                     help="irregular-*: tangential jitter in mean edge lengths (default 0.3)")
    src.add_argument("--seed", type=int, default=0, help="irregular-*: random seed (default 0)")
    src.add_argument("--config", help="JSON options: a run's summary (its \"options\", and its input if no mesh or "
                                      "--generate is given) or a bare options object; flags given here override it")


def _physics_arguments(p) -> None:
    d = DEFAULTS
    phys = p.add_argument_group("physics and targets")
    phys.add_argument("--kappa-b", type=finite, help=f"bending modulus kappa_b > 0, energy units (default {d.kappa_b:g})")
    phys.add_argument("--H0", type=finite,
                      help="spontaneous mean curvature H0 in 1/length, sign of H (Seifert's c0 = 2 H0 R0; default 0)")
    phys.add_argument("--reduced-volume", type=finite,
                      help="target reduced volume v = 6 sqrt(pi) V / A^(3/2) in (0, 1] at the target area")
    phys.add_argument("--area", type=finite, help="target area A0 (length^2; default: the input area)")
    phys.add_argument("--area-fraction", type=finite, help="target area as a fraction of the input area")
    phys.add_argument("--volume", type=finite, help="target volume V0 (length^3; default: the input volume)")
    phys.add_argument("--volume-fraction", type=finite, help="target volume as a fraction of the input volume")
    phys.add_argument("--reduced-area-difference", type=finite,
                      help="bilayer coupling: hold Delta a = M / (4 pi R0) at this value exactly (M = int H dA; "
                           "1 for a sphere; default: free)")
    phys.add_argument("--ade-modulus", type=finite,
                      help="area-difference elasticity: add 8 pi^2 kbar (Delta a - Delta a0)^2 with this kbar >= 0, "
                           "energy units (alpha = kbar / kappa_b; default 0: off)")
    phys.add_argument("--reduced-area-difference0", type=finite,
                      help="the ADE term's preferred Delta a0 (needs --ade-modulus)")
    phys.add_argument("--constraints", choices=CONSTRAINTS,
                      help="exact area/volume (Lagrange multipliers, default) or the penalties "
                           "c_A (A - A0)^2 + c_V (V - V0)^2 of the original formulation")
    phys.add_argument("--c-A", dest="c_A", type=finite,
                      help="area penalty stiffness >= 0, energy/length^4 (penalty mode and evaluation; default 0)")
    phys.add_argument("--c-V", dest="c_V", type=finite,
                      help="volume penalty stiffness >= 0, energy/length^6 (penalty mode and evaluation; default 0)")


def _numerics_arguments(p) -> None:
    d = DEFAULTS
    num = p.add_argument_group("discretization and optimizer")
    num.add_argument("--method", choices=METHODS,
                     help="mean-curvature estimator. Default: 'lumped' when relaxing (coercive: wrinkles cost "
                          "energy), 'regularized' with --max-iter 0 (accurate on irregular meshes)")
    num.add_argument("--smoothing", type=finite,
                     help=f"dimensionless smoothing c of the regularized lifting, alpha = c h R0 (default {DEFAULT_SMOOTHING})")
    num.add_argument("--max-iter", type=int,
                     help=f"relaxation iterations; 0 evaluates curvature and energy only (default {d.max_iter})")
    num.add_argument("--refine", type=int, default=0,
                     help="coarse-to-fine: after relaxing, Loop-subdivide and relax again up to N times (default 0)")
    num.add_argument("--accuracy", type=finite,
                     help="with --refine: stop refining once the estimated relative error of e is below (e.g. 0.01)")
    num.add_argument("--optimizer", choices=OPTIMIZERS,
                     help="L-BFGS in the H1 metric, Newton-Krylov (truncated CG on the Hessian, H1-preconditioned: "
                          "quadratic near a minimum) or plain H1 gradient descent with an adaptive step (default: "
                          "newton with --adaptive, lbfgs on a fixed mesh of sphere topology, newton on a fixed torus "
                          "or other genus)")
    num.add_argument("--refine-optimizer", choices=OPTIMIZERS,
                     help=f"with --refine: the optimizer of every level after a converged one (default "
                          f"{d.refine_optimizer}: from the subdivided equilibrium it converges in about two steps)")
    num.add_argument("--memory", type=int, help=f"L-BFGS pairs kept (default {d.memory})")
    num.add_argument("--max-step", type=finite,
                     help=f"largest vertex move per iteration, in mean edge lengths (default {d.max_step:g}; larger "
                          "only costs rejected trials)")
    num.add_argument("--initial-step", type=finite,
                     help="first trial step in mean edge lengths (default 0.2 for L-BFGS, 0.1 for the descent)")
    num.add_argument("--gtol", type=finite,
                     help=f"stop when the dual norm of the constrained gradient (dimensionless) is below (default {d.gtol:g})")
    num.add_argument("--ftol", type=finite,
                     help=f"... or the relative energy change over 10 iterations is below (default {d.ftol:g})")
    num.add_argument("--volume-rate", type=finite,
                     help=f"largest relative volume change per iteration on the way to the target (default {d.volume_rate:g})")
    num.add_argument("--redistribute-every", type=int,
                     help=f"iterations between tangential redistributions, 0 never (default {d.redistribute_every})")
    num.add_argument("--no-normal-motion", dest="normal_motion", action="store_const", const=False,
                     help="let vertices move tangentially too (default: along their normals only)")
    num.add_argument("--no-remesh", dest="remesh", action="store_const", const=False,
                     help="no Delaunay flips and no restart of a stalled creased start")
    num.add_argument("--adaptive", action="store_const", const=True,
                     help="adaptive mesh: split, collapse and flip edges towards a length that follows the "
                          "curvature (necks, buds, cups); the vertex count changes during the run")
    num.add_argument("--edge-angle", type=finite,
                     help=f"--adaptive: radians the normal may turn along one edge (default {d.edge_angle:g})")
    num.add_argument("--h-min", type=finite, help=f"--adaptive: shortest target edge, in R0 (default {d.h_min:g})")
    num.add_argument("--h-max", type=finite, help=f"--adaptive: longest target edge, in R0 (default {d.h_max:g})")
    num.add_argument("--max-vertices", type=int,
                     help=f"--adaptive: vertex budget (default {d.max_vertices}); a budget that cannot resolve the "
                          "curvature is reported with the count it would need")
    num.add_argument("--no-stability", dest="stability", action="store_const", const=False,
                     help="skip the second-order check after convergence (the lowest eigenvalues of the constrained "
                          "Hessian; a few seconds at 2.5k vertices, see docs/stability.md)")
    num.add_argument("--no-escape-saddles", dest="escape_saddles", action="store_const", const=False,
                     help="at an unstable equilibrium stop with status 'saddle' (exit 1) instead of stepping along "
                          "its unstable mode and minimizing on")


def _output_arguments(p) -> None:
    out = p.add_argument_group("output")
    out.add_argument("-o", "--output", help="mesh with point data H, H_minus_H0, displacement, vertex_area (VTU "
                     "recommended; default <input stem>-helfrich.vtu in the current folder)")
    out.add_argument("--summary", help="JSON summary (default: output path with .json)")
    out.add_argument("--fit-curvature", nargs="?", type=int, const=4, choices=FIT_DEGREES, metavar="DEGREE",
                     help="also write pointwise curvature from local polynomial fits of DEGREE 2, 3 or 4 (default 4) "
                          "over two edge rings: point data H_fit, K_fit, k1_fit, k2_fit, direction1_fit, "
                          "direction2_fit, for analysis (the energy keeps --method)"),
    out.add_argument("--snapshot", help="PNG picture of the result coloured by the H stored in the mesh (off-screen; "
                     "needs the viz extra and a GL library, see docs/getting-started.md)")
    out.add_argument("--views", default="iso,side", help="snapshot panels: comma-separated iso, top, side, end (default iso,side)")
    out.add_argument("--cut-open", action="store_true",
                     help="snapshot: remove the half of the surface facing the camera, so that the inside shows "
                          "(a stomatocyte's cup, a bud's neck)")
    out.add_argument("--chart", help="PNG chart of the energy, reduced volume and gradient-norm history (viz extra)")
    out.add_argument("--history", help="per-iteration history as JSON lines (default: output path with .history.jsonl)")
    out.add_argument("--series", help="folder for a VTU time series with a .pvd index (off by default)")
    out.add_argument("--series-every", type=int, default=10, help="iterations between time-series frames (default 10)")
    out.add_argument("--checkpoint", help="resumable checkpoint (.npz; default: output path with .checkpoint.npz)")
    out.add_argument("--checkpoint-every", type=int, help=f"iterations between checkpoints (default {DEFAULTS.checkpoint_every})")
    out.add_argument("--resume", help="continue from a checkpoint written by an earlier run on the same input "
                     "with the same options (the run length may change)")
    out.add_argument("--resume-with-new-options", action="store_true",
                     help="allow --resume with other options; the summary's warnings name the changes")
    out.add_argument("--progress", type=int, help=f"log a progress line every N iterations (default {CLI_PROGRESS_EVERY})")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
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
            "  helfrich-relax --generate stomatocyte --reduced-volume 0.55 --adaptive\n"
            "  helfrich-relax --config relaxed.json --gtol 1e-6 -o finer.vtu   (repeat a run, tighter)\n"
            "Outputs: the mesh (VTU point data H of the estimator named in the summary, H_minus_H0,\n"
            "displacement, vertex_area), a JSON summary (with the options, for --config), a JSON-lines\n"
            "history and a checkpoint; all written atomically, never over the input.\n"
            "Exit codes: 0 converged, budded (a neck closed: see \"neck\" in the summary) or evaluated,\n"
            "1 run stopped otherwise (reason on stderr; outputs hold the last good mesh), 2 bad input or\n"
            "options, 130 interrupted (state saved; --resume)."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _input_arguments(p)
    _physics_arguments(p)
    _numerics_arguments(p)
    _output_arguments(p)
    add_common_arguments(p)
    return p


def _read_config(path) -> tuple[dict, dict | None]:
    """(options dict, input record or None) from a summary or a bare options file."""
    opts, summary = read_config(path)  # validates, with the file name in the message
    return opts.to_dict(), summary.get("input") if summary else None


def options_from_args(args, config: dict | None = None) -> RelaxOptions:
    """The run's options: the flags given on the command line, over ``config``, over the defaults."""
    given = {field: getattr(args, dest) for dest, field in OPTION_FLAGS.items() if getattr(args, dest) is not None}
    merged = {**(config or {}), **given}
    if "progress_every" not in merged:
        merged["progress_every"] = CLI_PROGRESS_EVERY
    if args.quiet:
        merged["progress_every"] = 0
    if "method" not in merged and merged.get("max_iter", DEFAULTS.max_iter) == 0:
        merged["method"] = "regularized"  # evaluation only: the estimator that is accurate on irregular meshes
    try:
        return RelaxOptions.from_dict(merged)
    except ValueError as exc:
        raise ValueError(_as_flag(str(exc), given)) from None


def _as_flag(message: str, given: dict) -> str:
    """Name the flag the user typed ("--max-step must be ...") rather than the option field."""
    field = message.split(" ", 1)[0]
    if field in given and message.startswith(f"{field} must"):
        flag = next(d for d, f in OPTION_FLAGS.items() if f == field)
        return "--" + flag.replace("_", "-") + message[len(field):]
    return message


def _generated(kind: str, args) -> tuple:
    s, (R, r) = args.resolution, args.radii
    make = {
        "icosphere": lambda: g.icosphere(s, args.radius),
        "ellipsoid": lambda: g.ellipsoid(*args.axes, resolution=s),
        "torus": lambda: g.torus(R, r, s),
        "irregular-icosphere": lambda: g.irregular_icosphere(s, args.radius, args.jitter, args.seed),
        "irregular-ellipsoid": lambda: g.irregular_ellipsoid(*args.axes, resolution=s, jitter=args.jitter, seed=args.seed),
        "irregular-torus": lambda: g.irregular_torus(R, r, s, args.jitter, args.seed),
        # cup and pear: at the requested reduced volume (else a typical one), edges 0.08 at resolution 4,
        # halved per resolution step
        "stomatocyte": lambda: g.stomatocyte(args.reduced_volume or 0.55, edge=0.08 * 2.0 ** (4 - s)),
        "pear": lambda: g.budded_pear(args.reduced_volume or 0.75, edge=0.08 * 2.0 ** (4 - s)),
    }[kind]
    params = {"generate": kind, "resolution": s, "radius": args.radius, "axes": list(args.axes),
              "radii": list(args.radii), "jitter": args.jitter, "seed": args.seed}
    return make(), params


def _load(args, config_source: dict | None):
    if args.mesh and args.generate:
        raise MeshError("give either a mesh file or --generate, not both")
    if not args.mesh and not args.generate and config_source:
        if "path" in config_source:
            args.mesh = config_source["path"]
        elif config_source.get("generate") in GENERATORS:
            for key in ("resolution", "radius", "jitter", "seed"):
                setattr(args, key, config_source[key])
            args.axes, args.radii = tuple(config_source["axes"]), tuple(config_source["radii"])
            args.generate = config_source["generate"]
    if args.mesh:
        return read(args.mesh), {"path": str(Path(args.mesh).resolve()), "sha256": file_sha256(args.mesh)}
    if not args.generate:
        raise MeshError("no input: give a mesh file or --generate KIND (see --help)")
    return _generated(args.generate, args)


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


class _Run:
    """One invocation: input, options, output paths; :meth:`evaluate` or :meth:`relax`."""

    def __init__(self, args):
        self.t0 = time.perf_counter()
        self.args = args
        config, source = _read_config(args.config) if args.config else (None, None)
        self.options = options_from_args(args, config)
        integer("--refine", args.refine)
        if args.accuracy is not None:
            finite_number("--accuracy", args.accuracy, positive=True)
        if args.refine and args.resume:
            raise ValueError("--resume continues a single-level run; it cannot be combined with --refine")
        if args.resume and self.options.max_iter == 0:
            raise ValueError("--resume continues a relaxation; it needs --max-iter > 0")
        _check_generator_arguments(args)
        _check_pictures(args)
        self.mesh, self.source = _load(args, source)
        self.targets = self.options.targets(self.mesh)  # impossible targets fail before any output is written
        stem = Path(args.mesh).stem if args.mesh else args.generate
        self.out = Path(args.output) if args.output else Path.cwd() / f"{stem}-helfrich.vtu"
        if self.out.suffix.lower() not in SUPPORTED_WRITE:
            raise ValueError(f"-o {str(self.out)!r}: cannot write '{self.out.suffix}' meshes; use one of "
                             f"{', '.join(sorted(SUPPORTED_WRITE))} (.vtu keeps the point data best)")
        self.summary_path = Path(args.summary) if args.summary else self.out.with_suffix(".json")
        self.history_path = Path(args.history) if args.history else self.out.with_suffix(".history.jsonl")
        self.checkpoint = Path(args.checkpoint) if args.checkpoint else self.out.with_suffix(".checkpoint.npz")
        relaxing = self.options.max_iter > 0
        outputs = {"-o/--output": self.out, "--summary": self.summary_path, "--snapshot": args.snapshot,
                   "--chart": args.chart, "--series": args.series}
        if relaxing:
            outputs.update({"--history": self.history_path, "--checkpoint": self.checkpoint})
        check_outputs(outputs, self.source.get("path"), resume=args.resume)

    def summary(self, mesh, terms, status, message, iterations, H) -> dict:
        o = self.options
        return {
            "status": status, "message": message, "version": __version__, "input": self.source,
            "output": str(self.out.resolve()), "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces,
            "options": o.to_dict(),
            "parameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(self.args).items()},
            "method": o.method, "smoothing": o.smoothing if o.method == "regularized" else None,
            "H_estimator": o.method, "kappa_b": terms.kappa_b, "H0": terms.H0, "energy": terms.bending,
            "total": terms.total, "terms": terms.as_dict(), "e": terms.e, "area": terms.area, "volume": terms.volume,
            "reduced_volume": terms.reduced_volume, "total_mean_curvature": terms.total_mean_curvature,
            "reduced_area_difference": terms.reduced_area_difference, "iterations": iterations,
            "wall_time_s": time.perf_counter() - self.t0,
            "mean_curvature": {"min": float(H.min()), "max": float(H.max()), "mean": float(np.mean(H))},
            "branch": "budded" if status == "budded" else classify_shape(mesh, H),
        }

    def evaluate(self) -> int:
        o, mesh, args = self.options, self.mesh, self.args
        st = curvature_state(mesh, o.estimator)
        t = self.targets if (o.c_A > 0 or o.c_V > 0) else None
        terms = energy(mesh, o.kappa_b, o.H0, t.area if t else None, t.volume if t else None, o.c_A, o.c_V, state=st,
                       ade_modulus=o.ade_modulus, reduced_area_difference0=o.reduced_area_difference0)
        point_data = {"H": st.kappa, "H_minus_H0": st.kappa - o.H0, "vertex_area": st.vertex_areas}
        fitted, fit_summary, fit_warnings = _fitted_curvature(mesh, args.fit_curvature)
        write(self.out, mesh, point_data={**point_data, **fitted})
        crossings = self_intersections(mesh).shape[0]
        warns = ([f"the surface intersects itself ({crossings} pairs of crossing faces): its energy is that of a "
                  "surface that is not an embedded membrane"] if crossings else []) + fit_warnings
        summary = self.summary(mesh, terms, "evaluated", "curvature and energy evaluated", 0, st.kappa)
        summary.update({"self_intersections": crossings, "warnings": warns, "fitted_curvature": fit_summary})
        write_json(self.summary_path, summary)
        for w in warns:
            print(f"{PROG}: warning: {w}", file=sys.stderr)
        _pictures(args, mesh, st.kappa, o.method, None, f"e = {terms.e:.4f}, v = {terms.reduced_volume:.4f}")
        logger.info("%d vertices, %d faces: W = %.10g, e = %.8f, A = %.8g, V = %.8g, v = %.6f", mesh.n_vertices,
                    mesh.n_faces, terms.bending, terms.e, terms.area, terms.volume, terms.reduced_volume)
        logger.info("wrote %s and %s", self.out, self.summary_path)
        return EXIT_OK

    def relax(self) -> int:
        args, o = self.args, self.options
        history_path, checkpoint = self.history_path, self.checkpoint
        series = _Series(Path(args.series), args.series_every) if args.series else None
        # a kill (SIGTERM) ends the run like Ctrl-C: the last accepted mesh and a checkpoint are written;
        # any signal after the first is only recorded until they are
        with first_signal_stops() as again:
            if args.refine:
                res = relax_coarse_to_fine(self.mesh, o, levels=args.refine, accuracy=args.accuracy, callback=series,
                                           checkpoint=checkpoint)
            else:
                res = relax(self.mesh, o, callback=series, checkpoint=checkpoint, resume=args.resume,
                            resume_with_new_options=args.resume_with_new_options)
            with deferred_interrupts() as late:  # Ctrl-C now would lose the mesh, summary and history
                self._write_result(res, history_path, checkpoint)
        if late or (again and res.status != "interrupted"):
            name = late.name if late else again.name
            print(f"{PROG}: interrupted ({name}) after the run; its outputs are written", file=sys.stderr)
            return EXIT_INTERRUPTED
        _pictures(args, res.mesh, res.H, o.method, res.history, f"e = {res.e:.4f}, v = {res.reduced_volume:.4f}")
        logger.info("%s: %s", res.status, res.message)
        logger.info("e = %.6f (check %.6f), v = %.8f, Delta a = %.6f, %d iterations, %.1f s", res.e, res.e_check,
                    res.reduced_volume, res.terms.reduced_area_difference, res.iterations, res.wall_time_s)
        st = res.stability_summary()
        if st["checked"]:
            where = ("" if st.get("vertices") in (None, res.mesh.n_vertices)
                     else f" (computed at {st['vertices']} vertices, the coarser level this one refines)")
            logger.info("stability: %s, lowest eigenvalues %s kappa_b/R0^4%s", "stable" if not st["n_negative"] else
                        f"{st['n_negative']} unstable mode(s)", ", ".join(f"{x:.4g}" for x in st["lowest_reduced"][:3]),
                        where)
        else:
            logger.info("stability: not checked (%s)", st["reason"])
        logger.info("wrote %s, %s, %s", self.out, self.summary_path, history_path)
        for w in res.warnings:
            print(f"{PROG}: warning: {w}", file=sys.stderr)
        if res.status in ("converged", "budded"):  # a closed neck is an end state: its limit shape is reported
            if res.neck is not None:
                logger.info("budded: %s", res.message)
            return EXIT_OK
        print(f"{PROG}: {res.status}: {res.message} (last good mesh in {self.out}; resume with --resume {checkpoint})",
              file=sys.stderr)
        return EXIT_INTERRUPTED if res.status == "interrupted" else EXIT_FAILED

    def _write_result(self, res, history_path, checkpoint) -> None:
        m = res.mesh
        moved = m.vertices - self.mesh.vertices if m.n_vertices == self.mesh.n_vertices else np.full((m.n_vertices, 3), np.nan)
        point_data = {"H": res.H, "H_minus_H0": res.H - self.options.H0, "displacement": moved,
                      "vertex_area": vertex_areas(m.vertices, m.faces)}
        if res.stability is not None and res.stability.modes.shape[0]:
            point_data["lowest_mode"] = res.stability.modes[0]  # normal displacement field, int |u|^2 dA = 1
        fitted, fit_summary, fit_warnings = _fitted_curvature(m, self.args.fit_curvature)
        point_data.update(fitted)
        res.warnings.extend(fit_warnings)
        write(self.out, m, point_data=point_data)
        write_jsonl(history_path, res.history)
        summary = self.summary(m, res.terms, res.status, res.message, res.iterations, res.H)
        summary.update({
            "targets": {"area": res.targets.area, "volume": res.targets.volume,
                        "reduced_volume": res.targets.reduced_volume,
                        "reduced_area_difference": res.targets.reduced_area_difference},
            "area_error": res.area_error, "volume_error": res.volume_error,
            "gradient_norm": res.gradient_norm, "relative_energy_change": res.relative_energy_change,
            "multipliers": {"area": res.multipliers[0], "volume": res.multipliers[1],
                            "tension": -res.multipliers[0], "pressure_difference": res.multipliers[1],
                            "mean_curvature": res.multipliers[2] if len(res.multipliers) > 2 else None},
            "e_check": res.e_check, "e_check_estimator": cross_check_method(self.options.method),
            "quality": res.quality, "history": str(history_path.resolve()), "checkpoint": str(checkpoint.resolve()),
            "optimizer": (res.options or self.options).resolved_optimizer, "constraints": self.options.constraints,
            "levels": res.levels, "warnings": res.warnings,
            "stability": res.stability_summary(), "escapes": res.escapes, "neck": res.neck,
            "returned_iteration": res.returned_iteration,
            "polished_from": res.polished_from,
            "drift_control_from": res.drift_control_from,
            "fitted_curvature": fit_summary,
        })
        write_json(self.summary_path, summary)


def _pictures(args, mesh, H, method, history, title) -> None:
    """--snapshot (coloured by the H written to the mesh file) and --chart. A picture that cannot
    be made is reported, not fatal: the numbers are already on disk."""
    if args.snapshot:
        try:
            snapshot(mesh, args.snapshot, scalars=H, label=f"H ({method})",
                     views=tuple(v.strip() for v in args.views.split(",")), title=title, cut_open=args.cut_open)
            logger.info("wrote %s", args.snapshot)
        except RenderError as exc:
            print(f"{PROG}: warning: no snapshot: {exc}", file=sys.stderr)
    if args.chart and history:
        try:
            history_chart(history, args.chart, title=title)
            logger.info("wrote %s", args.chart)
        except ImportError as exc:  # matplotlib missing: the viz extra
            print(f"{PROG}: warning: no chart: {exc}", file=sys.stderr)


def _fitted_curvature(mesh, degree):
    """Point data, summary entry and warnings of ``--fit-curvature DEGREE`` (({}, None, []) without it).
    A mesh too coarse for any fit is a warning, not an error: the run's own outputs come first."""
    if degree is None:
        return {}, None, []
    rings = 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fit = fit_curvature(mesh, degree, rings)
        except MeshError as exc:
            return {}, {"degree": degree, "error": str(exc)}, [f"no fitted curvature: {exc}"]
    data = {"H_fit": fit.mean, "K_fit": fit.gaussian, "k1_fit": fit.k1, "k2_fit": fit.k2,
            "direction1_fit": fit.direction1, "direction2_fit": fit.direction2}
    summary = {"degree": degree, "rings": rings, "one_ring_vertices": int(np.sum(fit.rings < rings)),
               "lower_degree_vertices": int(np.sum(fit.degree < degree)),
               "unresolved_vertices": int(np.sum(~fit.resolved)),
               "H_fit": {"min": float(fit.mean.min()), "max": float(fit.mean.max()), "mean": float(fit.mean.mean())}}
    return data, summary, [str(w.message) for w in caught]


def _check_generator_arguments(args) -> None:
    """Generated-input options, before any work."""
    if args.generate is None:
        return
    finite_number("--radius", args.radius, positive=True)
    finite_number("--jitter", args.jitter, nonnegative=True)
    if args.jitter >= 0.5:
        raise ValueError(f"--jitter must be below 0.5 mean edge lengths (vertices would cross), got {args.jitter}")
    if args.generate.endswith("torus"):
        integer("--resolution", args.resolution, minimum=3)
        if args.resolution > 2000:
            raise ValueError(f"--resolution {args.resolution} tube segments is beyond what fits in memory (at most 2000)")
    else:
        integer("--resolution", args.resolution, minimum=0)
        if args.resolution > 9:
            raise ValueError(f"--resolution {args.resolution} would make {10 * 4 ** args.resolution + 2:,} vertices; "
                             "at most 9 (2.6 million)")


def _check_pictures(args) -> None:
    views = [v.strip() for v in args.views.split(",")]
    bad = [v for v in views if v not in VIEWS]
    if bad or not views:
        raise ValueError(f"--views: unknown view(s) {', '.join(bad) or '(none)'}; use {', '.join(VIEWS)}")
    for flag, path in (("--snapshot", args.snapshot), ("--chart", args.chart)):
        if path is not None and Path(path).suffix.lower() != ".png":
            raise ValueError(f"{flag} writes a PNG picture; give a path ending in .png, got {path!r}")


def check_outputs(outputs: dict, input_path: str | None, resume: str | None = None) -> None:
    """Refuse, before any work, output paths that would overwrite the input (or the checkpoint
    being resumed, except the checkpoint itself), collide with each other, are folders, or
    cannot be created. ``outputs`` maps flag -> path (None: not written)."""
    protected = {}
    if input_path:
        protected[Path(input_path).resolve()] = "the input mesh"
    seen: dict = {}
    for flag, path in outputs.items():
        if path is None:
            continue
        p = Path(path).expanduser().resolve()
        if p in protected:
            raise ValueError(f"{flag} {str(path)!r} is {protected[p]}; helfrich never overwrites its input: "
                             "choose another path")
        if p in seen:
            raise ValueError(f"{flag} and {seen[p]} are the same file {str(path)!r}; give them different paths")
        seen[p] = flag
        if resume and p == Path(resume).resolve() and flag != "--checkpoint":
            raise ValueError(f"{flag} {str(path)!r} is the checkpoint being resumed; choose another path")
        _check_writable(flag, p, folder=flag == "--series")


def _check_writable(flag: str, p: Path, folder: bool) -> None:
    if len(p.name.encode()) > 255:
        raise ValueError(f"{flag}: file name too long ({len(p.name.encode())} bytes, at most 255): {p.name[:40]}...")
    if p.is_dir() and not folder:
        raise ValueError(f"{flag} {str(p)!r} is a folder; give a file path")
    if p.exists() and not folder and not os.access(p, os.W_OK):
        raise ValueError(f"{flag} {str(p)!r} exists and is not writable")
    parent = p if folder else p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag}: cannot write in {str(parent)!r} (not a writable folder)")


def run(args) -> int:
    job = _Run(args)
    return job.relax() if job.options.max_iter > 0 else job.evaluate()


def main(argv=None) -> int:
    """Entry point of ``helfrich-relax``; returns the exit code."""
    return run_command(PROG, build_parser(), run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
