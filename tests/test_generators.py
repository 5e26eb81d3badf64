import numpy as np
import pytest

import helfrich
from helfrich.geometry import face_normals
from helfrich.generators import _mean_incident_edge


def torus_residual(X, R, r):
    return (np.hypot(X[:, 0], X[:, 1]) - R) ** 2 + X[:, 2] ** 2 - r**2


def ellipsoid_normal(X, axes):
    g = X / np.asarray(axes) ** 2
    return g / np.linalg.norm(g, axis=1)[:, None]


def torus_normal(X, R):
    rho = np.hypot(X[:, 0], X[:, 1])
    g = X - np.stack([R * X[:, 0] / rho, R * X[:, 1] / rho, 0 * rho], axis=1)
    return g / np.linalg.norm(g, axis=1)[:, None]


@pytest.mark.parametrize("s", [0, 1, 3])
def test_icosphere_counts_and_radius(s):
    m = helfrich.icosphere(s, radius=2.5)
    assert m.n_vertices == 10 * 4**s + 2 and m.n_faces == 20 * 4**s
    np.testing.assert_allclose(np.linalg.norm(m.vertices, axis=1), 2.5, rtol=1e-14)
    assert m.volume > 0 and m.topology.euler_characteristic == 2


def test_ellipsoid_on_surface():
    m = helfrich.ellipsoid(1, 1.5, 0.8, resolution=3)
    np.testing.assert_allclose(((m.vertices / [1, 1.5, 0.8]) ** 2).sum(1), 1, rtol=1e-14)


def test_torus_on_surface_and_genus():
    m = helfrich.torus(3, 1, 16)
    assert m.n_vertices == 48 * 16
    np.testing.assert_allclose(torus_residual(m.vertices, 3, 1), 0, atol=1e-13)
    assert m.topology.euler_characteristic == 0 and m.volume > 0


def jitter_ratio(mesh, structured):
    d = np.linalg.norm(mesh.vertices - structured.vertices, axis=1)
    return d / _mean_incident_edge(structured.vertices, structured.faces)


@pytest.mark.parametrize(
    "make, ref, normal_of, residual",
    [
        (lambda: helfrich.irregular_icosphere(4, 2.0, seed=7), lambda: helfrich.icosphere(4, 2.0),
         lambda X: X / np.linalg.norm(X, axis=1)[:, None], lambda X: np.linalg.norm(X, axis=1) - 2.0),
        (lambda: helfrich.irregular_ellipsoid(1, 1.5, 0.8, 4, seed=7), lambda: helfrich.ellipsoid(1, 1.5, 0.8, 4),
         lambda X: ellipsoid_normal(X, [1, 1.5, 0.8]), lambda X: ((X / [1, 1.5, 0.8]) ** 2).sum(1) - 1),
        (lambda: helfrich.irregular_torus(3, 1, 24, seed=7), lambda: helfrich.torus(3, 1, 24),
         lambda X: torus_normal(X, 3.0), lambda X: torus_residual(X, 3, 1)),
    ],
    ids=["sphere", "ellipsoid", "torus"],
)
def test_irregular_variants(make, ref, normal_of, residual):
    m, s = make(), ref()
    np.testing.assert_array_equal(m.faces, s.faces)
    np.testing.assert_allclose(residual(m.vertices), 0, atol=1e-12)  # still on the exact surface
    ratio = jitter_ratio(m, s)
    assert np.median(ratio) >= 0.25  # "tangential jitter of at least a quarter of the edge length"
    assert np.mean(ratio > 0.2) > 0.9
    c = m.vertices[m.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", face_normals(m.vertices, m.faces), normal_of(c)) > 0).all()  # no folds
    np.testing.assert_array_equal(make().vertices, m.vertices)  # seeded


def test_seeds_differ():
    a = helfrich.irregular_icosphere(2, seed=1).vertices
    b = helfrich.irregular_icosphere(2, seed=2).vertices
    assert np.abs(a - b).max() > 1e-3


def test_generator_argument_errors():
    with pytest.raises(ValueError, match="0 < r < R"):
        helfrich.torus(1.0, 2.0)
    with pytest.raises(ValueError, match="non-negative integer"):
        helfrich.icosphere(-1)
    with pytest.raises(ValueError, match="at least 3 segments"):
        helfrich.torus(3, 1, (2, 8))


def test_branch_start():
    assert helfrich.generators.branch_start("sphere", 0.9, 1).n_vertices == 42
    p = helfrich.generators.branch_start("prolate", 0.8, 1)
    o = helfrich.generators.branch_start("oblate", 0.8, 1)
    assert np.ptp(p.vertices[:, 2]) > np.ptp(p.vertices[:, 0]) > np.ptp(o.vertices[:, 2])
    with pytest.raises(ValueError, match="unknown shape family 'cube'"):
        helfrich.generators.branch_start("cube", 0.8)


@pytest.mark.parametrize("make, message", [
    (lambda: helfrich.icosphere(2, radius=-1.0), "radius must be > 0"),
    (lambda: helfrich.icosphere(2, radius="x"), "radius must be a number"),
    (lambda: helfrich.ellipsoid((1, 1, 2)), "a must be a number"),
    (lambda: helfrich.ellipsoid(1, 0, 2), "b must be > 0"),
    (lambda: helfrich.irregular_ellipsoid((1, 1, 2)), "a must be a number"),
    (lambda: helfrich.irregular_icosphere(2, jitter=-0.5), "jitter must be >= 0"),
    (lambda: helfrich.torus((3, 1)), "R must be a number"),
    (lambda: helfrich.irregular_torus(3, float("nan")), "r must be finite"),
])
def test_generators_name_the_bad_parameter(make, message):
    # what a user mistypes (axes as one tuple, a negative radius) is named, not a NumPy stack trace
    with pytest.raises(ValueError, match=message):
        make()
