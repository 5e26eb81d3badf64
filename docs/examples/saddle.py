"""A converged run that is not a minimum: the dumbbell at H0 = 2, v = 0.75 relaxed without escaping
ends at a saddle; its unstable mode is written for ParaView, and the default run steps off it to a
lower energy. Also the sphere's spectrum against kappa_b (l-1) l (l+1) (l+2) / R^4.
python docs/examples/saddle.py [OUT_DIR]"""

import sys
from pathlib import Path

import helfrich


def main(out_dir="out", resolution=3):
    out = Path(out_dir)
    sphere = helfrich.stability(helfrich.icosphere(resolution), k=12, multipliers=(0.0, 0.0))
    for l, (lo, hi) in ((2, (0, 5)), (3, (5, 12))):
        exact = (l - 1) * l * (l + 1) * (l + 2)
        print(f"sphere l = {l}: {sphere.eigenvalues[lo:hi].mean():.3f} (exact {exact}, {hi - lo} modes)")
    start = helfrich.ellipsoid(1, 1, 1.6, resolution=resolution)
    saddle = helfrich.relax(start, reduced_volume=0.75, H0=2.0, escape_saddles=False)
    st = saddle.stability
    helfrich.write(out / "saddle.vtu", saddle.mesh, point_data={"H": saddle.H, "unstable_mode": st.modes[0]})
    print(f"without escaping: {saddle.status}, e = {saddle.e:.4f}, lowest eigenvalues "
          f"{', '.join(f'{x / st.unit:.2f}' for x in st.eigenvalues[:3])} kappa_b/R0^4")
    escaped = helfrich.relax(start, reduced_volume=0.75, H0=2.0)
    print(f"with escaping (default): {len(escaped.escapes)} step(s) along the unstable mode, then {escaped.status}, "
          f"e = {escaped.e:.4f}")
    return sphere, saddle, escaped


if __name__ == "__main__":
    main(*sys.argv[1:2])
