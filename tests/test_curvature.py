"""Accuracy of the lifted mean curvature and its energy against exact values
(docs/references.md). Tolerances are the floors the core issue sets unless said."""

import math

import numpy as np
import pytest
from conftest import fitted_rate

import helfrich
from helfrich.curvature import ANALYSIS_RTOL, METHODS, STATE_RTOL, curvature_state
from helfrich.geometry import vertex_areas

INT_H2 = {"sphere": 4 * math.pi, "ellipsoid": 14.5942487477, "torus": 31.4048888984}


def rel_energy_error(mesh, exact_int_h2, **kw):
    return helfrich.bending_energy(mesh, **kw) / (2 * exact_int_h2) - 1


def mesh_h(m):
    return math.sqrt(m.area / m.n_faces)


def torus_n_for(n_vertices, R=3.0, r=1.0):
    """Tube segments giving a structured torus with about ``n_vertices`` vertices."""
    return int(math.ceil(math.sqrt(n_vertices * r / R)))


def l2_error(mesh, H, H_exact):
    A = vertex_areas(mesh.vertices, mesh.faces)
    return math.sqrt(np.sum(A * (H - H_exact) ** 2) / np.sum(A * H_exact**2))


def ellipsoid_H(X, axes):
    """Exact H of x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 (outward normal, H > 0), from the implicit form."""
    d = 2.0 / np.asarray(axes, dtype=float) ** 2
    g = X * d
    gn = np.linalg.norm(g, axis=1)
    return (gn**2 * d.sum() - np.einsum("ij,j,ij->i", g, d, g)) / (2 * gn**3)


def torus_H(X, R, r):
    rho = np.hypot(X[:, 0], X[:, 1])
    cos_phi = (rho - R) / r
    return (R + 2 * r * cos_phi) / (2 * r * (R + r * cos_phi))


# --- structured meshes -------------------------------------------------------------------------


def test_icosphere_10k_energy():
    m = helfrich.icosphere(5)
    assert m.n_vertices >= 10_000
    assert abs(helfrich.energy(m).e - 1) <= 2e-4


def test_icosphere_energy_and_H_convergence_rates():
    h, eE, eH = [], [], []
    for s in range(3, 7):  # 642 .. 40 962 vertices
        m = helfrich.icosphere(s, radius=0.7)
        h.append(mesh_h(m))
        eE.append(helfrich.energy(m).e - 1)
        eH.append(l2_error(m, helfrich.mean_curvature(m), 1 / 0.7))
    rate_E, rate_H = fitted_rate(h, eE), fitted_rate(h, eH)
    assert rate_E >= 1.8, f"energy rate {rate_E:.2f}, errors {eE}"
    assert rate_H >= 0.9, f"L2(H) rate {rate_H:.2f}, errors {eH}"


def test_structured_ellipsoid_10k():
    m = helfrich.ellipsoid(1, 1.5, 0.8, resolution=5)
    assert m.n_vertices >= 10_000
    assert abs(rel_energy_error(m, INT_H2["ellipsoid"])) <= 5e-4


def test_structured_torus_10k():
    m = helfrich.torus(3, 1, torus_n_for(10_000))
    assert m.n_vertices >= 10_000
    assert abs(rel_energy_error(m, INT_H2["torus"])) <= 5e-4


@pytest.mark.parametrize("method", METHODS)
def test_pointwise_H_on_structured_surfaces(method):
    """Every estimator gets the sign and size of H right on smooth structured meshes;
    the torus with R = 1.5, r = 1 has H < 0 on its inner equator."""
    m = helfrich.torus(1.5, 1.0, 40)
    H = helfrich.mean_curvature(m, method)
    He = torus_H(m.vertices, 1.5, 1.0)
    assert He.min() < -0.4
    assert l2_error(m, H, He) < 0.02
    assert np.all(np.sign(H[np.abs(He) > 0.1]) == np.sign(He[np.abs(He) > 0.1]))
    e = helfrich.ellipsoid(1, 1.5, 0.8, resolution=5)
    assert l2_error(e, helfrich.mean_curvature(e, method), ellipsoid_H(e.vertices, [1, 1.5, 0.8])) < 0.02


def test_ellipsoid_H_converges_in_L2():
    """The smoothing shifts nodal H by O(alpha) = O(h) where H varies, so the rate tends
    to 1 from below (0.85 then 0.91 between the finest pairs, measured)."""
    h, err = [], []
    for s in range(3, 7):
        m = helfrich.ellipsoid(1, 1.5, 0.8, resolution=s)
        h.append(mesh_h(m))
        err.append(l2_error(m, helfrich.mean_curvature(m), ellipsoid_H(m.vertices, [1, 1.5, 0.8])))
    assert fitted_rate(h, err) >= 0.8, err
    assert fitted_rate(h[-2:], err[-2:]) >= 0.88, err


# --- irregular meshes: the hard part -----------------------------------------------------------

IRREGULAR = {
    "sphere": (lambda nv, seed: helfrich.irregular_icosphere(helfrich.generators.icosphere_subdivisions_for(nv), seed=seed)),
    "ellipsoid": (lambda nv, seed: helfrich.irregular_ellipsoid(1, 1.5, 0.8, helfrich.generators.icosphere_subdivisions_for(nv), seed=seed)),
    "torus": (lambda nv, seed: helfrich.irregular_torus(3, 1, torus_n_for(nv), seed=seed)),
}


@pytest.mark.parametrize("family", list(IRREGULAR))
def test_irregular_energy_10k_and_keeps_converging(family):
    h, err = [], []
    for nv in (2_500, 10_000, 40_000):
        m = IRREGULAR[family](nv, 11)
        assert m.n_vertices >= nv
        h.append(mesh_h(m))
        err.append(abs(rel_energy_error(m, INT_H2[family])))
    assert err[1] <= 1e-3, f"{family}: relative energy error {err[1]:.2e} at {nv} vertices"
    assert err[2] < err[1] < err[0], err
    assert fitted_rate(h, err) > 1.0, err


@pytest.mark.parametrize("family", list(IRREGULAR))
def test_plain_lifting_fails_on_irregular_meshes(family):
    """The reason the default is regularized: the method paper's consistent-mass lifting does not
    converge on irregular meshes (its error stays above 1 % and does not decrease)."""
    errs = [abs(rel_energy_error(IRREGULAR[family](nv, 11), INT_H2[family], method="consistent")) for nv in (2_500, 10_000)]
    assert min(errs) > 1e-2 and errs[1] > 0.5 * errs[0]


@pytest.mark.slow
@pytest.mark.parametrize("family", list(IRREGULAR))
def test_irregular_energy_160k(family):
    m = IRREGULAR[family](160_000, 5)
    assert abs(rel_energy_error(m, INT_H2[family])) <= 2e-4


# --- parameters and identities -----------------------------------------------------------------


@pytest.mark.parametrize("R, H0", [(0.5, 0.0), (2.0, 0.3), (3.0, -0.4), (1.0, 1.2)])
def test_sphere_of_any_radius(R, H0):
    m = helfrich.icosphere(5, radius=R)
    t = helfrich.energy(m, kappa_b=2.5, H0=H0)
    expected = (1 - H0 * R) ** 2
    # errors of int k^2, int k and |S| are each <= 2e-4 relative at this resolution
    assert abs(t.e - expected) <= 2e-4 * (1 + abs(H0 * R)) ** 2
    assert t.bending == pytest.approx(8 * math.pi * 2.5 * t.e, rel=1e-14)


@pytest.mark.parametrize("method", METHODS)
def test_scale_invariance_at_H0_zero(method):
    m = helfrich.irregular_ellipsoid(resolution=3, seed=2)
    W = helfrich.bending_energy(m, method=method)
    W2 = helfrich.bending_energy(m.with_vertices(3.7 * m.vertices), method=method)
    assert W2 == pytest.approx(W, rel=1e-9)


@pytest.mark.parametrize("method", ["regularized", "consistent"])
def test_total_mean_curvature_is_steiner(method):
    """1^T M kappa = sum b = 1/2 sum theta |E| exactly (K 1 = 0 for the regularized lifting)."""
    m = helfrich.irregular_torus(3, 1, 16, seed=4)
    st = curvature_state(m, method)
    assert np.ones(m.n_vertices) @ (st.M @ st.kappa) == pytest.approx(0.5 * np.sum(st.theta * st.lengths), rel=1e-9)


def test_lumped_is_the_vertex_dihedral_formula():
    m = helfrich.irregular_icosphere(2, seed=9)
    st = curvature_state(m, "lumped")
    i = 17
    at_i = (m.topology.edges == i).any(axis=1)
    assert st.kappa[i] == pytest.approx(np.sum(st.theta[at_i] * st.lengths[at_i]) / (4 * st.vertex_areas[i]), rel=1e-13)


def test_method_and_smoothing_errors():
    m = helfrich.icosphere(1)
    with pytest.raises(ValueError, match="unknown curvature method 'voronoi'; choose one of regularized"):
        helfrich.mean_curvature(m, "voronoi")
    with pytest.raises(ValueError, match="smoothing must be > 0"):
        helfrich.mean_curvature(m, smoothing=0.0)


def test_library_exact_mean_curvature_matches_the_tests_formulas():
    """helfrich.reference_data.exact_mean_curvature (used by the benchmarks) against this file's
    own formulas, and the sphere, on the reference meshes' vertices."""
    from helfrich.reference_data import exact_mean_curvature

    e = helfrich.generators.reference_surface("ellipsoid", 2562, irregular=True)
    assert np.allclose(exact_mean_curvature("ellipsoid", e.vertices), ellipsoid_H(e.vertices, [1, 1.5, 0.8]), rtol=1e-12)
    t = helfrich.generators.reference_surface("torus", 2562)
    assert np.allclose(exact_mean_curvature("torus", t.vertices), torus_H(t.vertices, 3, 1), rtol=1e-12)
    assert np.all(exact_mean_curvature("sphere", helfrich.icosphere(2).vertices) == 1.0)
    with pytest.raises(ValueError, match="family"):
        exact_mean_curvature("cube", e.vertices)


def test_state_is_solved_once_per_mesh_and_method(monkeypatch):
    """mean_curvature, bending_energy, energy and energy_and_gradient on one mesh and method share
    one state solve (the mesh is immutable, the state is cached on it); the gradient only refines
    mean_curvature's analysis-tolerance state, warm-started; other methods, other smoothing and
    new meshes solve their own. The H handed out is the caller's copy."""
    from helfrich.estimators import Lumped, Regularized

    calls = []
    for cls in (Regularized, Lumped):
        real = cls.state

        def spy(self, mesh, solver="auto", rtol=STATE_RTOL, start=None, _real=real):
            calls.append(self.name if start is None else "refine")
            return _real(self, mesh, solver, rtol=rtol, start=start)

        monkeypatch.setattr(cls, "state", spy)
    m = helfrich.ellipsoid(1, 1.2, 0.8, resolution=3)
    H = helfrich.mean_curvature(m)
    W = helfrich.bending_energy(m)
    t = helfrich.energy(m, H0=0.3)
    assert calls == ["regularized"] and helfrich.curvature_state(m).rtol == ANALYSIS_RTOL
    helfrich.energy_and_gradient(m, H0=0.3)
    helfrich.energy_and_gradient(m, H0=0.1)
    assert calls == ["regularized", "refine"] and helfrich.curvature_state(m).rtol == STATE_RTOL
    H[:] = 0.0  # the caller's copy: the cache is untouched
    assert np.array_equal(helfrich.mean_curvature(m), helfrich.curvature_state(m).kappa)
    # W from the state at relative residual 1e-8, then at 1e-10: first order in the residual
    # (3.5e-9 relative measured here), bounded by 10 x ANALYSIS_RTOL
    assert abs(W - helfrich.bending_energy(m)) < 10 * ANALYSIS_RTOL * W
    assert abs(t.e - helfrich.energy(m, H0=0.3).e) < 10 * ANALYSIS_RTOL * t.e
    helfrich.bending_energy(m, method="lumped")
    helfrich.bending_energy(m, smoothing=0.2)
    helfrich.bending_energy(m.with_vertices(m.vertices * 1.01))
    assert calls == ["regularized", "refine", "lumped", "regularized", "regularized"]
    m.clear_cache()
    helfrich.bending_energy(m)
    assert calls[-1] == "regularized" and len(calls) == 6


def test_mean_curvature_analysis_tolerance_is_invisible_against_the_discretization_error():
    """mean_curvature solves to ANALYSIS_RTOL (1e-8): on an irregular sphere its H differs from
    the STATE_RTOL solution by less than 1e-4 of H's own error against the exact 1/R (measured
    1.5e-6 of it at 1.3M faces). A cached loose state is refined on request, as a new object:
    the loose one stays as it was."""
    m = helfrich.irregular_icosphere(4, seed=2)
    H = helfrich.mean_curvature(m)
    loose = curvature_state(m)
    assert loose.rtol == ANALYSIS_RTOL and loose.solver.rtol == ANALYSIS_RTOL
    H_tight = curvature_state(m, cache=False, rtol=STATE_RTOL).kappa
    assert np.abs(H - H_tight).max() < 1e-4 * np.abs(H_tight - 1.0).max()
    kappa_before = loose.kappa.copy()
    tight = curvature_state(m, rtol=STATE_RTOL)
    assert tight is not loose and tight.rtol == STATE_RTOL and curvature_state(m) is tight
    assert tight.M is loose.M and np.array_equal(loose.kappa, kappa_before)
    np.testing.assert_allclose(tight.kappa, H_tight, rtol=0, atol=1e-8)
    # a tighter cached state serves a looser request as it is
    assert curvature_state(m, rtol=1e-6) is tight
    np.testing.assert_array_equal(helfrich.mean_curvature(m), tight.kappa)
    np.testing.assert_array_equal(helfrich.mean_curvature(m, rtol=STATE_RTOL), tight.kappa)


@pytest.mark.parametrize("method", ["regularized", "consistent"])
def test_gradient_refines_a_loose_state_it_is_given(method):
    """energy_and_gradient with a state solved to ANALYSIS_RTOL refines it first: the gradient
    equals the one from a fresh STATE_RTOL state to 1e-8 relative (measured 1.1e-9 and 5.9e-10;
    the loose state's own gradient is 3.7e-7 and 5.1e-8 off)."""
    m = helfrich.irregular_icosphere(3, seed=5).with_vertices(helfrich.irregular_icosphere(3, seed=5).vertices
                                                               * [1.0, 1.1, 0.9])
    loose = curvature_state(m, method, cache=False, rtol=ANALYSIS_RTOL)
    G_loose = helfrich.energy_and_gradient(m, H0=0.4, method=method, state=loose).gradient
    G_fresh = helfrich.energy_and_gradient(m.with_vertices(m.vertices), H0=0.4, method=method).gradient
    scale = np.abs(G_fresh).max()
    assert np.abs(G_loose - G_fresh).max() < 1e-8 * scale


@pytest.mark.parametrize("rtol", [0.0, -1e-8, 1.0, 2.0, float("nan"), "tight"])
def test_curvature_state_rejects_a_bad_rtol(rtol):
    with pytest.raises(ValueError, match="rtol"):
        curvature_state(helfrich.icosphere(1), rtol=rtol)
    with pytest.raises(ValueError, match="rtol"):
        helfrich.mean_curvature(helfrich.icosphere(1), rtol=rtol)
