"""Energy error of every curvature estimator on irregular ellipsoids, with fitted rates, and
accuracy against time.  python docs/examples/curvature_convergence.py [OUT_DIR]"""

import sys
from pathlib import Path

from helfrich.charts import convergence_chart, pareto_chart
from helfrich.studies import convergence_study


def main(out_dir="out", sizes=(2562, 10242, 40962)):
    rows = convergence_study("ellipsoid", irregular=True, sizes=sizes)
    convergence_chart(rows, Path(out_dir) / "convergence.png", title="irregular ellipsoid (1, 1.5, 0.8)")
    pareto_chart(rows, Path(out_dir) / "pareto.png", title="irregular ellipsoid: accuracy against time")
    for r in rows:
        print(f"{r['method']:12s} {r['n_vertices']:7d}  error {r['rel_error']:+.2e}  {r['seconds']:.3f} s")
    return rows


if __name__ == "__main__":
    main(*sys.argv[1:2])
