import numpy as np
import pytest
import scipy.sparse as sp

import helfrich
from helfrich.assembly import local_mass, local_stiffness, lumped_mass, mass_matrix, stiffness_matrix
from helfrich.geometry import corner_cotangents, face_areas


def coo_reference(local, F, n):
    """Straightforward COO assembly, independent of the cached pattern."""
    rows = np.repeat(F[:, :, None], 3, axis=2).ravel()
    cols = np.repeat(F[:, None, :], 3, axis=1).ravel()
    return sp.coo_matrix((local.ravel(), (rows, cols)), shape=(n, n)).tocsr()


@pytest.fixture
def mesh():
    return helfrich.irregular_torus(3, 1, 12, seed=1)


def test_mass_matrix(mesh):
    V, t = mesh.vertices, mesh.topology
    M = mass_matrix(V, t)
    one = np.ones(mesh.n_vertices)
    assert one @ M @ one == pytest.approx(mesh.area, rel=1e-14)
    np.testing.assert_allclose(M @ one, lumped_mass(V, t), rtol=1e-13)
    assert abs(M - M.T).max() < 1e-16
    assert np.linalg.eigvalsh(M.toarray()).min() > 0
    ref = coo_reference(local_mass(face_areas(V, t.faces)), t.faces, mesh.n_vertices)
    assert abs(M - ref).max() < 1e-15


def test_stiffness_matrix(mesh):
    V, t = mesh.vertices, mesh.topology
    K = stiffness_matrix(V, t)
    np.testing.assert_allclose(K @ np.ones(mesh.n_vertices), 0, atol=1e-12)
    # coordinate functions: sum_d int |grad_S x_d|^2 = int tr(P_tangent) = 2 |S|, exactly per triangle
    assert np.einsum("id,id->", V, K @ V) == pytest.approx(2 * mesh.area, rel=1e-12)
    assert np.linalg.eigvalsh(K.toarray()).min() > -1e-10
    ref = coo_reference(local_stiffness(corner_cotangents(V, t.faces)), t.faces, mesh.n_vertices)
    assert abs(K - ref).max() < 1e-13


def test_pattern_reused_after_moving_vertices(mesh):
    t = mesh.topology
    M1 = mass_matrix(mesh.vertices, t)
    pattern = t.pattern
    V2 = mesh.vertices * [1.0, 1.3, 0.7]
    M2 = mass_matrix(V2, t)
    assert t.pattern is pattern
    assert M2.indices is M1.indices or np.array_equal(M2.indices, M1.indices)
    ref = coo_reference(local_mass(face_areas(V2, t.faces)), t.faces, mesh.n_vertices)
    assert abs(M2 - ref).max() < 1e-15


def test_local_stiffness_of_right_triangle():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    K = local_stiffness(corner_cotangents(V, np.array([[0, 1, 2]])))[0]
    # grad phi_0 = (-1, -1), grad phi_1 = (1, 0), grad phi_2 = (0, 1), area 1/2
    G = np.array([[-1.0, -1], [1, 0], [0, 1]])
    np.testing.assert_allclose(K, 0.5 * G @ G.T, atol=1e-15)


def test_edge_assembly_is_the_block_assembly_bit_for_bit(mesh):
    """The edge-by-edge mass and stiffness matrices hold exactly the values of scattering the
    (m, 3, 3) local blocks (same sums in the same order), also on a Topology whose edges are not
    in key order (the pattern's general path)."""
    from helfrich.mesh import Topology

    V, t = mesh.vertices, mesh.topology
    perm = np.random.default_rng(2).permutation(t.n_edges)
    shuffled = Topology(t.faces, t.n_vertices, t.edges[perm], t.edge_faces[perm], t.edge_opposite[perm],
                        np.argsort(perm)[t.face_edges])
    for topo in (t, shuffled):
        a = face_areas(V, topo.faces)
        for fast, local in ((mass_matrix(V, topo), local_mass(a)),
                            (stiffness_matrix(V, topo), local_stiffness(corner_cotangents(V, topo.faces)))):
            blocks = topo.pattern.assemble(local)
            np.testing.assert_array_equal(fast.indices, blocks.indices)
            np.testing.assert_array_equal(fast.data, blocks.data)
