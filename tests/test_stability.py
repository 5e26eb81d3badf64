"""Where discrete curvature and relaxation are known to fail, and what helfrich's defaults do.
Bounds are the measured behaviour with a margin; the plain estimators' failures are asserted
too, so a change that hides them would show."""

import numpy as np
import pytest

import helfrich
from helfrich.testing import stress_spheres

CASES = stress_spheres()
# default (regularized) energy error bound per case, measured 3.1e-4 / 1.5e-3 / 6.5e-4 / 4.6e-3
BOUND = {"needles": 1e-3, "obtuse": 3e-3, "graded": 2e-3, "normal_noise": 1e-2}


@pytest.mark.parametrize("name", list(CASES))
def test_default_estimator_stays_accurate(name):
    m = CASES[name]
    H = helfrich.mean_curvature(m)
    assert np.all(np.isfinite(H))
    assert abs(helfrich.energy(m).e - 1) <= BOUND[name]


@pytest.mark.parametrize("name", ["obtuse", "normal_noise"])
@pytest.mark.parametrize("method", ["consistent", "lumped", "cotan"])
def test_plain_estimators_fail_where_expected(name, method):
    """Measured: 14-120 % energy errors for the plain liftings and the cotangent formula."""
    assert abs(helfrich.energy(CASES[name], method=method).e - 1) > 0.1


@pytest.mark.parametrize("name", ["needles", "graded"])
@pytest.mark.parametrize("method", helfrich.METHODS)
def test_needles_and_graded_sizes_are_harmless(name, method):
    assert abs(helfrich.energy(CASES[name], method=method).e - 1) < 2e-3


def test_near_flat_edges_and_flat_regions():
    """A subdivided cube: flat faces carry exactly zero curvature and the edges pi/2, with no
    NaN from nearly flat dihedral angles (jitter of 1e-13 out of plane)."""
    import trimesh

    tm = trimesh.creation.box(extents=(2, 2, 2)).subdivide().subdivide()
    rng = np.random.default_rng(1)
    m = helfrich.Mesh(tm.vertices + 1e-13 * rng.standard_normal(tm.vertices.shape), tm.faces)
    st = helfrich.curvature_state(m)
    assert np.all(np.isfinite(st.theta)) and np.all(np.isfinite(st.kappa))
    flat = np.abs(st.theta) < 1e-6
    assert flat.sum() > 0.8 * flat.size
    assert 0.5 * np.sum(st.theta * st.lengths) == pytest.approx(3 * np.pi * 2.0, rel=1e-9)  # Steiner, exact


@pytest.mark.parametrize("c", [1e-3, 1e6])
def test_penalties_too_soft_or_too_stiff(c):
    """Soft penalties miss the target, stiff ones make the problem ill-conditioned; either way
    the run ends with an honest status, finite numbers and no inverted triangles."""
    start = helfrich.ellipsoid(1, 1, 1.6, resolution=2)
    r = helfrich.relax(start, reduced_volume=0.9, constraints="penalty", c_A=c, c_V=c, max_iter=400)
    assert r.status in ("converged", "max_iterations", "line_search_failed")
    assert np.isfinite(r.e) and np.all(np.isfinite(r.mesh.vertices))
    n = helfrich.geometry.face_normals(r.mesh.vertices, r.mesh.faces)
    c0 = r.mesh.vertices[r.mesh.faces].mean(axis=1) - r.mesh.vertices.mean(axis=0)
    assert np.mean(np.einsum("ij,ij->i", n, c0) > 0) > 0.99  # still outward, not folded
    if c == 1e-3:
        assert abs(r.reduced_volume - 0.9) > 1e-3  # a too-soft penalty does not hold the target


def test_far_from_equilibrium_cube_start():
    import trimesh

    tm = trimesh.creation.box(extents=(1, 1, 1))
    for _ in range(3):
        tm = trimesh.Trimesh(tm.vertices, tm.faces, process=False).subdivide()
    r = helfrich.relax(helfrich.Mesh(tm.vertices, tm.faces))
    assert r.status == "converged" and not r.warnings
    # v = 0.7236: between Seifert's prolate values at 0.70 (1.646) and 0.75 (1.504)
    assert 1.50 < r.e < 1.65 and abs(r.reduced_volume - 0.7236) < 1e-3
