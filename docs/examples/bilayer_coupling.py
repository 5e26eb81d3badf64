"""The spontaneous-curvature and bilayer-coupling models are one model seen two ways: relax an SC
prolate at H0, read off its reduced area difference, then relax the BC model at that Delta a
(H0 = 0) from another start, and compare with W_BC = W_SC + 4 kappa_b H0 M - 2 kappa_b H0^2 A and
lambda_M = 4 kappa_b H0.  python docs/examples/bilayer_coupling.py [OUT_DIR]"""

import math
import sys
from pathlib import Path

import helfrich


def main(out_dir="out", resolution=4, v=0.75, H0=0.3):
    out = Path(out_dir)
    sc = helfrich.relax(helfrich.ellipsoid(1, 1, 2.0, resolution=resolution), reduced_volume=v, H0=H0, gtol=1e-6)
    t = sc.terms
    e_pred = (t.bending + 4 * H0 * t.total_mean_curvature - 2 * H0**2 * t.area) / (8 * math.pi)
    bc = helfrich.relax(helfrich.ellipsoid(1, 1, 1.7, resolution=resolution), reduced_volume=v,
                        reduced_area_difference=t.reduced_area_difference, gtol=1e-6, max_iter=5000)  # slow: a flat family
    helfrich.write(out / "sc.vtu", sc.mesh, point_data={"H": sc.H})
    helfrich.write(out / "bc.vtu", bc.mesh, point_data={"H": bc.H})
    print(f"SC at H0 = {H0}: {sc.status}, e = {sc.e:.5f}, Delta a = {t.reduced_area_difference:.5f}")
    print(f"BC at that Delta a, from another start: {bc.status}, e = {bc.e:.5f} (predicted {e_pred:.5f}, "
          f"{abs(bc.e / e_pred - 1):.1e} apart; discretisation error {abs(sc.e - sc.e_check):.1e})")
    print(f"lambda_M = {bc.multipliers[2]:.3f} (4 kappa_b H0 = {4 * H0:.3f}; ill-determined on the prolate band, "
          "see docs/models.md)")
    return sc, bc, e_pred


if __name__ == "__main__":
    main(*sys.argv[1:2])
