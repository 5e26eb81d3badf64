"""``helfrich-sweep``: run, resume or report a parameter study (:func:`helfrich.sweep.sweep`)."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from ..interrupts import Terminated
from ..options import RelaxOptions
from ..sweep import DONE_STATUSES, sweep, sweep_report
from .common import EXIT_FAILED, EXIT_OK, add_common_arguments, run_command

__all__ = ["main", "build_parser"]

PROG = "helfrich-sweep"


def _floats(text: str) -> list:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Parameter studies of equilibrium shapes: a grid over reduced "
                                "volume, H0, kappa_b and starting shape, run in parallel (local processes or Dask), "
                                "durable and resumable.")
    p.add_argument("out", help="sweep folder (resumed if it exists)")
    p.add_argument("--reduced-volume", type=_floats, default=[0.9, 0.8, 0.7], help="comma-separated v values")
    p.add_argument("--H0", type=_floats, default=[0.0], help="comma-separated spontaneous curvatures (1/length)")
    p.add_argument("--kappa-b", type=_floats, default=[1.0], help="comma-separated bending moduli")
    p.add_argument("--reduced-area-difference", type=_floats,
                   help="comma-separated Delta a values held exactly (bilayer-coupling model; a grid axis)")
    p.add_argument("--reduced-area-difference0", type=_floats,
                   help="comma-separated Delta a0 values of the ADE term (a grid axis; needs --ade-modulus)")
    p.add_argument("--ade-modulus", type=float, help="ADE modulus kbar >= 0 of every point (energy units)")
    p.add_argument("--shapes", default="prolate,oblate", help="comma-separated: sphere, prolate, oblate, stomatocyte, pear or mesh files")
    p.add_argument("--resolution", type=int, default=3, help="icosphere level of generated starts (default 3)")
    p.add_argument("--no-continuation", action="store_true", help="start every point from its generated shape")
    p.add_argument("--workers", type=int, help="local processes (default: CPU count)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.1:8786 (needs helfrich[dask])")
    p.add_argument("--retry-failed", action="store_true", help="rerun points whose status is not a result (converged or saddle)")
    p.add_argument("--config", help="JSON relaxation options for every point (a helfrich-relax summary or a bare "
                                    "options object); the grid sets kappa_b, H0 and v")
    p.add_argument("--max-iter", type=int, help="relaxation iterations per point (default 2000)")
    p.add_argument("--no-escape-saddles", action="store_true",
                   help="follow each branch through its unstable stretches: points at a saddle are kept (status "
                        "'saddle', drawn open in phase.png) instead of stepping off onto another branch")
    p.add_argument("--report", action="store_true", help="only print the table and write OUT/phase.png")
    add_common_arguments(p)
    return p


def run(args) -> int:
    # a kill (SIGTERM) stops the sweep like Ctrl-C: workers are stopped, finished points kept
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        return _run(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(args) -> int:
    if not args.report:
        options = RelaxOptions.from_json(args.config) if args.config else RelaxOptions()
        if args.max_iter is not None:
            options = options.replace(max_iter=args.max_iter)
        if args.no_escape_saddles:
            options = options.replace(escape_saddles=False)
        if args.ade_modulus is not None:
            if not args.reduced_area_difference0:
                raise ValueError("--ade-modulus needs --reduced-area-difference0 (the preferred Delta a0 values)")
            options = options.replace(ade_modulus=args.ade_modulus, reduced_area_difference0=args.reduced_area_difference0[0])
        records = sweep(args.out, args.reduced_volume, H0s=args.H0, kappa_bs=args.kappa_b,
                        area_differences=args.reduced_area_difference or (None,),
                        area_differences0=args.reduced_area_difference0 or (None,),
                        shapes=args.shapes.split(","), resolution=args.resolution,
                        continuation=not args.no_continuation, workers=args.workers, scheduler=args.scheduler,
                        retry_failed=args.retry_failed, options=options)
    else:
        records = {}
    print(sweep_report(args.out, chart=str(Path(args.out) / "phase.png")))
    failed = sorted(pid for pid, r in records.items() if r.get("status") not in DONE_STATUSES)
    if failed:
        shown = ", ".join(failed[:5]) + (f" and {len(failed) - 5} more" if len(failed) > 5 else "")
        print(f"{PROG}: {len(failed)} point(s) did not converge: {shown} (see OUT/points/<id>/summary.json; "
              "rerun them with --retry-failed)", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _raise_terminated(signum, frame):
    raise Terminated


def main(argv=None) -> int:
    """Entry point of ``helfrich-sweep``; returns the exit code."""
    return run_command(PROG, build_parser(), run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
