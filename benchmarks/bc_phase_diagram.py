"""The bilayer-coupling phase diagram in the (v, Delta a) plane: a sweep over reduced volume and
reduced area difference from prolate, oblate and pear starts, the lowest-energy branch found at
each grid point, and the chart over the exact two-sphere limit lines.

    python benchmarks/bc_phase_diagram.py [--resolution 3] [--max-iter 1000] [--workers 2]
                                          [--optimizer lbfgs] [--name bc_phase]

Writes the sweep folder (resumable) to benchmarks/results/NAME/, its report to NAME_diagram.md
and the chart to NAME_diagram.png in benchmarks/results/ (NAME bc_phase: bc_phase_diagram.*).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from helfrich.sweep import sweep, sweep_report

V = [0.95, 0.9, 0.85]
DA = [1.01, 1.03, 1.05, 1.08, 1.12]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--optimizer", default="lbfgs", help="lbfgs (default) or newton")
    ap.add_argument("--name", default="bc_phase", help="sweep folder and report stem")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    t = time.perf_counter()
    sweep(out / args.name, V, area_differences=DA, shapes=("prolate", "oblate", "pear"), resolution=args.resolution,
          workers=args.workers, max_iter=args.max_iter, optimizer=args.optimizer)
    report = sweep_report(out / args.name, chart=str(out / f"{args.name}_diagram.png"))
    (out / f"{args.name}_diagram.md").write_text(report)
    print(report)
    print(f"wall time {time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
