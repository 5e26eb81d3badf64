"""The bilayer-coupling (BC) and area-difference-elasticity (ADE) models against the
spontaneous-curvature (SC) model they are exactly related to (docs/models.md):

    W_SC = 2 kappa_b int H^2 - 4 kappa_b H0 M + 2 kappa_b H0^2 A,

so an SC equilibrium at (v, H0) is a BC equilibrium at its own Delta a with lambda_M = 4 kappa_b H0,
and ADE interpolates: SC as kbar -> 0, BC at Delta a0 as kbar -> infinity."""

import json
import math

import numpy as np
import pytest

import helfrich
from helfrich.branches import principal_axes
from helfrich.generators import branch_start
from helfrich.sweep import classify_shape

from conftest import fitted_rate


def sc_and_predicted_bc(start, v, H0, **kw):
    """An SC equilibrium and the BC energy (H0 = 0) its identity predicts, in units of e."""
    sc = helfrich.relax(start, reduced_volume=v, H0=H0, **kw)
    t = sc.terms
    W_bc = t.bending + 4 * H0 * t.total_mean_curvature - 2 * H0**2 * t.area  # kappa_b = 1
    return sc, W_bc / (8 * math.pi)


@pytest.mark.parametrize("family, v, H0", [("prolate", 0.85, 0.5), ("oblate", 0.8, -0.5)])
def test_sc_equilibrium_is_a_bc_equilibrium(family, v, H0):
    """BC relaxed from the SC equilibrium, at its Delta a: already stationary, with lambda_M =
    4 kappa_b H0 and the predicted energy. For the lumped estimator the identity is exact for
    the discrete energies (sum A_i kappa_i = sum b_i = M), so the energy agrees to the solver's
    accuracy, and the BC run's dual gradient norm at the SC equilibrium is the SC run's (measured
    within 0.9 %): asked for 1.5x that norm, BC stops before its first iteration; asked for
    gtol 1e-5, within a few. (The SC run stops at its redistributions' floor, not at gtol 1e-6:
    on the 642-vertex oblate at 1.6e-5, by ftol, and at 2.1e-5 with a rounding-level change of
    the retraction, which then took BC 10 iterations to 1e-5: that check follows the rounding.)
    lambda_M to 1 % (it is the multiplier of a constraint whose gradient is nearly dependent on
    dA and dV on near-spherical shapes; measured 0.02 %)."""
    sc, e_pred = sc_and_predicted_bc(branch_start(family, v, 3), v, H0, gtol=1e-6)
    assert sc.converged
    da = sc.terms.reduced_area_difference
    at_sc = helfrich.relax(sc.mesh, reduced_volume=v, reduced_area_difference=da, gtol=1.5 * sc.gradient_norm)
    assert at_sc.converged and at_sc.iterations == 0, at_sc.message
    assert at_sc.gradient_norm == pytest.approx(sc.gradient_norm, rel=0.05)
    bc = helfrich.relax(sc.mesh, reduced_volume=v, reduced_area_difference=da, gtol=1e-5)
    assert bc.converged and bc.iterations <= 5, bc.message
    assert bc.terms.reduced_area_difference == pytest.approx(da, abs=1e-10)
    assert len(bc.multipliers) == 3 and bc.multipliers[2] == pytest.approx(4 * H0, rel=1e-2)
    assert bc.e == pytest.approx(e_pred, rel=1e-6)
    assert np.abs(bc.mesh.vertices - sc.mesh.vertices).max() < 1e-3


@pytest.mark.slow  # four relaxations, about 15 s
def test_bc_from_another_start_reaches_the_sc_energy_within_the_discretisation_error():
    """BC from another spheroid reaches the energy the SC equilibrium predicts (a prolate; the
    oblate case is the next test). The tolerance is the discretisation error of that SC run,
    measured by its two estimators' disagreement |e - e_check| (1.3e-3 at 642 vertices; the BC
    gap was 8.4e-4). The prolate gap closes under refinement (measured 3.2e-3 at 162 vertices, 8.4e-4 at 642, 4.9e-5
    at 2562). The shapes agree less well than the energies: on the prolate band Delta a hardly
    depends on the shape at fixed v, so the BC energy is flat along a family of shapes
    (docs/models.md)."""
    gaps = {}
    for level in (2, 3):
        sc, e_pred = sc_and_predicted_bc(helfrich.ellipsoid(1, 1, 2.0, resolution=level), 0.75, 0.3, gtol=1e-6)
        bc = helfrich.relax(helfrich.ellipsoid(1, 1, 1.7, resolution=level), reduced_volume=0.75,
                            reduced_area_difference=sc.terms.reduced_area_difference, gtol=1e-6)
        assert sc.converged and bc.converged, bc.message
        gaps[level] = abs(bc.e - e_pred) / e_pred
        if level == 3:
            assert gaps[3] < abs(sc.e - sc.e_check)
    assert gaps[2] / gaps[3] > 2.0  # the error of a second-order scheme, halving h: measured 3.8


@pytest.mark.slow  # four relaxations, about 40 s
def test_bc_oblate_from_another_start_reaches_the_sc_energy_as_the_mesh_is_refined():
    """The oblate case of the test above, at 642 and 2562 vertices. The BC run ends on its own
    vertex distribution, so its energy and the SC prediction are two discrete energies of the
    same shape on different meshes: their difference is bounded by the sum of the two runs'
    discretisation errors, each measured by its estimators' disagreement |e - e_check|.
    Measured (2026-12-20): |e_BC - e_pred| = 1.08e-3 against 7.4e-4 + 5.8e-4 at 642 vertices,
    5.0e-4 against 2.8e-4 + 3.5e-4 at 2562; the gap halves with h (ratio 2.1). At 642 vertices
    alone the gap sits at the SC run's error (it was 5.8e-4 relative on one machine and 7.5e-4
    on another: the redistributions the two runs make depend on rounding), hence the second level."""
    gaps = {}
    for level in (3, 4):
        sc, e_pred = sc_and_predicted_bc(helfrich.ellipsoid(1, 1, 0.45, resolution=level), 0.8, -0.5, gtol=1e-6)
        bc = helfrich.relax(helfrich.ellipsoid(1, 1, 0.6, resolution=level), reduced_volume=0.8,
                            reduced_area_difference=sc.terms.reduced_area_difference, gtol=1e-6)
        assert sc.converged and bc.converged, bc.message
        gaps[level] = abs(bc.e - e_pred)
        assert gaps[level] < abs(sc.e - sc.e_check) + abs(bc.e - bc.e_check)
        assert classify_shape(bc.mesh, bc.H) == "oblate"
    assert gaps[3] / gaps[4] > 1.5  # halving h: measured 2.1


@pytest.mark.slow  # seven relaxations of 162 vertices, about 40 s
def test_ade_tends_to_sc_and_to_bc_with_rates():
    """kbar -> 0 (from the SC equilibrium): Delta a moves by O(kbar) and the bending energy by
    O(kbar^2), because the SC state is stationary (measured slopes 1.00 and 2.00). kbar -> infinity
    (from the BC equilibrium at Delta a0): |Delta a - Delta a0| = O(1/kbar) (slope -1)."""
    v = 0.8
    start = branch_start("prolate", v, 2)
    sc = helfrich.relax(start, reduced_volume=v, gtol=1e-7, ftol=0)
    da_sc = sc.terms.reduced_area_difference
    da0 = da_sc + 0.002
    small = (0.25, 0.5, 1.0)
    runs = [helfrich.relax(sc.mesh, reduced_volume=v, ade_modulus=k, reduced_area_difference0=da0, gtol=1e-6, ftol=0)
            for k in small]
    assert all(r.converged for r in runs)
    shift = [r.terms.reduced_area_difference - da_sc for r in runs]
    assert all(s > 0 for s in shift)  # towards Delta a0
    assert fitted_rate(small, shift) == pytest.approx(1.0, abs=0.05)
    assert fitted_rate(small, [r.e - sc.e for r in runs]) == pytest.approx(2.0, abs=0.1)

    bc = helfrich.relax(sc.mesh, reduced_volume=v, reduced_area_difference=da0, gtol=1e-6, ftol=0, max_iter=1500)
    large = (1e4, 2e4, 4e4)
    runs = [helfrich.relax(bc.mesh, reduced_volume=v, ade_modulus=k, reduced_area_difference0=da0, gtol=1e-6, ftol=0,
                           max_iter=300) for k in large]
    miss = [da0 - r.terms.reduced_area_difference for r in runs]
    assert all(m > 0 for m in miss)  # short of Delta a0, on the side of the SC state
    assert fitted_rate(large, miss) == pytest.approx(-1.0, abs=0.15)


def test_model_options_are_checked():
    m = helfrich.ellipsoid(1, 1, 1.4, resolution=2)
    with pytest.raises(ValueError, match="held exactly: use constraints='exact'"):
        helfrich.RelaxOptions(reduced_area_difference=1.05, constraints="penalty", c_A=1.0)
    with pytest.raises(ValueError, match="not both"):
        helfrich.RelaxOptions(reduced_area_difference=1.05, ade_modulus=1.0, reduced_area_difference0=1.05)
    with pytest.raises(ValueError, match="needs the preferred reduced area difference"):
        helfrich.RelaxOptions(ade_modulus=1.0)
    with pytest.raises(ValueError, match="no effect without ade_modulus"):
        helfrich.RelaxOptions(reduced_area_difference0=1.1)
    with pytest.raises(ValueError, match="reduced_area_difference must be finite, got nan"):
        helfrich.RelaxOptions(reduced_area_difference=float("nan"))
    with pytest.raises(ValueError, match="round sphere, whose reduced area difference is 1"):
        helfrich.RelaxOptions(reduced_volume=1.0, reduced_area_difference=1.1).targets(m)


def test_bc_run_reaches_its_targets_and_resumes(tmp_path):
    """A BC run from a start far from its Delta a (homotopy) ends on all three targets; its
    checkpoint carries the homotopy state of M, so a resumed run ends on them too."""
    start = helfrich.ellipsoid(1, 1, 1.3, resolution=2)
    ck = tmp_path / "bc.npz"
    first = helfrich.relax(start, reduced_volume=0.9, reduced_area_difference=1.04, max_iter=3, checkpoint=ck)
    assert not first.converged and first.terms.reduced_area_difference != pytest.approx(1.04, abs=1e-6)
    r = helfrich.relax(start, reduced_volume=0.9, reduced_area_difference=1.04, resume=ck, max_iter=1500)
    assert r.converged, r.message
    assert r.terms.reduced_area_difference == pytest.approx(1.04, abs=1e-9)
    assert r.reduced_volume == pytest.approx(0.9, abs=1e-9) and abs(r.area_error) < 1e-9
    assert r.targets.reduced_area_difference == pytest.approx(1.04, rel=1e-12)
    assert {"lambda_mean_curvature", "reduced_area_difference"} <= set(r.history[-1])
    with pytest.raises(helfrich.errors.CheckpointError, match="no bilayer-coupling state"):
        plain = tmp_path / "plain.npz"
        helfrich.relax(start, reduced_volume=0.9, max_iter=2, checkpoint=plain)
        helfrich.relax(start, reduced_volume=0.9, reduced_area_difference=1.04, resume=plain,
                       resume_with_new_options=True)


def test_cli_reports_the_area_difference_in_every_model(tmp_path):
    from helfrich.cli.relax import main

    out = tmp_path / "e.vtu"
    assert main(["--generate", "ellipsoid", "--axes", "1,1,1.5", "--resolution", "2", "--max-iter", "0", "-o",
                 str(out), "-q"]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    m = helfrich.read(out)
    assert s["reduced_area_difference"] == pytest.approx(m.reduced_area_difference, rel=1e-12)
    assert s["total_mean_curvature"] == pytest.approx(m.total_mean_curvature, rel=1e-12)
    out = tmp_path / "bc.vtu"
    assert main(["--generate", "ellipsoid", "--axes", "1,1,1.5", "--resolution", "2", "--reduced-volume", "0.9",
                 "--reduced-area-difference", "1.04", "-o", str(out), "-q"]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["status"] == "converged" and s["reduced_area_difference"] == pytest.approx(1.04, abs=1e-9)
    assert s["targets"]["reduced_area_difference"] == pytest.approx(1.04, rel=1e-12)
    assert s["multipliers"]["mean_curvature"] is not None
    assert main(["--generate", "icosphere", "--resolution", "1", "--ade-modulus", "1", "-o",
                 str(tmp_path / "x.vtu")]) == 2


def test_unreachable_area_difference_says_so():
    """Delta a = 0.6 at v = 0.95 is below the stomatocyte limit line (0.81 there): the homotopy
    cannot get there, and the message names the Delta a reached and the target."""
    r = helfrich.relax(helfrich.icosphere(2), reduced_volume=0.95, reduced_area_difference=0.6, max_iter=200)
    assert r.status == "mesh_degenerate" and not r.converged
    assert "reduced area difference 1.00" in r.message and "on the way to 0.6000" in r.message


@pytest.mark.slow  # two Newton relaxations (642 and 2562 vertices) and one axisymmetric solve, about 10 s
def test_bc_pear_converges_to_the_axisymmetric_reference():
    """A BC pear (v = 0.9, Δa = 1.08) against the converged surface of revolution of
    helfrich.axisymmetric, which shares no code with the mesh: the error falls at second order
    (measured 5.2e-3 at 642 vertices, 1.3e-3 at 2562, 3.4e-4 at 10242: ratios 4.1 and 3.8)."""
    from helfrich.axisymmetric import axisymmetric_shape

    ref = axisymmetric_shape(0.9, "pear", reduced_area_difference=1.08)
    assert ref.success and ref.branch == "pear"
    errors = []
    for level in (3, 4):
        r = helfrich.relax(branch_start("pear", 0.9, level), reduced_volume=0.9, reduced_area_difference=1.08,
                           optimizer="newton", max_iter=300, stability=False)
        assert r.converged and r.branch == "pear", r.message
        errors.append(r.e - ref.energy)
    assert errors[0] > 0 and errors[1] > 0  # the discrete energy lies above the smooth one here
    assert errors[0] / errors[1] > 3.0
    assert errors[1] < 2e-3


def test_bc_between_the_sc_lines_is_not_axisymmetric():
    """At v = 0.9 the SC oblate has Δa = 1.0217 and the SC prolate 1.0504. In between, a surface
    of revolution pays dearly for Δa (helfrich.axisymmetric: 1.497 on the oblate branch and 1.584
    on the prolate one at Δa = 1.03), and the BC equilibrium is a triaxial ellipsoid-like shape
    instead (Heinrich, Svetina and Žekš, Phys. Rev. E 48, 3112, 1993): measured e = 1.2083 at
    642 vertices, principal axes of the surface 0.50, 0.69, 0.88. It lies above the SC prolate
    (1.1896, the lowest energy at v = 0.9) and far below both axisymmetric branches."""
    from helfrich.axisymmetric import axisymmetric_shape

    r = helfrich.relax(branch_start("prolate", 0.9, 3), reduced_volume=0.9, reduced_area_difference=1.03,
                       optimizer="newton", max_iter=300, stability=False)
    assert r.converged, r.message
    a = principal_axes(r.mesh)
    assert a[1] / a[0] > 1.1 and a[2] / a[1] > 1.2  # three distinct axes: no axis of revolution
    assert r.branch == "triaxial"
    sc = axisymmetric_shape(0.9, "prolate", modes=24)
    bc_oblate = axisymmetric_shape(0.9, axisymmetric_shape(0.9, "oblate", modes=24), reduced_area_difference=1.03)
    bc_prolate = axisymmetric_shape(0.9, sc, reduced_area_difference=1.03)
    assert bc_oblate.success and bc_prolate.success
    assert sc.energy - 0.01 < r.e < min(bc_oblate.energy, bc_prolate.energy) - 0.2


def test_ade_prolate_converges_to_the_surface_of_revolution():
    """ADE (kbar = 2 kappa_b, Δa0 = 1.12) at v = 0.85 from the prolate start, against the
    axisymmetric ADE minimum (helfrich.axisymmetric: total e = 1.293463, bending 1.285676,
    Δa = 1.084797). Measured total-energy errors -1.10e-3 at 642 vertices and -2.7e-4 at 2562:
    second order."""
    from helfrich.axisymmetric import axisymmetric_shape

    ref = axisymmetric_shape(0.85, "prolate", ade_modulus=2.0, reduced_area_difference0=1.12)
    assert ref.success and ref.branch == "prolate"
    errors = []
    for level in (3, 4):
        r = helfrich.relax(branch_start("prolate", 0.85, level), reduced_volume=0.85, ade_modulus=2.0,
                           reduced_area_difference0=1.12, optimizer="newton", max_iter=300, stability=False)
        assert r.converged and r.branch == "prolate", r.message
        errors.append(abs(r.terms.total / (8 * math.pi) - ref.energy))
    assert errors[0] / errors[1] > 3.0 and errors[1] < 5e-4
