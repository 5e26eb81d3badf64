"""Pointwise curvature by local polynomial fits: exact values, convergence rates, libigl's
quadric fit as an independent implementation of degree 2, fallbacks and bad input."""

import math
import warnings

import numpy as np
import pytest

import helfrich
from helfrich import MeshError, UnresolvedPatchWarning, fit_curvature
from helfrich.geometry import vertex_areas, vertex_normals
from helfrich.reference_data import exact_mean_curvature

from conftest import need, regular_tetrahedron, spike

AXES = np.array([1.0, 1.5, 0.8])  # the reference ellipsoid of helfrich.reference_data


def rel_l2(mesh, value, exact):
    A = vertex_areas(mesh.vertices, mesh.faces)
    return math.sqrt(np.sum(A * (value - exact) ** 2) / np.sum(A * exact**2))


def ellipsoid_gaussian(X):
    """K = 1 / (a^2 b^2 c^2 (x^2/a^4 + y^2/b^4 + z^2/c^4)^2) on x^2/a^2 + y^2/b^2 + z^2/c^2 = 1."""
    return 1.0 / (np.prod(AXES**2) * np.sum(X**2 / AXES**4, axis=1) ** 2)


def ellipsoid_normal(X):
    g = X / AXES**2
    return g / np.linalg.norm(g, axis=1)[:, None]


def test_degree_two_is_libigls_quadric_fit():
    """libigl's principal_curvature over 2 rings fits the same quadric (frame from the
    area-weighted normal, linear terms, no constant): an independent, compiled implementation.
    Measured max difference 4e-15 against |H| up to 1.9."""
    igl = need("igl")
    m = helfrich.irregular_ellipsoid(*AXES, 4, seed=3)
    ours = fit_curvature(m, degree=2).mean
    _, _, k1, k2, *_ = igl.principal_curvature(m.vertices, m.faces, radius=2)
    assert np.abs(ours - 0.5 * (k1 + k2)).max() < 1e-10


def _errors(family, degree, levels):
    out = []
    for nv in levels:
        m = helfrich.generators.reference_surface(family, nv, irregular=True, seed=11)
        out.append(rel_l2(m, fit_curvature(m, degree).mean, exact_mean_curvature(family, m.vertices)))
    return np.array(out)


@pytest.mark.parametrize("family", ["ellipsoid", "torus"])
def test_convergence_rates_on_irregular_meshes(family):
    """Each level halves the edge length. Measured ratios of the L2 error of H per level,
    2.5k -> 10k -> 41k vertices (ellipsoid; torus): degree 2 2.4, 2.1; 3.3, 2.7. Degree 3 4.0, 4.0;
    3.9, 4.0. Degree 4 8.2, 7.8; 8.3, 8.1. Orders 1, 2 and 3, asserted with a margin: log2 of
    the ratios >= 0.8, 1.8 and 2.7."""
    levels = (2562, 10242, 40962)
    errs = {d: _errors(family, d, levels) for d in (2, 3, 4)}
    rates = {d: np.log2(e[:-1] / e[1:]) for d, e in errs.items()}
    assert rates[2].min() > 0.8, rates
    assert rates[3].min() > 1.8, rates
    assert rates[4].min() > 2.7, rates
    assert errs[4][-1] < errs[3][-1] / 10 < errs[2][-1] / 10, errs  # measured 4.5e-6, 4.5e-4, 2.0e-3 (ellipsoid)


def test_gaussian_and_principal_curvatures_and_normals_on_an_ellipsoid():
    """Against the exact K, normals and Gauss-Bonnet (integral of K = 4 pi) on an irregular
    ellipsoid with 10k vertices. Measured: L2 of K 7.6e-5; normals at most 1.4e-5 rad off (the
    area-weighted vertex normals: 4.6e-2); Gauss-Bonnet 2.6e-4 off, the error of the vertex-area
    quadrature."""
    m = helfrich.irregular_ellipsoid(*AXES, 5, seed=5)
    X = m.vertices
    fit = fit_curvature(m)
    assert (fit.degree == 4).all() and fit.resolved.all() and (fit.rings == 2).all()
    assert rel_l2(m, fit.gaussian, ellipsoid_gaussian(X)) < 5e-4
    exact_n = ellipsoid_normal(X)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", fit.normal, exact_n), -1, 1))
    area_weighted = np.arccos(np.clip(np.einsum("ij,ij->i", vertex_normals(X, m.faces), exact_n), -1, 1))
    assert angle.max() < 1e-4 and angle.max() < area_weighted.max() / 10
    gauss_bonnet = np.sum(vertex_areas(X, m.faces) * fit.gaussian) / (4 * np.pi)
    assert abs(gauss_bonnet - 1) < 1e-3
    # the principal curvatures are the roots: k1 >= k2, mean and product
    assert np.all(fit.k1 >= fit.k2)
    np.testing.assert_allclose(0.5 * (fit.k1 + fit.k2), fit.mean, rtol=1e-12)
    np.testing.assert_allclose(fit.k1 * fit.k2, fit.gaussian, rtol=1e-9)


def test_torus_gauss_bonnet_and_the_sign_of_K():
    """A torus (R = 3, r = 1) has total Gaussian curvature 0; K > 0 on its outer half
    (rho > R), K < 0 on the inner one. Measured at 10.8k vertices: |sum A K| / sum A |K| = 7.2e-4
    (the vertex-area quadrature's error), max error of H 3.1e-3 of max |H|."""
    m = helfrich.irregular_torus(3, 1, 60, seed=2)
    fit = fit_curvature(m)
    A = vertex_areas(m.vertices, m.faces)
    assert abs(np.sum(A * fit.gaussian)) < 2e-3 * np.sum(A * np.abs(fit.gaussian))
    exact = exact_mean_curvature("torus", m.vertices)
    assert np.abs(fit.mean - exact).max() < 1e-2 * np.abs(exact).max()
    outer = np.hypot(m.vertices[:, 0], m.vertices[:, 1]) - 3.0  # r cos(phi)
    away = np.abs(outer) > 0.05  # K vanishes on the top and bottom circles
    np.testing.assert_array_equal(fit.gaussian[away] > 0, outer[away] > 0)


def test_principal_directions_on_a_torus():
    """On the torus (R = 3, r = 1) the tube circles carry k1 = 1/r = 1 and the parallels
    k2 = cos(phi) / (R + r cos(phi)) <= 1/4: direction2 is the azimuthal direction, direction1
    the meridian. Measured at 10.8k irregular vertices: |direction2 . e_phi| >= 1 - 3.8e-6, k1 within
    2.6e-3 of 1."""
    m = helfrich.irregular_torus(3, 1, 60, seed=2)
    fit = fit_curvature(m)
    X = m.vertices
    e_phi = np.stack([-X[:, 1], X[:, 0], np.zeros(len(X))], axis=1)
    e_phi /= np.linalg.norm(e_phi, axis=1)[:, None]
    assert np.abs(np.einsum("ij,ij->i", fit.direction2, e_phi)).min() > 1 - 1e-5
    assert np.abs(fit.k1 - 1.0).max() < 1e-2
    for d in (fit.direction1, fit.direction2):
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
        assert np.abs(np.einsum("ij,ij->i", d, fit.normal)).max() < 1e-12
    np.testing.assert_allclose(np.cross(fit.direction1, fit.direction2), fit.normal, atol=1e-12)


def test_sphere_is_recovered_to_rounding_of_its_fourth_order_error():
    """On an outward sphere of radius 2, H = 1/2 and K = 1/4 at every vertex (measured max errors
    3.6e-5 at 2.5k irregular vertices, both)."""
    fit = fit_curvature(helfrich.irregular_icosphere(4, radius=2.0, seed=1))
    assert np.abs(fit.mean - 0.5).max() < 1e-4
    assert np.abs(fit.gaussian - 0.25).max() < 1e-4
    assert np.abs(fit.k1 - 0.5).max() < 1e-2 and np.abs(fit.k2 - 0.5).max() < 1e-2  # umbilic: sqrt(H^2 - K) amplifies


def test_invariant_under_rigid_motions_and_scaling():
    m = helfrich.irregular_ellipsoid(*AXES, 3, seed=7)
    base = fit_curvature(m)
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # a rotation, not a reflection
    moved = helfrich.Mesh(2.5 * m.vertices @ q.T + [1.0, -2.0, 3.0], m.faces)
    fit = fit_curvature(moved)
    np.testing.assert_allclose(fit.mean, base.mean / 2.5, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fit.gaussian, base.gaussian / 2.5**2, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(fit.normal, base.normal @ q.T, atol=1e-10)


def test_an_inward_mesh_is_flipped_and_fitted_outwards():
    """The fit follows the mesh's orientation; an inward mesh is flipped on construction, so the
    result is the outward one."""
    m = helfrich.irregular_ellipsoid(*AXES, 3, seed=7)
    with pytest.warns(helfrich.MeshOrientationWarning):
        flipped = helfrich.Mesh(m.vertices, m.faces[:, ::-1])
    np.testing.assert_allclose(fit_curvature(flipped).mean, fit_curvature(m).mean, rtol=1e-12)


def test_small_patches_fall_back_to_lower_degrees():
    """One ring holds 5 or 6 neighbours: fewer than the 14 and 9 unknowns of degrees 4 and 3, so
    every vertex falls back to the quadric, and says so. The 42-vertex icosphere's 2 rings hold
    15 or 16, enough for degree 4; its H is within 12 % of 1 (measured 11.7 %: the mesh is
    coarse), and finite."""
    fit = fit_curvature(helfrich.icosphere(2), rings=1)
    assert (fit.degree == 2).all() and fit.resolved.all() and np.all(np.isfinite(fit.mean))
    fit = fit_curvature(helfrich.icosphere(1))
    assert (fit.degree == 4).all() and fit.resolved.all()
    assert np.all(np.isfinite(fit.mean)) and np.abs(fit.mean - 1).max() < 0.12


def test_patches_that_are_not_height_functions_fall_back_to_the_1_ring_or_warn():
    # the icosahedron: every 2-ring is the whole mesh, antipode included, but the 1-ring (five
    # neighbours 63 degrees of arc away) is a height function: a quadric over it, no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = fit_curvature(helfrich.icosphere(0))
    assert fit.resolved.all() and (fit.rings == 1).all() and (fit.degree == 2).all()
    # the spike and its five neighbours: not even their 1-rings are
    with pytest.warns(UnresolvedPatchWarning, match="6 of 162 vertices .first: 0. .* within 1 ring.* too coarse"):
        fit = fit_curvature(spike())
    np.testing.assert_array_equal(np.flatnonzero(~fit.resolved), [0, 42, 43, 44, 45, 46])
    assert np.all(np.isfinite(fit.mean))
    with pytest.raises(MeshError, match="4 vertex/vertices cannot be fitted even by a quadric.*3 neighbour"):
        fit_curvature(regular_tetrahedron())


@pytest.mark.parametrize("kwargs, match", [
    ({"degree": 5}, "degree must be one of 2, 3, 4, got 5"),
    ({"degree": True}, "degree must be one of"),
    ({"degree": 3.0}, "degree must be one of"),
    ({"rings": 0}, "rings must be an integer >= 1, got 0"),
    ({"rings": "2"}, "rings must be an integer"),
])
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        fit_curvature(helfrich.icosphere(2), **kwargs)
