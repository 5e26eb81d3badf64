"""Accuracy of the lifted mean curvature and its energy against exact values
(docs/references.md). Tolerances are the floors the core issue sets unless said."""

import math

import numpy as np
import pytest
from conftest import fitted_rate

import helfrich
from helfrich.curvature import METHODS, curvature_state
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
    one state solve (the mesh is immutable, the state is cached on it); other methods, other
    smoothing and new meshes solve their own. The H handed out is the caller's copy."""
    from helfrich.estimators import Lumped, Regularized

    calls = []
    for cls in (Regularized, Lumped):
        real = cls.state
        monkeypatch.setattr(cls, "state", lambda self, mesh, solver="auto", _real=real: calls.append(self.name)
                            or _real(self, mesh, solver))
    m = helfrich.ellipsoid(1, 1.2, 0.8, resolution=3)
    H = helfrich.mean_curvature(m)
    W = helfrich.bending_energy(m)
    t = helfrich.energy(m, H0=0.3)
    helfrich.energy_and_gradient(m, H0=0.3)
    assert calls == ["regularized"]
    H[:] = 0.0  # the caller's copy: the cache is untouched
    assert np.array_equal(helfrich.mean_curvature(m), helfrich.curvature_state(m, cache=False).kappa)
    assert W == helfrich.bending_energy(m) and t.e == helfrich.energy(m, H0=0.3).e
    helfrich.bending_energy(m, method="lumped")
    helfrich.bending_energy(m, smoothing=0.2)
    helfrich.bending_energy(m.with_vertices(m.vertices * 1.01))
    assert calls == ["regularized", "regularized", "lumped", "regularized", "regularized"]
    m.clear_cache()
    helfrich.bending_energy(m)
    assert calls[-1] == "regularized" and len(calls) == 6
