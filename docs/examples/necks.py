"""Shapes with necks on adaptive meshes: a stomatocyte (c0 = 0, v = 0.55), a bud (H0 = 2,
v = 0.75, A = 4 pi), a pear (H0 = 1.2, v = 0.75, A = 4 pi) and a dumbbell (H0 = 1.2, v = 0.70,
A = 4 pi), pictured (the cup cut open).
python docs/examples/necks.py [OUT_DIR]

The stomatocyte relaxes from the cup start ``generators.stomatocyte`` with Newton steps; the
bud from the pear start ``generators.budded_pear``, with edges down to h_min = 0.005 at the
neck, until the neck closes below the mesh's resolution (status ``budded``, neck radius
< 2.5 h_min), where the result compares e with the two-sphere limit. The pear relaxes from the same
start at H0 = 1.2, where its waist stays open (Seifert's pear branch), and is compared with the
pear of revolution (``helfrich.axisymmetric``). The dumbbell is reached by
continuation: the prolate relaxed on a fixed mesh at v = 0.72, where it is stable, then relaxed
to v = 0.70 on an adaptive mesh, which resolves the neck the fixed mesh collapses."""

import math
import sys
from pathlib import Path

import helfrich
from helfrich.axisymmetric import axisymmetric_shape
from helfrich.generators import budded_pear, stomatocyte


def main(out_dir="out", edge_angle=0.1, max_iter=400, neck=0.2, h_min=0.005, prolate_resolution=4):
    out = Path(out_dir)
    cup = helfrich.relax(stomatocyte(0.55), reduced_volume=0.55, adaptive=True, edge_angle=edge_angle,
                         optimizer="newton", max_iter=max_iter, stability=False)
    bud = helfrich.relax(budded_pear(0.75, neck=neck, lip=min(0.1, neck)), reduced_volume=0.75, H0=2.0,
                         area=4 * math.pi, adaptive=True, edge_angle=edge_angle, h_min=h_min, optimizer="newton",
                         max_iter=2 * max_iter, stability=False)
    pear = helfrich.relax(budded_pear(0.75), reduced_volume=0.75, H0=1.2, area=4 * math.pi, adaptive=True,
                          edge_angle=edge_angle, h_min=h_min, optimizer="newton", max_iter=2 * max_iter,
                          stability=False)
    prolate = helfrich.relax(helfrich.ellipsoid(1, 1, 2, resolution=prolate_resolution), reduced_volume=0.72, H0=1.2,
                             area=4 * math.pi, max_iter=3000, stability=False)
    dumbbell = helfrich.relax(prolate.mesh, reduced_volume=0.70, H0=1.2, area=4 * math.pi, adaptive=True,
                              edge_angle=edge_angle, h_min=h_min, optimizer="newton", max_iter=max_iter, stability=False)
    shapes = (("stomatocyte", cup, True), ("budded", bud, False), ("pear", pear, False),
              ("dumbbell", dumbbell, False))  # the cup's inside matters
    for name, res, cut in shapes:
        helfrich.write(out / f"{name}.vtu", res.mesh, point_data={"H": res.H})
        try:
            helfrich.snapshot(res.mesh, out / f"{name}.png", views=("iso", "side"), cut_open=cut,
                              title=f"{name}: e = {res.e:.4f}, {res.mesh.n_vertices} vertices")
        except helfrich.RenderError as exc:  # no GL here: the meshes are still written
            print(f"no picture: {exc}")
    print(f"stomatocyte: {cup.status}, branch {cup.branch}, e = {cup.e:.5f} (Seifert about 1.98)")
    limit = bud.neck["limit_e"] if bud.neck else float("nan")
    print(f"bud: {bud.status}, e = {bud.e:.5f}, two-sphere limit {limit:.5f}")
    of_revolution = axisymmetric_shape(0.75, "budded", H0=1.2, modes=96)
    print(f"pear: {pear.status}, e = {pear.e:.5f}, the pear of revolution {of_revolution.energy:.5f}")
    print(f"dumbbell: {dumbbell.status}, e = {dumbbell.e:.5f} (Seifert about 0.037)")
    return cup, bud, pear, dumbbell


if __name__ == "__main__":
    main(*sys.argv[1:2])
