"""Hessian-vector products of the Lagrangian: Taylor remainders of the gradient of second order,
symmetry, and agreement with second differences of the energy, for every estimator."""

import zlib

import numpy as np
import pytest

import helfrich
from helfrich.curvature import METHODS
from helfrich.hessian import LagrangianHessian, least_squares_multipliers
from helfrich.options import RelaxOptions
from helfrich.testing import nodal_direction, smooth_direction

MESHES = {
    "sphere": lambda: helfrich.irregular_icosphere(2, seed=31),
    "ellipsoid": lambda: helfrich.irregular_ellipsoid(1, 1.5, 0.8, 2, seed=32),
}
MODES = {
    "exact": dict(kappa_b=1.7, H0=0.6),
    "penalty": dict(kappa_b=1.7, H0=0.6, constraints="penalty", c_A=2.0, c_V=3.0, area_fraction=1.05,
                    volume_fraction=0.9),
    "ade": dict(kappa_b=1.3, H0=0.2, ade_modulus=0.8, reduced_area_difference0=1.1),
    "bilayer": dict(kappa_b=1.0, reduced_area_difference=1.05),
}
MULTIPLIERS = {"exact": (0.3, -0.7), "ade": (0.2, 0.5), "bilayer": (0.4, -0.3, 0.9), "penalty": None}


@pytest.fixture(scope="module", params=list(MESHES))
def mesh(request):
    return MESHES[request.param]()


def remainders(hess, D, t0, halvings=5):
    """|g_L(X + tD) - g_L(X) - t H D| for t = t0 / 2^j."""
    X, g0, HD = hess.mesh.vertices, hess.gradient, hess.matvec(D)
    steps = t0 * 0.5 ** np.arange(halvings + 1)
    return steps, np.array([np.linalg.norm(hess.lagrangian_gradient(X + t * D) - g0 - t * HD) for t in steps])


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("kind", ["smooth", "nodal"])
def test_gradient_remainder_is_second_order(mesh, method, mode, kind):
    """The remainder of the first-order expansion of the gradient falls like t^2 when H D is its
    derivative; a wrong product (a missing multiplier term, a wrong step) leaves order 1. Steps
    from 1 % of an edge down to 0.03 %: the differences' own error (3e-9 of |H D|) stays below."""
    o = RelaxOptions(method=method, **MODES[mode])
    hess = LagrangianHessian(mesh, o, MULTIPLIERS[mode])
    D = (smooth_direction if kind == "smooth" else nodal_direction)(mesh, seed=zlib.crc32(f"{mode}{kind}".encode()) % 999)
    steps, rem = remainders(hess, D, 0.01 * hess.edge)
    orders = np.log2(rem[:-1] / rem[1:])
    slope = np.polyfit(np.log(steps), np.log(rem), 1)[0]
    assert 1.9 <= slope <= 2.1, (slope, rem)
    assert np.all(orders > 1.8), orders


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("mode", ["exact", "bilayer", "penalty"])
def test_symmetric_to_rounding(mesh, method, mode):
    """D1 . H D2 = D2 . H D1 for the exact Hessian; the differences' error is about 3e-9 of
    |D||H D| (measured), so 1e-7 of the scale passes and a nonsymmetric operator does not."""
    hess = LagrangianHessian(mesh, RelaxOptions(method=method, **MODES[mode]), MULTIPLIERS[mode])
    D1, D2 = nodal_direction(mesh, seed=1), smooth_direction(mesh, seed=2)
    a, b = np.sum(D1 * hess.matvec(D2)), np.sum(D2 * hess.matvec(D1))
    scale = np.linalg.norm(D1) * np.linalg.norm(hess.matvec(D2))
    assert abs(a - b) <= 1e-7 * scale, (a, b, scale)


@pytest.mark.parametrize("method", ["lumped", "regularized"])
def test_quadratic_form_is_the_second_difference_of_the_energy(method):
    """D . H D against the second difference of W along D, an independent computation from
    energies only (no gradient): they agree to the difference's O(t^2) error."""
    m = helfrich.irregular_ellipsoid(1, 1.3, 0.9, 2, seed=5)
    o = RelaxOptions(method=method, H0=0.4)
    hess = LagrangianHessian(m, o, multipliers=(0.0, 0.0))
    D = smooth_direction(m, seed=7)
    t = 1e-3 * hess.edge
    W = lambda Y: helfrich.energy_and_gradient(m.with_vertices(Y), H0=0.4, method=method, solver="direct").terms.bending
    X = m.vertices
    second = (W(X + t * D) - 2 * W(X) + W(X - t * D)) / t**2
    q = np.sum(D * hess.matvec(D))
    assert abs(second - q) <= 1e-5 * abs(q), (second, q)


def test_least_squares_multipliers_recover_a_combination():
    """g = 1.5 dA - 2.5 dV exactly: the multipliers are (1.5, -2.5) to rounding."""
    m = helfrich.irregular_ellipsoid(1, 1.4, 0.7, 2, seed=3)
    ev = helfrich.energy_and_gradient(m)
    g = 1.5 * ev.area_gradient - 2.5 * ev.volume_gradient
    lam = least_squares_multipliers(g, [ev.area_gradient, ev.volume_gradient], helfrich.geometry.vertex_areas(
        m.vertices, m.faces))
    np.testing.assert_allclose(lam, (1.5, -2.5), rtol=1e-10)


def test_wrong_number_of_multipliers_is_refused():
    m = helfrich.icosphere(2)
    with pytest.raises(ValueError, match="multipliers must have 3 values"):
        LagrangianHessian(m, RelaxOptions(reduced_area_difference=1.0), multipliers=(0.0, 0.0))
