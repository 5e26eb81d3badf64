"""Stability of equilibria: the constrained second variation against the analytic spectrum of the
sphere (with and without tension), a relaxed prolate, failure reporting and bad requests."""

import math

import numpy as np
import pytest

import helfrich
from helfrich.spectrum import RESIDUAL_TOL, stability

from conftest import fitted_rate


def sphere_eigenvalue(l, R=1.0, kappa_b=1.0, tension=0.0):
    """kappa_b (l-1) l (l+1) (l+2) / R^4 + tension (l-1)(l+2) / R^2 (docs/stability.md)."""
    return kappa_b * (l - 1) * l * (l + 1) * (l + 2) / R**4 + tension * (l - 1) * (l + 2) / R**2


@pytest.fixture(scope="module")
def sphere_spectra():
    """The 12 lowest eigenvalues of icospheres of 162, 642 and 2562 vertices (zero tension: on a
    sphere the area and volume constraints are dependent, so the multipliers are the user's
    choice; (0, 0) is Helfrich's spectrum at zero tension)."""
    out = {}
    for sub in (2, 3, 4):
        m = helfrich.icosphere(sub)
        out[m.n_vertices] = (m, stability(m, k=12, multipliers=(0.0, 0.0)))
    return out


def test_sphere_spectrum_l2_and_l3(sphere_spectra):
    """At 2562 vertices the five l = 2 eigenvalues are 24 and the seven l = 3 ones 120 within 3 %
    (measured 0.01 % and 0.5 %), and no eigenvalue of l = 0 (volume), l = 1 (translations) or
    a rotation appears below them."""
    m, r = sphere_spectra[2562]
    assert r.checked and r.n_negative == 0, r.reason
    np.testing.assert_allclose(r.eigenvalues[:5], sphere_eigenvalue(2), rtol=0.03)
    np.testing.assert_allclose(r.eigenvalues[5:12], sphere_eigenvalue(3), rtol=0.03)
    assert r.residuals.max() <= RESIDUAL_TOL
    # the icosahedral mesh splits l = 3 into 3 + 4 and keeps l = 2 five-fold
    assert np.ptp(r.eigenvalues[:5]) <= 1e-4 * 24


def test_sphere_spectrum_converges_at_second_order(sphere_spectra):
    """The mean error of the l = 3 cluster falls like h^2 (measured: 7.4e-2, 1.9e-2, 4.6e-3);
    l = 2 is already within 0.1 % at 162 vertices and only has to fall."""
    n = sorted(sphere_spectra)
    h = np.array([math.sqrt(4 * math.pi / sphere_spectra[k][0].n_faces) for k in n])
    err3 = np.array([abs(sphere_spectra[k][1].eigenvalues[5:12].mean() / sphere_eigenvalue(3) - 1) for k in n])
    err2 = np.array([abs(sphere_spectra[k][1].eigenvalues[:5].mean() / sphere_eigenvalue(2) - 1) for k in n])
    assert fitted_rate(h, err3) >= 1.8, err3
    assert np.all(np.diff(err2) < 0), err2


def test_sphere_with_tension_has_the_predicted_negative_modes():
    """A sphere of radius 1.3 (kappa_b = 0.8) under a negative tension Sigma = -lambda_A = -4.5,
    with the Laplace pressure lambda_V = -2 lambda_A / R that keeps it an equilibrium:
    lambda_2 = 0.8 * 24 / R^4 - 4.5 * 4 / R^2 = -3.93 (five-fold) and lambda_3 = +7.0. Checks the
    multiplier terms, their sign convention and the count of negative modes."""
    R, lam_A = 1.3, 4.5
    m = helfrich.icosphere(3, radius=R)
    r = stability(m, k=12, kappa_b=0.8, multipliers=(lam_A, -2 * lam_A / R))
    assert r.checked, r.reason
    assert r.n_negative == 5
    np.testing.assert_allclose(r.eigenvalues[:5], sphere_eigenvalue(2, R, 0.8, -lam_A), rtol=0.05)
    np.testing.assert_allclose(r.eigenvalues[5:], sphere_eigenvalue(3, R, 0.8, -lam_A), rtol=0.1)


@pytest.fixture(scope="module")
def prolate():
    return helfrich.relax(helfrich.ellipsoid(1, 1, 1.6, resolution=3), reduced_volume=0.8, max_iter=2000)


def test_relaxed_prolate_is_stable(prolate):
    """Seifert's prolate at v = 0.8 is the ground state: no negative eigenvalue, and the lowest
    is of the order of the sphere's l = 2 (measured 19.2 kappa_b / R0^4). The relaxation's
    multipliers and least squares give the same spectrum (it is an equilibrium)."""
    assert prolate.converged
    r = stability(prolate.mesh, prolate.options, k=8, multipliers=prolate.multipliers)
    assert r.checked and r.n_negative == 0, r.reason
    assert 5 < r.eigenvalues[0] / r.unit < 24
    r2 = stability(prolate.mesh, prolate.options, k=8)
    np.testing.assert_allclose(r2.eigenvalues, r.eigenvalues, rtol=1e-3)


def test_an_axisymmetric_prolate_keeps_both_modes_of_each_pair_whatever_its_orientation(prolate):
    """On a shape of revolution every mode with angular number m != 0 comes as a pair (cos m phi,
    sin m phi), split only by the mesh: measured at 642 vertices 19.243 / 19.456 and 27.998 /
    28.127 kappa_b / R0^4 (1.1 % and 0.5 %). The rotation about the axis is a symmetry, not a
    motion to exclude: its normal field on the mesh is discretization error, which, normalized
    and excluded, had pushed 28.127 out of the lowest eight (the eighth was then 89.7). The
    spectrum of a rotated copy must be the same."""
    r = stability(prolate.mesh, prolate.options, k=8, multipliers=prolate.multipliers)
    lam = r.eigenvalues / r.unit
    assert r.checked
    assert lam[1] / lam[0] - 1 < 0.02 and lam[4] / lam[3] - 1 < 0.02  # two pairs ...
    assert abs(lam[2] / lam[1] - 1) > 0.1  # ... around a single mode
    c, s_ = math.cos(0.7), math.sin(0.7)
    tilt = np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]]) @ np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    turned = helfrich.Mesh(prolate.mesh.vertices @ tilt.T, prolate.mesh.faces)
    r2 = stability(turned, prolate.options, k=8, multipliers=prolate.multipliers)
    np.testing.assert_allclose(r2.eigenvalues, r.eigenvalues, rtol=1e-5)


def test_modes_are_normal_and_normalized(prolate):
    r = stability(prolate.mesh, prolate.options, k=3, multipliers=prolate.multipliers)
    a = helfrich.geometry.vertex_areas(prolate.mesh.vertices, prolate.mesh.faces)
    assert r.modes.shape == (3, prolate.mesh.n_vertices, 3)
    np.testing.assert_allclose(np.einsum("kn,n->k", r.normal_modes**2, a), 1.0, rtol=1e-10)
    normals = helfrich.geometry.vertex_normals(prolate.mesh.vertices, prolate.mesh.faces)
    tangential = r.modes - np.einsum("knd,nd->kn", r.modes, normals)[:, :, None] * normals
    assert np.abs(tangential).max() < 1e-12
    # tangent to the constraints: the area and volume do not change to first order
    ev = helfrich.energy_and_gradient(prolate.mesh)
    for mode in r.modes:
        assert abs(np.sum(ev.area_gradient * mode)) < 1e-8 * np.linalg.norm(ev.area_gradient) * np.linalg.norm(mode)
        assert abs(np.sum(ev.volume_gradient * mode)) < 1e-8 * np.linalg.norm(ev.volume_gradient) * np.linalg.norm(mode)


def _jittered_sphere(subdivisions, amplitude=0.2, seed=0):
    """An icosphere whose vertices slid along the sphere by ``amplitude`` edges (random): irregular
    vertex areas, as on a relaxed mesh, on a surface with a known spectrum."""
    m = helfrich.icosphere(subdivisions)
    V = m.vertices
    h = math.sqrt(m.area / m.n_faces)
    J = np.random.default_rng(seed).standard_normal(V.shape) * amplitude * h
    J -= np.sum(J * V, axis=1, keepdims=True) * V  # tangential (V is its own unit normal)
    W = V + J
    return helfrich.Mesh(W / np.linalg.norm(W, axis=1, keepdims=True), m.faces)


def _reduced_problem(mesh):
    from helfrich.hessian import LagrangianHessian
    from helfrich.spectrum import _ReducedProblem
    return _ReducedProblem(mesh, LagrangianHessian(mesh, helfrich.RelaxOptions(), (0.0, 0.0)), 1.0)


def test_preconditioner_inverts_the_biharmonic_model_on_the_complement_of_the_excluded_fields():
    # T_P must be the exact inverse of P T^-1 P on the complement of the excluded fields Y (the
    # constraint gradients and rigid motions), with its range orthogonal to Y, and so must the
    # preconditioner with its coarse space. P T P is not: Y carries the mesh's roughness, which
    # T^-1 couples to the complement.
    from helfrich.assembly import mass_matrix, stiffness_matrix
    m = _jittered_sphere(3)
    prob = _reduced_problem(m)
    B = stiffness_matrix(m.vertices, m.topology) + mass_matrix(m.vertices, m.topology) / prob.R0**2

    def model(W):  # P T^-1 P W, T^-1 = kappa_b S^-1 B A^-1 B S^-1
        W = prob.project(W)
        return prob.project((B @ ((B @ (W / prob.s[:, None])) / prob.a[:, None])) / prob.s[:, None])

    X = prob.project(np.random.default_rng(2).standard_normal((m.n_vertices, 3)))
    Z = prob._deflated(model(X))
    assert np.linalg.norm(Z - X) <= 1e-9 * np.linalg.norm(X)  # a direct solve's rounding
    for TX in (prob._deflated(X), prob.preconditioner(X)):  # with the coarse space too
        assert np.abs(prob.Y.T @ TX).max() <= 1e-9 * np.abs(TX).max()


@pytest.mark.parametrize("subdivisions", [3, 4])
def test_preconditioned_operator_is_bounded_on_an_irregular_mesh(subdivisions):
    # The lumped estimator's second variation at high frequency is kappa_b K A^-1 K to 3e-4
    # (measured on white noise on icospheres of 2562-40962 vertices), which T_P inverts: the
    # largest eigenvalue of T_P A must stay near 1 whatever the mesh. The coarse space adds the
    # operator's own inverse on its span, where the sum is then at most about 2. With the
    # projected P T P it was 9.5 at 642 and 37 at 2562 vertices on these meshes, and 48 000 on a
    # relaxed 40962-vertex prolate, where LOBPCG's residuals then stalled above the verdict's 1e-2.
    m = _jittered_sphere(subdivisions)
    prob = _reduced_problem(m)

    def largest(preconditioner):
        x = prob.project(np.random.default_rng(1).standard_normal((m.n_vertices, 1)))
        for _ in range(40):  # power iteration
            y = prob.project(preconditioner(prob.operator(x)))
            mu = np.linalg.norm(y)
            x = y / mu
        return mu

    assert 0.9 <= largest(prob._deflated) <= 1.2
    assert 0.9 <= largest(prob.preconditioner) <= 2.1


def test_check_converges_on_a_torus_saddle_whose_negative_modes_the_model_couples_to_the_constraints():
    # Newton's first stationary point from a torus of revolution at v = 0.75 is a saddle with two
    # negative eigenvalues (-30 kappa_b / R0^4 at 3696 vertices). With the axial rotation's
    # normal field excluded (discretization error, normalized) its negative modes lay in the span
    # of P T Y, where the deflated model alone maps them to -0.105 beside the positive cluster
    # from 0.43: LOBPCG then ran 200 iterations without converging (residual 3e-1). With the
    # coarse space, or without that field, it takes 14, as P T P does.
    r = helfrich.relax(helfrich.torus(1.6, 1.0, 48), reduced_volume=0.75, optimizer="newton", stability=False)
    assert r.status == "converged" and r.mesh.n_vertices == 3696
    st = stability(r.mesh, r.options, k=6, multipliers=r.multipliers)
    assert st.checked and st.iterations <= 30
    assert st.n_negative == 2 and np.all(st.residuals <= 1e-3)
    assert st.eigenvalues[0] / st.unit == pytest.approx(st.eigenvalues[1] / st.unit, rel=1e-3)  # a pair


def test_unconverged_eigensolver_says_so():
    r = stability(helfrich.icosphere(3), k=6, multipliers=(0.0, 0.0), maxiter=1)
    assert not r.checked
    assert "did not converge" in r.reason
    d = r.to_dict()
    assert d["checked"] is False and len(d["lowest"]) == 6


def test_bad_requests_are_refused():
    m = helfrich.icosphere(1)
    with pytest.raises(ValueError, match="k = 30 eigenvalues need a mesh of more than"):
        stability(m, k=30)
    with pytest.raises(ValueError, match="k must be"):
        stability(m, k=0)
    with pytest.raises(ValueError, match="unknown relax option"):
        stability(m, kapa_b=1.0)


def test_bilayer_coupling_spectrum_interlaces_the_spontaneous_curvature_one():
    """An SC equilibrium at H0 is a BC equilibrium at its own Delta a, with the same Lagrangian
    (lambda_M = 4 kappa_b H0, lambda_A' = lambda_A - 2 kappa_b H0^2; exact for the lumped
    estimator), and BC restricts the same second variation to the subspace dM . u = 0: by Cauchy
    interlacing, lambda_i(SC) <= lambda_i(BC) <= lambda_(i+1)(SC). An independent check of the third
    constraint's projection and multiplier in the Hessian."""
    kappa_b, H0 = 1.0, 0.5
    sc = helfrich.relax(helfrich.ellipsoid(1, 1, 1.6, resolution=3), reduced_volume=0.85, H0=H0, gtol=1e-6,
                        stability=False)
    lam_A, lam_V = sc.multipliers
    a = stability(sc.mesh, sc.options, k=7, multipliers=sc.multipliers)
    b = stability(sc.mesh, k=6, reduced_area_difference=sc.terms.reduced_area_difference,
                  multipliers=(lam_A - 2 * kappa_b * H0**2, lam_V, 4 * kappa_b * H0))
    assert a.checked and b.checked
    tol = 1e-4 * a.unit
    assert np.all(b.eigenvalues >= a.eigenvalues[:6] - tol), (a.eigenvalues, b.eigenvalues)
    assert np.all(b.eigenvalues <= a.eigenvalues[1:7] + tol), (a.eigenvalues, b.eigenvalues)


def test_ade_enters_the_spectrum():
    """The ADE term's Hessian is part of the products. At Delta a = Delta a0 it is the rank-one
    16 pi^2 kbar (d Delta a)(d Delta a)^T: no eigenvalue falls, none passes the next one (interlacing),
    and the modes that change Delta a rise. (Near a sphere dM is nearly parallel to dV, so within
    the constraints' tangent space Delta a hardly changes: measured, kbar = 2 moves the 12 lowest by
    7e-4 at most, hence the large kbar.)"""
    m = helfrich.relax(helfrich.ellipsoid(1, 1, 1.6, resolution=3), reduced_volume=0.85, stability=False).mesh
    da = m.reduced_area_difference
    soft = stability(m, k=13, ade_modulus=1e-6, reduced_area_difference0=da)
    stiff = stability(m, k=12, ade_modulus=500.0, reduced_area_difference0=da)
    assert soft.checked and stiff.checked
    tol = 1e-4 * soft.unit
    assert np.all(stiff.eigenvalues >= soft.eigenvalues[:12] - tol)
    assert np.all(stiff.eigenvalues <= soft.eigenvalues[1:13] + tol)
    assert np.max(stiff.eigenvalues - soft.eigenvalues[:12]) > 0.1 * soft.unit, (soft.eigenvalues, stiff.eigenvalues)


def test_a_failing_solve_is_an_unchecked_result_not_an_exception(monkeypatch):
    import helfrich.spectrum as spectrum
    from helfrich.errors import SolverError

    def broken(*args, **kwargs):
        raise SolverError("factor is exactly singular")

    monkeypatch.setattr(spectrum, "SPDSolver", broken)
    r = stability(helfrich.icosphere(3), k=4, multipliers=(0.0, 0.0))
    assert not r.checked and "factor is exactly singular" in r.reason
    assert r.eigenvalues.shape == (4,) and np.all(np.isnan(r.eigenvalues))
    assert r.to_dict()["checked"] is False
