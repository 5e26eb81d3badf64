"""Prolates and discocytes at several reduced volumes against the c0 = 0 branches of surfaces of
revolution (helfrich.axisymmetric) and Seifert's values.
python docs/examples/phase_diagram.py [OUT_DIR]"""

import sys
from pathlib import Path

from helfrich.charts import phase_diagram_chart
from helfrich.studies import phase_diagram_points


def main(out_dir="out", volumes=(0.9, 0.8, 0.7, 0.6), resolution=3):
    points = phase_diagram_points(volumes, resolution)
    phase_diagram_chart(points, Path(out_dir) / "phase.png")
    for v, e, branch, unstable in points:
        print(f"v = {v:.2f}  {branch:8s} e = {e:.4f}" + ("  (unstable: a saddle)" if unstable else ""))
    return points


if __name__ == "__main__":
    main(*sys.argv[1:2])
