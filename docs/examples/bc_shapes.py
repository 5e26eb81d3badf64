"""Three bilayer-coupling shapes at v = 0.9, beside the surfaces of revolution of
helfrich.axisymmetric: at Δa = 1.08 a pear, which the mesh converges to at second order; at
Δa = 1.03, between the SC oblate and prolate lines, a triaxial shape that no surface of
revolution comes near (Heinrich, Svetina and Žekš 1993); and at Δa = 1.01, below the SC oblate
line, a cup (an open stomatocyte). The cup needs the stability check: the up-down symmetric
oblate that the descent reaches first is a saddle there, and the run steps off it along its
unstable mode.  python docs/examples/bc_shapes.py [OUT_DIR]"""

import sys
from pathlib import Path

import helfrich
from helfrich.axisymmetric import axisymmetric_shape
from helfrich.branches import principal_axes  # of the surface, by area
from helfrich.generators import branch_start


def main(out_dir="out", resolution=4, v=0.9):
    out = Path(out_dir)
    pear_ref = axisymmetric_shape(v, "pear", reduced_area_difference=1.08)
    sc_prolate = axisymmetric_shape(v, "prolate")
    oblate_ref = axisymmetric_shape(v, axisymmetric_shape(v, "oblate"), reduced_area_difference=1.03)
    prolate_ref = axisymmetric_shape(v, sc_prolate, reduced_area_difference=1.03)
    cup_ref = axisymmetric_shape(v, "stomatocyte", reduced_area_difference=1.01)
    runs = {}
    for name, start, da, check in (("bc_pear", "pear", 1.08, False), ("bc_triaxial", "prolate", 1.03, False),
                                   ("bc_cup", "prolate", 1.01, True)):
        runs[name] = helfrich.relax(branch_start(start, v, resolution), reduced_volume=v, reduced_area_difference=da,
                                    optimizer="newton", max_iter=500, stability=check)
    for name, res in runs.items():
        helfrich.write(out / f"{name}.vtu", res.mesh, point_data={"H": res.H})
        a = principal_axes(res.mesh)
        try:
            helfrich.snapshot(res.mesh, out / f"{name}.png", views=("iso", "side"),
                              title=f"Δa = {res.terms.reduced_area_difference:.2f}: {res.branch}, e = {res.e:.4f}, "
                                    f"axes {a[0]:.2f} / {a[1]:.2f} / {a[2]:.2f}")
        except helfrich.RenderError as exc:  # no GL here: the meshes are still written
            print(f"no picture: {exc}")
    pear, tri = runs["bc_pear"], runs["bc_triaxial"]
    print(f"pear (Δa = 1.08): {pear.status}, e = {pear.e:.5f}; surface of revolution {pear_ref.energy:.5f} "
          f"({pear.e / pear_ref.energy - 1:+.2%})")
    a = principal_axes(tri.mesh)
    print(f"triaxial (Δa = 1.03): {tri.status}, e = {tri.e:.5f}, axes {a[0]:.3f} / {a[1]:.3f} / {a[2]:.3f}; "
          f"surfaces of revolution there: oblate {oblate_ref.energy:.4f}, prolate {prolate_ref.energy:.4f}; "
          f"the SC prolate at v = {v}: {sc_prolate.energy:.4f}")
    cup = runs["bc_cup"]
    print(f"cup (Δa = 1.01): {cup.status}, {cup.branch}, e = {cup.e:.5f}; surface of revolution {cup_ref.energy:.5f} "
          f"({cup.e / cup_ref.energy - 1:+.2%})")
    return runs, {"pear": pear_ref, "oblate": oblate_ref, "prolate": prolate_ref, "sc_prolate": sc_prolate,
                  "cup": cup_ref}


if __name__ == "__main__":
    main(*sys.argv[1:2])
