"""Relax an oblate ellipsoid to a discocyte (red-blood-cell shape) at v = 0.6, picture it
coloured by H and chart the run.  python docs/examples/discocyte.py [OUT_DIR]"""

import sys
from pathlib import Path

import helfrich
from helfrich.charts import history_chart


def main(out_dir="out", resolution=4):
    out = Path(out_dir)
    res = helfrich.relax(helfrich.ellipsoid(1, 1, 0.35, resolution=resolution), reduced_volume=0.6)
    helfrich.write(out / "discocyte.vtu", res.mesh, point_data={"H": res.H})
    history_chart(res.history, out / "discocyte-history.png", title=f"discocyte, e = {res.e:.4f}", e_reference=1.957)
    try:
        helfrich.snapshot(res.mesh, out / "discocyte.png", views=("iso", "side"), title=f"v = 0.6, e = {res.e:.4f}")
    except helfrich.RenderError as exc:  # no GL here: the numbers and the chart are still written
        print(f"no picture: {exc}")
    print(f"{res.status}: e = {res.e:.5f} (Seifert 1.957), v = {res.reduced_volume:.6f}")
    return res


if __name__ == "__main__":
    main(*sys.argv[1:2])
