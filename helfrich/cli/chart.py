"""``helfrich-chart``: the charts from the command line (needs the ``viz`` extra)."""

from __future__ import annotations

import argparse
import json
import logging
import sys

from ..charts import convergence_chart, history_chart, pareto_chart, phase_diagram_chart
from ..peers import PEERS
from ..studies import convergence_study, phase_diagram_points, relaxation_study
from .common import EXIT_OK, add_common_arguments, run_command

__all__ = ["main", "build_parser"]

logger = logging.getLogger("helfrich.cli")

PROG = "helfrich-chart"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="helfrich charts (PNG, headless; needs the viz extra)")
    add_common_arguments(p)
    sub = p.add_subparsers(dest="chart", required=True)
    for name, help_text in (("convergence", "energy error against h per estimator, fitted rates"),
                            ("pareto", "accuracy against time per estimator")):
        a = sub.add_parser(name, help=help_text)
        a.add_argument("--family", default="ellipsoid", choices=("sphere", "ellipsoid", "torus"))
        a.add_argument("--structured", action="store_true", help="structured instead of irregular meshes")
        a.add_argument("--max-vertices", type=int, default=41_000, help="largest mesh (default 41000)")
        a.add_argument("-o", "--output", default=f"{name}.png")
        a.add_argument("--peers", action="store_true", help="add libigl's quadric fitting and trimesh's ball "
                       "measure (bench extra)")
    rp = sub.add_parser("relax-pareto", help="relaxation accuracy against time per optimizer and resolution")
    rp.add_argument("--max-resolution", type=int, default=4, help="finest icosphere level (default 4: 2562 vertices)")
    rp.add_argument("-o", "--output", default="relax-pareto.png")
    ph = sub.add_parser("phase", help="e against v for relaxed prolates and discocytes over Seifert's branches")
    ph.add_argument("--volumes", default="0.9,0.8,0.7,0.6", help="comma-separated reduced volumes")
    ph.add_argument("--resolution", type=int, default=3, help="icosphere level of the starts (default 3: 642 vertices)")
    ph.add_argument("-o", "--output", default="phase.png")
    h = sub.add_parser("history", help="energy / constraint / gradient history of a helfrich-relax run")
    h.add_argument("history_file", help="the .history.jsonl written by helfrich-relax")
    h.add_argument("-o", "--output", default="history.png")
    return p


def run(args) -> int:
    if args.chart in ("convergence", "pareto"):
        sizes = [n for n in (642, 2562, 10242, 40962, 163842) if n <= args.max_vertices]
        if len(sizes) > 3:
            sizes = sizes[1:]  # 642 vertices is pre-asymptotic for some estimators
        if len(sizes) < 2:
            raise ValueError("--max-vertices must allow at least two sizes (>= 2562)")
        methods = ("regularized", "consistent", "lumped", "cotan") + (PEERS if args.peers else ())
        rows = convergence_study(args.family, not args.structured, methods=methods, sizes=sizes)
        kind = "structured" if args.structured else "irregular"
        if args.chart == "convergence":
            convergence_chart(rows, args.output, title=f"{kind} {args.family}")
        else:
            pareto_chart(rows, args.output, title=f"{kind} {args.family}: accuracy against time")
    elif args.chart == "relax-pareto":
        levels = tuple(range(2, args.max_resolution + 1))
        rows = relaxation_study(levels, reference_resolution=args.max_resolution + 1)
        pareto_chart(rows, args.output, title="prolate v = 0.8: relaxation accuracy against time",
                     xlabel="wall time of the relaxation (s)")
    elif args.chart == "phase":
        vols = [float(x) for x in args.volumes.split(",")]
        phase_diagram_chart(phase_diagram_points(vols, args.resolution), args.output)
    else:
        with open(args.history_file) as fh:
            hist = [json.loads(line) for line in fh if line.strip()]
        history_chart(hist, args.output, title=args.history_file)
    logger.info("wrote %s", args.output)
    return EXIT_OK


def main(argv=None) -> int:
    """Entry point of ``helfrich-chart``; returns the exit code."""
    return run_command(PROG, build_parser(), run, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
