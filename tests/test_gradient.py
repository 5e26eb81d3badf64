"""The shape gradient is the exact derivative of the discrete energy: Taylor tests, finite
differences, exact invariances and closed forms, for every curvature variant."""

import math
import zlib

import numpy as np
import pytest

import helfrich
from helfrich.curvature import METHODS
from helfrich.geometry import dihedral_angles
from helfrich.derivatives import Scatter, add_dihedral_terms
from helfrich.gradient import area_gradient, volume_gradient
from helfrich.mesh import Topology
from helfrich.testing import nodal_direction, smooth_direction, taylor_test

MESHES = {
    "sphere": lambda: helfrich.irregular_icosphere(2, seed=21),
    "ellipsoid": lambda: helfrich.irregular_ellipsoid(1, 1.5, 0.8, 2, seed=22),
    "torus": lambda: helfrich.irregular_torus(3, 1, 8, seed=23),
}
PHYS = dict(kappa_b=1.7, H0=0.6, c_A=2.0, c_V=3.0)


def targets(mesh):
    return dict(area=1.05 * mesh.area, volume=0.9 * mesh.volume)


@pytest.fixture(scope="module", params=list(MESHES))
def mesh(request):
    return MESHES[request.param]()


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", ["smooth", "nodal"])
@pytest.mark.parametrize("term", ["total", "bending", "area_penalty", "volume_penalty", "area", "volume"])
@pytest.mark.parametrize("seed", [0, 1])
def test_taylor_second_order(mesh, method, kind, term, seed):
    V = (smooth_direction if kind == "smooth" else nodal_direction)(mesh, seed=zlib.crc32(f"{kind}{term}{seed}".encode()) % 1000)
    # direct solves: CG's 1e-10 residual would show in the smallest remainders
    r = taylor_test(mesh, V, halvings=5, verbose=False, term=term, method=method, solver="direct",
                    **PHYS, **targets(mesh))
    assert 1.9 <= r.slope <= 2.1, f"{method}/{term}: slope {r.slope:.3f}\n{r}"
    assert np.all(r.orders > 1.8), str(r)


ADE = dict(ade_modulus=0.8, reduced_area_difference0=1.1)


@pytest.mark.parametrize("method, term", [(m, "total") for m in METHODS] + [("lumped", "ade"),
                                                                               ("lumped", "total_mean_curvature")])
@pytest.mark.parametrize("kind", ["smooth", "nodal"])
def test_taylor_second_order_with_ade(mesh, method, term, kind):
    """The ADE term (2 pi kbar / A)(M - M0)^2 and the total mean curvature M = 1/2 sum theta |E|:
    their gradients are exact (dM through the dihedral and edge-length kernels, d(Delta a)
    through dM and dA), for every estimator's total."""
    V = (smooth_direction if kind == "smooth" else nodal_direction)(mesh, seed=zlib.crc32(f"ade{kind}{term}".encode()) % 1000)
    r = taylor_test(mesh, V, halvings=5, verbose=False, term=term, method=method, solver="direct",
                    **PHYS, **ADE, **targets(mesh))
    assert 1.9 <= r.slope <= 2.1, f"{method}/{term}: slope {r.slope:.3f}\n{r}"
    assert np.all(r.orders > 1.8), str(r)


def test_ade_energy_is_miao_et_al_and_zero_at_its_preferred_difference():
    """W_ADE = (kbar pi / (2 A d^2)) (Delta A - Delta A0)^2 with Delta A = 2 d M, computed from M
    and A directly; it vanishes where Delta a = Delta a0, and the bending terms are unchanged."""
    m = helfrich.ellipsoid(1, 1.4, 0.8, resolution=3)
    A, M, d, kbar = m.area, m.total_mean_curvature, 0.01, 0.8
    R0 = math.sqrt(A / (4 * math.pi))
    dA0 = 2 * d * 4 * math.pi * R0 * 1.1  # Delta A0 = 2 d M0, M0 = 4 pi R0 Delta a0
    t = helfrich.energy(m, method="lumped", **ADE)
    assert t.ade == pytest.approx(kbar * math.pi / (2 * A * d**2) * (2 * d * M - dA0) ** 2, rel=1e-12)
    assert t.total == pytest.approx(t.bending + t.ade, rel=1e-15)
    assert t.bending == helfrich.energy(m, method="lumped").bending
    at = helfrich.energy(m, method="lumped", ade_modulus=kbar, reduced_area_difference0=m.reduced_area_difference)
    assert at.ade == pytest.approx(0.0, abs=1e-20)
    with pytest.raises(ValueError, match="needs the preferred reduced area difference"):
        helfrich.energy(m, ade_modulus=1.0)
    with pytest.raises(ValueError, match="no effect without ade_modulus"):
        helfrich.energy(m, reduced_area_difference0=1.0)


@pytest.mark.parametrize("method", METHODS)
def test_central_difference(mesh, method):
    kw = dict(method=method, **PHYS, **targets(mesh))
    res = helfrich.energy_and_gradient(mesh, **kw)
    for seed in range(3):
        V = nodal_direction(mesh, seed)
        t = 1e-6
        Jp = helfrich.energy_and_gradient(mesh.with_vertices(mesh.vertices + t * V), **kw).total
        Jm = helfrich.energy_and_gradient(mesh.with_vertices(mesh.vertices - t * V), **kw).total
        fd = (Jp - Jm) / (2 * t)
        assert fd == pytest.approx(np.sum(res.gradient * V), rel=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_exact_invariances(mesh, method):
    res = helfrich.energy_and_gradient(mesh, method=method, solver="direct", **PHYS, **targets(mesh))
    X = mesh.vertices - mesh.vertices.mean(axis=0)
    for G in (res.gradient, res.bending_gradient, res.area_gradient, res.volume_gradient):
        scale = np.linalg.norm(G, axis=1).sum()
        assert np.abs(G.sum(axis=0)).max() <= 1e-10 * scale  # translation
        assert np.abs(np.cross(X, G).sum(axis=0)).max() <= 1e-10 * scale * np.abs(X).max()  # rotation
    # scale invariance of W alone at H0 = 0
    G0 = helfrich.energy_and_gradient(mesh, method=method, solver="direct", kappa_b=2.0).bending_gradient
    assert abs(np.sum(X * G0)) <= 1e-10 * np.sum(np.linalg.norm(X, axis=1) * np.linalg.norm(G0, axis=1))


def test_gradients_of_area_and_volume_are_homogeneous(mesh):
    """Euler's theorem: x . d|S|/dx = 2 |S| and x . d|Omega|/dx = 3 |Omega|."""
    X = mesh.vertices - mesh.vertices.mean(axis=0)
    m0 = mesh.with_vertices(X)
    assert np.sum(X * area_gradient(m0)) == pytest.approx(2 * m0.area, rel=1e-13)
    assert np.sum(X * volume_gradient(m0)) == pytest.approx(3 * m0.volume, rel=1e-13)


@pytest.mark.parametrize("h", [0.3, -0.5, 1.2])
def test_single_hinge_closed_form(h):
    """Two triangles over the x axis, wings at (0.5, +-1, -h): theta = 2 atan(h) and
    dtheta/dx_k = (0, -h, -1)/(1 + h^2), dtheta/dx_l = (0, h, -1)/(1 + h^2),
    dtheta/dx_i = dtheta/dx_j = (0, 0, 1)/(1 + h^2)."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1, -h], [0.5, -1, -h]])
    F = np.array([[0, 1, 2], [1, 0, 3]])
    topo = Topology(F, 4, np.array([[0, 1]]), np.array([[0, 1]]), np.array([[2, 3]]), np.zeros((2, 3), int))
    normals, areas = helfrich.geometry.face_normals_and_areas(V, F)
    assert dihedral_angles(V, topo)[0] == pytest.approx(2 * math.atan(h), rel=1e-14)
    S = Scatter(topo)
    add_dihedral_terms(S, V, topo, normals, areas, np.array([1.0]), np.array([1.0]))
    q = 1 + h * h
    expected = np.array([[0, 0, 1 / q], [0, 0, 1 / q], [0, -h / q, -1 / q], [0, h / q, -1 / q]])
    np.testing.assert_allclose(S.result(), expected, atol=1e-15)


@pytest.mark.parametrize("method", ["lumped", "consistent", "regularized"])
def test_regular_tetrahedron_closed_form(method):
    """Regular tetrahedron, edge a: theta = pi - arccos(1/3) on every edge, kappa uniform, so
    W(a) = 2 kappa_b (3 sqrt3 theta^2 - 6 H0 theta a + sqrt3 H0^2 a^2) for all three liftings, and by
    symmetry g_i = gamma x_i with gamma * 1.5 a^2 = a dW/da."""
    a, kb, H0 = 1.3, 1.9, 0.7
    V = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) * a / (2 * math.sqrt(2))
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    m = helfrich.Mesh(V, F)
    th = math.pi - math.acos(1 / 3)
    s3 = math.sqrt(3)
    W = 2 * kb * (3 * s3 * th**2 - 6 * H0 * th * a + s3 * H0**2 * a**2)
    a_dWda = 2 * kb * (-6 * H0 * th * a + 2 * s3 * H0**2 * a**2)
    res = helfrich.energy_and_gradient(m, kappa_b=kb, H0=H0, method=method, solver="direct")
    assert res.terms.bending == pytest.approx(W, rel=1e-13)
    np.testing.assert_allclose(res.bending_gradient, a_dWda / (1.5 * a**2) * V, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(res.area_gradient, 4 / s3 * V, rtol=1e-13)
    np.testing.assert_allclose(res.volume_gradient, a / (3 * math.sqrt(2)) * V, rtol=1e-13)


def test_adjoint_is_exposed():
    m = helfrich.irregular_icosphere(2, seed=2)
    res = helfrich.energy_and_gradient(m, kappa_b=2.0, H0=0.3, method="consistent")
    np.testing.assert_allclose(res.sigma, 4 * 2.0 * (res.state.kappa - 0.3))  # sigma = 4 kappa_b (kappa - H0)
    reg = helfrich.energy_and_gradient(m, kappa_b=2.0, H0=0.3)
    assert reg.sigma.shape == (m.n_vertices,)
    # regularized: (M + alpha K) sigma = 4 kappa_b M (kappa - H0) + M sigma2
    st = reg.state
    lhs = (st.M + st.alpha * st.K) @ reg.sigma
    rhs = st.M @ (4 * 2.0 * (st.kappa - 0.3) + reg.adjoint.sigma2)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-8, atol=1e-10 * np.abs(rhs).max())
    # ... and its second-pass adjoint: (M + alpha K) sigma2 = 8 kappa_b alpha K kappa2
    lhs2 = (st.M + st.alpha * st.K) @ reg.adjoint.sigma2
    rhs2 = 8 * 2.0 * st.alpha * (st.K @ st.kappa2)
    np.testing.assert_allclose(lhs2, rhs2, rtol=1e-8, atol=1e-10 * np.abs(rhs2).max())
    assert helfrich.energy_and_gradient(m, method="cotan").sigma is None


def test_unpacks_and_matches_energy():
    m = helfrich.icosphere(2)
    J, G = helfrich.energy_and_gradient(m, H0=0.2, area=13.0, c_A=1.0)
    t = helfrich.energy(m, H0=0.2, area=13.0, c_A=1.0)
    assert J == pytest.approx(t.total, rel=1e-14)
    assert G.shape == (m.n_vertices, 3) and G.dtype == np.float64
    np.testing.assert_allclose(helfrich.shape_gradient(m, H0=0.2, area=13.0, c_A=1.0), G)


def test_taylor_helper_detects_a_wrong_gradient(capsys, monkeypatch):
    m = helfrich.irregular_icosphere(2, seed=4)
    import helfrich.testing as ht

    real = ht.energy_and_gradient

    def broken(mesh, **kw):
        r = real(mesh, **kw)
        r.gradient = 1.05 * r.gradient
        return r

    monkeypatch.setattr(ht, "energy_and_gradient", broken)
    r = taylor_test(m, H0=0.4, halvings=10)
    assert r.orders[-1] < 1.2 and r.slope < 1.7  # the first-order remainder exposes the 5 % error
    assert "fitted slope" in capsys.readouterr().out


@pytest.mark.parametrize("make", [lambda: helfrich.irregular_torus(3, 1, 12, seed=2),
                                  lambda: helfrich.irregular_icosphere(3, seed=4)])
def test_edge_terms_by_face_equal_the_edge_stencil_form(make):
    """The face-by-face regrouping of sum_E (a_E d|E| + b_E dtheta_E) gives the edge-stencil
    sum to rounding, for random weights on a torus (edges of both signs of theta) and a sphere;
    and the edge buffer of the scatter is never allocated by it."""
    from helfrich.derivatives import add_edge_length_terms, add_edge_terms_by_face
    from helfrich.geometry import edge_lengths, face_normals_and_areas

    m = make()
    V, t = m.vertices, m.topology
    normals, areas = face_normals_and_areas(V, t.faces)
    lengths = edge_lengths(V, t.edges)
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=t.n_edges), rng.normal(size=t.n_edges)
    ref = Scatter(t)
    add_edge_length_terms(ref, V, t.edges, lengths, a)
    add_dihedral_terms(ref, V, t, normals, areas, lengths, b)
    S = Scatter(t)
    add_edge_terms_by_face(S, np.ascontiguousarray(normals.T), areas, m.sides, t.face_edges_t, a, b)
    g_ref, g = ref.result(), S.result()
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-13 * np.abs(g_ref).max())
    assert S._edge is None


@pytest.mark.parametrize("make", [lambda: helfrich.irregular_torus(3, 1, 12, seed=2),
                                  lambda: helfrich.irregular_icosphere(3, seed=4)])
def test_jump_terms_by_face_equal_the_edge_weights_form_to_the_digit(make):
    """add_jump_terms_by_face makes the weights s_E theta_E and s_E |E| (s_E = (sigma_i + sigma_j)
    / 4) per face, |E| from the face's own side; add_edge_terms_by_face takes them per edge. The
    same products of the same numbers: bitwise equal, for a random sigma."""
    from helfrich.derivatives import add_edge_terms_by_face, add_jump_terms_by_face
    from helfrich.geometry import dihedral_angles_t, dot_t, edge_vectors_from_sides, face_normals_and_areas_t

    m = make()
    t = m.topology
    normals_t, areas = face_normals_and_areas_t(m.sides)
    e = edge_vectors_from_sides(m.sides, t)
    lengths = np.sqrt(dot_t(e, e))
    theta = dihedral_angles_t(normals_t, t, e, lengths)
    sigma = np.random.default_rng(5).normal(size=m.n_vertices)
    s_edge = 0.25 * (sigma[t.edges[:, 0]] + sigma[t.edges[:, 1]])
    ref, S = Scatter(t), Scatter(t)
    add_edge_terms_by_face(ref, normals_t, areas, m.sides, t.face_edges_t, s_edge * theta, s_edge * lengths)
    add_jump_terms_by_face(S, normals_t, areas, m.sides, t.face_edges_t, t.corner_vertices, sigma, theta)
    assert np.array_equal(S.result(), ref.result())


@pytest.mark.parametrize("method", ["lumped", "regularized"])
def test_corner_sums_by_bincount_give_the_same_digits(monkeypatch, method):
    """Large meshes sum per-corner terms with np.bincount instead of sparse products
    (helfrich.derivatives.BINCOUNT_MIN_FACES); both add each vertex's corners in the same order,
    so the gradient is bitwise the same. Checked on a small mesh with the switch moved below it,
    its vertices renumbered at random (no order in the corners to lean on)."""
    import helfrich.derivatives as derivatives

    m = helfrich.irregular_icosphere(3, seed=4)
    perm = np.random.default_rng(7).permutation(m.n_vertices)
    inv = np.empty_like(perm)
    inv[perm] = np.arange(m.n_vertices)
    scrambled = helfrich.Mesh(m.vertices[perm], inv[m.faces])
    for mesh in (m, scrambled):
        by_product = helfrich.energy_and_gradient(mesh, H0=0.3, method=method).gradient
        monkeypatch.setattr(derivatives, "BINCOUNT_MIN_FACES", 0)
        by_bincount = helfrich.energy_and_gradient(mesh.with_vertices(mesh.vertices), H0=0.3, method=method).gradient
        monkeypatch.setattr(derivatives, "BINCOUNT_MIN_FACES", 250_000)
        assert np.array_equal(by_product, by_bincount)


@pytest.mark.parametrize("method", ["lumped", "regularized", "consistent", "cotan"])
def test_face_blocks_give_the_same_digits(monkeypatch, method):
    """The per-face kernels run over blocks of faces (helfrich.derivatives.FACE_BLOCK); each
    face's arithmetic is that of one pass, so the gradient and dM/dX are bitwise the same. Checked
    with blocks of 777 faces (uneven, so the last block is short) on a 9600-face torus, against one
    block."""
    import helfrich.derivatives as derivatives

    mesh = helfrich.irregular_torus(3, 1, 40, seed=2)
    assert mesh.n_faces > 5 * 777
    kw = dict(H0=0.3, method=method, mean_curvature_gradient=True)
    monkeypatch.setattr(derivatives, "FACE_BLOCK", 10**9)
    one = helfrich.energy_and_gradient(mesh, **kw)
    monkeypatch.setattr(derivatives, "FACE_BLOCK", 777)
    assert len(derivatives.face_blocks(mesh.n_faces)) > 5
    blocks = helfrich.energy_and_gradient(mesh.with_vertices(mesh.vertices), **kw)
    assert np.array_equal(one.gradient, blocks.gradient)
    assert np.array_equal(one.mean_curvature_gradient, blocks.mean_curvature_gradient)


def test_single_precision_adjoints_give_the_double_precision_gradient(monkeypatch):
    """The regularized gradient's adjoint solves may iterate in single precision (smooth=False);
    the gradient then matches the all-double one to 1e-8 relative (both solves meet rtol 1e-10
    in double precision; measured 2e-13)."""
    import helfrich.solvers as S

    m0 = helfrich.irregular_icosphere(3, seed=2)
    m = m0.with_vertices(m0.vertices * [1.0, 1.2, 0.85])
    G_single = helfrich.energy_and_gradient(m, H0=0.5).gradient
    real = S.SPDSolver.solve
    monkeypatch.setattr(S.SPDSolver, "solve", lambda self, b, x0=None, *, smooth=True: real(self, b, x0))
    G_double = helfrich.energy_and_gradient(m.with_vertices(m.vertices), H0=0.5).gradient
    diff = np.abs(G_single - G_double).max() / np.abs(G_double).max()
    assert diff < 1e-8 and diff > 0.0  # > 0: the two paths did differ
