"""The axisymmetric reference solver: exact gradients, exact spheres, spectral convergence,
Seifert et al.'s published energies, the SC-BC identity, the ADE limits, and agreement with the
mesh discretization on its own meshes."""

import math
import warnings

import numpy as np
import pytest

import helfrich
from helfrich import axisymmetric as ax
from helfrich.reference_data import SEIFERT_OBLATE, SEIFERT_PROLATE


@pytest.fixture(scope="module")
def prolate90():
    return ax.axisymmetric_shape(0.9, "prolate")


@pytest.mark.parametrize("name", ["e", "A", "V", "M", "closure", "r"])
def test_gradients_are_exact(name):
    B = ax._Basis(12, 96)
    rng = np.random.default_rng(3)
    x = np.concatenate([[3.3], 0.2 * rng.standard_normal(12) / np.arange(1, 13)])
    d = rng.standard_normal(13)
    value, grad = ax._quantities(x, B, 0.7)[name]
    slope = grad @ d
    errors = []
    for h in (1e-3, 1e-4):
        fp = ax._quantities(x + h * d, B, 0.7)[name][0]
        fm = ax._quantities(x - h * d, B, 0.7)[name][0]
        errors.append(np.max(np.abs((fp - fm) / (2 * h) - slope)))
    # central differences of an exact gradient: error O(h^2), 100x smaller per decade of h
    assert errors[1] < 0.02 * errors[0] or errors[1] < 1e-9 * max(np.max(np.abs(slope)), 1.0)


@pytest.mark.parametrize("H0", [0.0, 0.5, -1.0])
def test_round_sphere_is_exact(H0):
    B = ax._Basis(8, 96)
    x = np.concatenate([[np.pi], np.zeros(8)])  # psi = pi t, length pi: the unit sphere
    q = ax._quantities(x, B, H0)
    assert q["A"][0] == pytest.approx(4 * np.pi, rel=1e-13)
    assert q["V"][0] == pytest.approx(4 * np.pi / 3, rel=1e-13)
    assert q["M"][0] == pytest.approx(4 * np.pi, rel=1e-13)
    assert q["e"][0] == pytest.approx((1 - H0) ** 2, rel=1e-12, abs=1e-14)  # e = (1 - H0 R)^2


def test_spectral_convergence():
    # a smooth prolate: the sine series converges geometrically, 16 modes already give 1e-9
    e = [ax.axisymmetric_shape(0.8, "prolate", modes=k).energy for k in (8, 16, 32)]
    assert abs(e[1] - e[2]) < 1e-9
    assert abs(e[0] - e[2]) > 10 * abs(e[1] - e[2])


@pytest.mark.parametrize("v", [0.95, 0.85, 0.75, 0.65, 0.55])
def test_seifert_c0_zero(v):
    # Seifert, Berndl and Lipowsky 1991, read off their figure to about +-0.01-0.02
    p = ax.axisymmetric_shape(v, "prolate", modes=24)
    o = ax.axisymmetric_shape(v, "oblate", modes=24)
    assert p.success and o.success
    assert (p.branch, o.branch) == ("prolate", "oblate")
    assert abs(p.energy - SEIFERT_PROLATE[v]) < 0.01
    assert abs(o.energy - SEIFERT_OBLATE[v]) < 0.01
    assert p.reduced_volume == pytest.approx(v, abs=1e-9)


@pytest.mark.parametrize("H0, v, e_seifert", [(1.2, 0.75, 0.109), (1.2, 0.8, 0.123), (1.2, 0.9, 0.109),
                                              (1.5, 0.75, 0.211), (1.5, 0.8, 0.259), (1.5, 0.85, 0.283)])
def test_seifert_spontaneous_curvature_prolates(H0, v, e_seifert):
    s = ax.axisymmetric_shape(v, "prolate", H0=H0, modes=24)
    assert s.success and s.branch == "prolate"
    assert abs(s.energy - e_seifert) < 0.005  # read off their c0 = 2.4 and 3.0 diagrams


def test_sc_equilibrium_is_a_bc_equilibrium(prolate90):
    # W(H0) = W(0) - 4 kappa_b H0 M + 2 kappa_b H0^2 A: e(H0) = e(0) - 2 H0 Δa + H0^2 at A = 4 pi
    H0 = 0.4
    sc = ax.axisymmetric_shape(0.85, "prolate", H0=H0)
    bc = ax.axisymmetric_shape(0.85, "prolate", reduced_area_difference=sc.reduced_area_difference)
    assert sc.success and bc.success
    assert bc.energy == pytest.approx(sc.energy + 2 * H0 * sc.reduced_area_difference - H0**2, abs=1e-8)


def test_bc_continuation_and_constraint(prolate90):
    s = ax.axisymmetric_shape(0.9, prolate90, reduced_area_difference=1.06)
    assert s.success and s.branch == "prolate"
    assert s.reduced_area_difference == pytest.approx(1.06, abs=1e-9)
    assert s.reduced_volume == pytest.approx(0.9, abs=1e-9)
    assert s.energy > prolate90.energy  # the SC shape is the lowest at its v


def test_ade_limits(prolate90):
    da0 = 1.06
    bc = ax.axisymmetric_shape(0.9, prolate90, reduced_area_difference=da0)
    # kbar -> infinity: e_ADE -> e_BC(da0) from below, the gap ~ e_BC'(da0)^2 / (4 pi kbar)
    gaps = []
    for kbar in (1e4, 1e5):
        s = ax.axisymmetric_shape(0.9, bc, ade_modulus=kbar, reduced_area_difference0=da0)
        assert s.success
        gaps.append(bc.energy - s.energy)
    assert gaps[0] > 0 and gaps[1] > 0
    assert 7 < gaps[0] / gaps[1] < 13  # first order in 1 / kbar
    # kbar -> 0: e_ADE -> e_SC + pi kbar (Δa_SC - da0)^2, first order in kbar
    rises = []
    for kbar in (1e-3, 1e-4):
        s = ax.axisymmetric_shape(0.9, prolate90, ade_modulus=kbar, reduced_area_difference0=da0)
        rises.append(s.energy - prolate90.energy)
    predicted = np.pi * 1e-3 * (prolate90.reduced_area_difference - da0) ** 2
    assert rises[0] == pytest.approx(predicted, rel=1e-2)
    assert 9 < rises[0] / rises[1] < 11


def test_mesh_of_the_shape_converges_to_its_energy(prolate90):
    # the project's own discretization on meshes of the converged profile: area, Δa and e
    # converge to the spectral values at second order in the edge length
    errs = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the mesh comes out oriented outwards
        for edge in (0.16, 0.08, 0.04):
            m = prolate90.mesh(edge)
            errs.append([abs(m.area / (4 * np.pi) - 1), abs(m.reduced_area_difference - prolate90.reduced_area_difference),
                         abs(helfrich.bending_energy(m) / (8 * np.pi) - prolate90.energy)])
    errs = np.array(errs)
    rates = np.log2(errs[:-1] / errs[1:])
    assert np.all(rates > 1.6), rates
    assert errs[-1, 2] < 5e-4


def test_stomatocyte():
    s = ax.axisymmetric_shape(0.55, "stomatocyte", modes=64)
    assert s.success and s.branch == "stomatocyte"
    assert abs(s.energy - 1.98) < 0.01  # Seifert: the stomatocyte branch ~1.98
    finer = ax.axisymmetric_shape(0.55, s, modes=96)
    assert abs(finer.energy - s.energy) < 1e-4  # the neck needs modes: 64 are within 1e-4


def test_pear_below_prolate_at_high_spontaneous_curvature():
    # c0 = 3, v = 0.75: Seifert's pear/dumbbell branch lies far below the prolate (0.211)
    pear = ax.axisymmetric_shape(0.75, "pear", H0=1.5, modes=32)
    assert pear.success and pear.branch == "pear"
    assert pear.energy < 0.15


def test_profile_roundtrip():
    r, z = helfrich.generators.budded_pear_profile(0.8)
    x = ax.profile_coefficients(r, z, modes=64)
    s = ax.AxisymmetricShape(0, 0, 0, 0, 0, x, False, "", "")
    rr, zz = s.profile(4001)
    # the same curve scaled to area 4 pi and mirrored: heights and widths agree to the fit
    scale = x[0] / np.sum(np.hypot(np.diff(r), np.diff(z)))
    assert (zz.max() - zz.min()) == pytest.approx(scale * (z.max() - z.min()), rel=1e-2)
    assert rr.max() == pytest.approx(scale * r.max(), rel=1e-2)


@pytest.mark.parametrize("kwargs, match", [
    ({"reduced_volume": 1.2}, "at most 1"),
    ({"reduced_volume": -0.5}, "reduced_volume"),
    ({"reduced_volume": 0.8, "start": "banana"}, "unknown start"),
    ({"reduced_volume": 0.8, "ade_modulus": 1.0}, "needs both"),
    ({"reduced_volume": 0.8, "modes": 2}, "modes"),
    ({"reduced_volume": 0.8, "H0": float("nan")}, "H0"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ax.axisymmetric_shape(**kwargs)


def test_open_neck_pear_of_the_method_papers_example():
    # H0 = 1.2 (c0 = 2.4), v = 0.8, from two spheres joined by a neck: a pear whose neck stays
    # open (radius 0.114 at 64 and 128 modes, e 0.19553 at both), above the prolate (0.12301);
    # the adaptive mesh from the same start gave 0.1964 (benchmarks/pears.py)
    s = ax.axisymmetric_shape(0.8, "budded", H0=1.2, modes=48)
    assert s.success and s.branch == "pear"
    finer = ax.axisymmetric_shape(0.8, s, H0=1.2, modes=64)
    assert abs(finer.energy - s.energy) < 2e-4
    assert 0.1 < finer.neck_radius < 0.13
    assert finer.energy > ax.axisymmetric_shape(0.8, "prolate", H0=1.2, modes=24).energy + 0.05


def test_eigenvalues_find_the_pear_instability(prolate90):
    # the SC prolate at v = 0.9 is stable within surfaces of revolution; 3e-4 above its Δa the
    # BC prolate is a saddle (the pear instability is at +9.4e-5, benchmarks/bc_axisymmetric.py),
    # and descent from it along the asymmetric modes reaches a pear of lower energy
    sc = ax.axisymmetric_shape(0.9, prolate90, eigenvalues=2)
    assert sc.eigenvalues[0] > 0
    da = sc.reduced_area_difference + 3e-4
    saddle = ax.axisymmetric_shape(0.9, sc, reduced_area_difference=da, eigenvalues=2)
    assert saddle.success and saddle.branch == "prolate" and saddle.eigenvalues[0] < 0 < saddle.eigenvalues[1]
    kicked = ax.AxisymmetricShape(**{**saddle.__dict__, "coefficients": saddle.coefficients.copy()})
    kicked.coefficients[1] += 1e-3
    pear = ax.axisymmetric_shape(0.9, kicked, reduced_area_difference=da, symmetric=False, eigenvalues=1)
    assert pear.success and pear.branch == "pear" and pear.eigenvalues[0] > 0
    assert pear.energy < saddle.energy


def test_sc_pear_instability_at_c0_three():
    # Seifert et al.'s c0 = 2.4 prolate branch ends near v = 0.706 and the c0 = 3.0 one is near
    # its end at v = 0.75 (the mesh's lowest eigenvalue there: 0.297 kappa_b / R0^4, against 5.75
    # at c0 = 2.4, RESULTS.md "From prolate starts"): within surfaces of revolution the c0 = 2.4
    # prolate at v = 0.75 is stable and the c0 = 3.0 one has just become unstable to a pear
    stable = ax.axisymmetric_shape(0.75, "prolate", H0=1.2, modes=48, eigenvalues=1)
    past = ax.axisymmetric_shape(0.75, "prolate", H0=1.5, modes=48, eigenvalues=1)
    assert stable.eigenvalues[0] > 0 > past.eigenvalues[0]
    assert abs(past.eigenvalues[0]) < 0.1 * stable.eigenvalues[0]  # only just past the threshold


@pytest.mark.slow  # about 20 s: 160 modes
def test_c0_three_dumbbell_branch_of_seifert():
    """Seifert, Berndl and Lipowsky (1991), c0 = 3.0 (H0 = 1.5 at R0 = 1): a dumbbell-like branch
    with e ~ 0.057 at v = 0.65 that ends near v = 0.706 at e ~ 0.011 (read off their figure to
    about +-0.01). Within surfaces of revolution it is a symmetric dumbbell with an open neck,
    stable (lowest eigenvalue of the second variation > 0). Measured: e = 0.055928 at v = 0.65
    (neck 0.195, the same at 48 and 96 modes); 0.016391 at v = 0.70 (neck 0.0616; 160 and 256
    modes agree to 1e-6); at v = 0.704 0.01217 (160 modes; 0.01214 at 256), the neck down to 0.038
    and closing as v approaches 1/sqrt(2), where two equal spheres would have e = 0.0074."""
    wide = ax.axisymmetric_shape(0.65, "prolate", H0=1.5, modes=48, eigenvalues=1)
    assert wide.success and abs(wide.energy - 0.057) < 0.01 and wide.eigenvalues[0] > 0
    assert 0.15 < wide.neck_radius < 0.25
    assert abs(ax.axisymmetric_shape(0.65, wide, H0=1.5, modes=64).energy - wide.energy) < 1e-6
    coarse = ax.axisymmetric_shape(0.70, "prolate", H0=1.5, modes=96)
    fine = ax.axisymmetric_shape(0.70, coarse, H0=1.5, modes=160, eigenvalues=1)
    assert fine.success and abs(fine.energy - coarse.energy) < 1e-4 and fine.eigenvalues[0] > 0
    assert 0.055 < fine.neck_radius < 0.07 and fine.neck_radius < coarse.neck_radius
    end = ax.axisymmetric_shape(0.704, fine, H0=1.5, modes=160)
    assert end.success and abs(end.energy - 0.011) < 0.002
    assert end.energy < fine.energy < wide.energy and end.neck_radius < 0.045


@pytest.mark.slow  # about 20 s: continuation at 64-96 modes
def test_c0_two_point_four_pear_branch_of_seifert():
    """Seifert, Berndl and Lipowsky (1991), c0 = 2.4 (H0 = 1.2 at R0 = 1): pear shapes for
    0.706 < v < 0.80, and a second prolate branch with its minimum e ~ 0.037 near v = 0.70 (read
    off their figure). Within surfaces of revolution the open-waisted pear from the budded start
    at v = 0.8 (e = 0.19553) continues down in v as a pear: up-down asymmetric, stable, its e
    falling (0.1443 at 0.77, 0.1110 at 0.75, 0.0628 at 0.72, 0.0442 at 0.708, 128 modes) with its
    waist (0.114 to 0.043). Continued above v = 0.80 it falls onto the prolate (0.12354 at
    0.805), and below v = 0.706 onto the symmetric second branch (0.036736 at v = 0.70)."""
    top = ax.axisymmetric_shape(0.8, "budded", H0=1.2, modes=64)
    assert top.success and top.branch == "pear"
    s, energies, waists = top, [top.energy], [top.neck_radius]
    for v in (0.77, 0.75, 0.72, 0.71):
        s = ax.axisymmetric_shape(v, s, H0=1.2, modes=96, symmetric=False, eigenvalues=1)
        assert s.success and s.branch == "pear" and s.eigenvalues[0] > 0, v
        energies.append(s.energy), waists.append(s.neck_radius)
    assert np.all(np.diff(energies) < 0) and np.all(np.diff(waists) < 0)
    assert abs(energies[2] - 0.1110) < 1e-3 and abs(energies[3] - 0.0628) < 1e-3
    above = ax.axisymmetric_shape(0.805, top, H0=1.2, modes=64, symmetric=False)
    prolate = ax.axisymmetric_shape(0.805, "prolate", H0=1.2, modes=48)
    assert above.success and above.branch == "prolate" and abs(above.energy - prolate.energy) < 1e-5
    below = ax.axisymmetric_shape(0.70, s, H0=1.2, modes=64, symmetric=False)  # 0.036779; 0.036736 at 128
    # prolate: up-down symmetric again (odd modes below 1e-3)
    assert below.success and below.branch == "prolate" and abs(below.energy - 0.037) < 0.002


def _rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("which", ["prolate", "pear"])
def test_project_finds_the_frame_and_lands_on_the_surface(prolate90, which):
    # the shape's own mesh turned, moved and (for the pear, whose bulb fixes a sense) turned
    # upside down, then roughened by 1e-3 along random directions: projecting puts every vertex
    # back within the curve sampling's error (the mesh's own vertices lie on a 2001-point chord
    # polyline, 1.2e-6 off the curve here) plus the noise's tangential part, in the moved frame
    shape = prolate90 if which == "prolate" else ax.axisymmetric_shape(0.75, "pear", H0=1.5, modes=32)
    m = shape.mesh(0.1)
    Q, shift = _rotation(3), np.array([0.3, -2.0, 5.0])
    if which == "pear":
        Q = Q @ np.diag([1.0, -1.0, -1.0])  # the bulb on the other side of the moved frame
    clean = m.vertices @ Q.T + shift
    noise = 1e-3 * np.random.default_rng(4).normal(size=clean.shape)
    p = shape.project(m.with_vertices(clean + noise))
    moved = np.linalg.norm(p.vertices - clean, axis=1)
    assert moved.max() < 5e-3  # the tangential part of 1e-3 noise (at most a few sigma), not a wrong frame
    # on the surface: the moved clean mesh goes back onto itself, and a projection stays put
    assert np.abs(shape.project(m.with_vertices(clean)).vertices - clean).max() < 1e-5
    assert np.abs(shape.project(p).vertices - p.vertices).max() < 1e-8


def test_project_weighs_the_sense_by_area_not_by_vertex():
    # a pear meshed finely on one side only, as an adaptive run crowds vertices into a neck or a
    # cup: counted by vertex its third moment has the other sign from the surface's, and a
    # frame turned by it would miss by the pear's asymmetry (0.5); by area it lands on the surface
    from helfrich.adapt import split_long_edges
    from helfrich.geometry import vertex_areas

    shape = ax.axisymmetric_shape(0.75, "pear", H0=1.5, modes=32)
    m = shape.mesh(0.1)
    z = m.vertices[:, 2] - np.average(m.vertices[:, 2], weights=vertex_areas(m.vertices, m.faces))
    fine, _, _ = split_long_edges(m, np.where(z > 0, 0.03, 1.0))
    w = vertex_areas(fine.vertices, fine.faces)
    zf = fine.vertices[:, 2] - np.average(fine.vertices[:, 2], weights=w)
    assert np.sign(np.mean(zf ** 3)) != np.sign(np.average(zf ** 3, weights=w))  # the case this test is for
    moved = np.linalg.norm(shape.project(fine).vertices - fine.vertices, axis=1)
    assert moved.mean() < 2e-4 and moved.max() < 5e-3  # the split points' own distance from the curve


def test_distances_are_in_units_of_r0_whatever_the_mesh_unit(prolate90):
    # the shape's mesh blown up 1 % beyond a unit of 3 R0, turned and moved. Scaled back to A = 4 pi
    # it lies on the surface again, but for the inscribed mesh's own area deficit (about half of
    # it in distance); the distances are those of projecting the mesh scaled by hand, and do not
    # depend on the unit
    m = prolate90.mesh(0.08)
    Q, shift = _rotation(5), np.array([1.0, 2.0, -3.0])
    big = m.with_vertices((3.03 * m.vertices) @ Q.T + shift)
    d = prolate90.distances(big)
    unit = big.with_vertices(np.sqrt(4 * np.pi / big.area) * big.vertices)
    np.testing.assert_allclose(d, np.linalg.norm(prolate90.project(unit).vertices - unit.vertices, axis=1), atol=1e-12)
    np.testing.assert_allclose(prolate90.distances(m.with_vertices(0.2 * m.vertices)), prolate90.distances(m),
                               atol=1e-9)
    deficit = 1 - m.area / (4 * np.pi)
    assert d.max() < deficit  # about half the deficit: the 1 % offset is gone, not kept
    with pytest.raises(TypeError, match="helfrich.Mesh"):
        prolate90.distances(m.vertices)


def test_project_rejects_what_it_cannot_place(prolate90):
    with pytest.raises(TypeError, match="helfrich.Mesh"):
        prolate90.project(np.zeros((4, 3)))
    with pytest.raises(helfrich.MeshError, match="topological sphere"):
        prolate90.project(helfrich.torus())
    with pytest.raises(ValueError, match="samples must be an integer >= 3"):
        prolate90.project(prolate90.mesh(0.2), samples=2)
