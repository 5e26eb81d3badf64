"""The bilayer-coupling phase diagram in the (v, Delta a) plane: a sweep over reduced volume and
reduced area difference from prolate, oblate and pear starts, the lowest-energy branch found at
each grid point, and the chart over the exact two-sphere limit lines.

    python benchmarks/bc_phase_diagram.py [--resolution 3] [--max-iter 1000] [--workers 2]

Writes the sweep folder (resumable) to benchmarks/results/bc_phase/, its report to
bc_phase_diagram.md and the chart to bc_phase_diagram.png in benchmarks/results/.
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
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    t = time.perf_counter()
    sweep(out / "bc_phase", V, area_differences=DA, shapes=("prolate", "oblate", "pear"), resolution=args.resolution,
          workers=args.workers, max_iter=args.max_iter)
    report = sweep_report(out / "bc_phase", chart=str(out / "bc_phase_diagram.png"))
    (out / "bc_phase_diagram.md").write_text(report)
    print(report)
    print(f"wall time {time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
