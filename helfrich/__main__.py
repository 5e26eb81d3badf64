"""``python -m helfrich relax|sweep|chart ...``: the command-line tools without their scripts."""

import sys

from ._version import __version__
from .cli import chart, relax, sweep

MAINS = {"relax": relax.main, "sweep": sweep.main, "chart": chart.main}

USAGE = (f"usage: python -m helfrich {{{','.join(MAINS)}}} [options]   (helfrich {__version__})\n"
         "  relax   bending energy of a mesh, or relax it to an equilibrium (helfrich-relax)\n"
         "  sweep   parameter studies over reduced volume, H0, kappa_b (helfrich-sweep)\n"
         "  chart   convergence, Pareto and phase-diagram charts (helfrich-chart)\n"
         "Run 'python -m helfrich COMMAND --help' for a command's options.")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    if argv[0] == "--version":
        print(f"helfrich {__version__}")
        return 0
    if argv[0] not in MAINS:
        print(f"helfrich: error: unknown command {argv[0]!r}; choose one of {', '.join(MAINS)}", file=sys.stderr)
        return 2
    return MAINS[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
