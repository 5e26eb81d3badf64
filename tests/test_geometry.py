import numpy as np
import pytest

import helfrich
from helfrich.geometry import (
    corner_angles,
    corner_cotangents,
    dihedral_angles,
    edge_lengths,
    enclosed_volume,
    face_normals_and_areas,
    reduced_volume,
    vertex_areas,
    vertex_normals,
)
from helfrich.mesh import Topology


def hinge(height):
    """Two triangles over the edge (0,0,0)-(1,0,0); the wings drop by ``height`` at |y| = 1."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1, -height], [0.5, -1, -height]])
    F = np.array([[0, 1, 2], [1, 0, 3]])
    return V, F


def hinge_topology(F):
    # the open hinge is not a valid Mesh; build its single interior edge by hand
    return Topology(F, 4, np.array([[0, 1]]), np.array([[0, 1]]), np.array([[2, 3]]), np.array([[-1, -1, 0], [-1, -1, 0]]))


@pytest.mark.parametrize("height", [0.3, -0.3, 1e-9, -2.0])
def test_hinge_dihedral_sign_and_value(height):
    V, F = hinge(height)
    theta = dihedral_angles(V, hinge_topology(F))
    # each wing tilts by atan(height / 1) from the horizontal; convex (height > 0) is positive
    assert theta[0] == pytest.approx(2 * np.arctan(height), rel=1e-12, abs=1e-15)


def test_dihedral_keeps_accuracy_near_flat():
    V, F = hinge(1e-12)
    theta = dihedral_angles(V, hinge_topology(F))
    assert theta[0] == pytest.approx(2e-12, rel=1e-6)  # arccos(n_L . n_R) would return 0 or 1e-8


def test_cube_edges_are_right_angles():
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    mesh = helfrich.Mesh(box.vertices, box.faces)
    theta = dihedral_angles(mesh.vertices, mesh.topology)
    on_cube_edge = np.abs(theta) > 1e-12
    assert on_cube_edge.sum() == 12  # diagonals of the square sides are flat
    np.testing.assert_allclose(theta[on_cube_edge], np.pi / 2, rtol=1e-14)
    assert mesh.volume == pytest.approx(8.0, rel=1e-14)
    assert mesh.area == pytest.approx(24.0, rel=1e-14)
    # Steiner: total mean curvature 1/2 sum theta |E| = 3 pi s for a cube of side s
    L = edge_lengths(mesh.vertices, mesh.topology.edges)
    assert 0.5 * np.sum(theta * L) == pytest.approx(3 * np.pi * 2.0, rel=1e-14)


def test_normals_areas_single_triangle():
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0]])
    n, a = face_normals_and_areas(V, np.array([[0, 1, 2]]))
    np.testing.assert_allclose(n, [[0, 0, 1]])
    assert a[0] == pytest.approx(3.0)
    cot = corner_cotangents(V, np.array([[0, 1, 2]]))
    ang = corner_angles(V, np.array([[0, 1, 2]]))
    np.testing.assert_allclose(cot[0], 1 / np.tan(ang[0]), atol=1e-15)
    np.testing.assert_allclose(ang[0], [np.pi / 2, np.arctan(3 / 2), np.arctan(2 / 3)])


def test_sphere_volume_area_converge_at_second_order():
    from conftest import fitted_rate

    h, eV, eA = [], [], []
    for s in range(2, 6):
        m = helfrich.icosphere(s, radius=1.5)
        h.append(np.sqrt(m.area / m.n_faces))
        eV.append(m.volume / (4 / 3 * np.pi * 1.5**3) - 1)
        eA.append(m.area / (4 * np.pi * 1.5**2) - 1)
    assert fitted_rate(h, eV) > 1.9 and fitted_rate(h, eA) > 1.9


def test_volume_is_translation_invariant():
    m = helfrich.irregular_ellipsoid(resolution=3)
    V2 = m.vertices + 1e4
    assert enclosed_volume(V2, m.faces) == pytest.approx(m.volume, rel=1e-10)


def test_volume_from_the_face_normals_is_the_volume():
    """The energy's form 1/3 sum |T| nu_T . (x_a - c) against the triple products (the same
    polyhedron's volume, so rounding apart: 1e-14), and exact on a displaced box (8, to 1e-13)."""
    import trimesh

    from helfrich.geometry import face_normals_and_areas_t

    m = helfrich.irregular_ellipsoid(1.0, 0.6, 2.0, resolution=3)
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    cases = [(m.vertices + [30.0, -7.0, 2.0], m.faces, enclosed_volume(m.vertices, m.faces)),
             (box.vertices + [5.0, 1.0, -3.0], box.faces, 8.0)]
    for V, F, exact in cases:
        mesh = helfrich.Mesh(V, F)
        normals_t, areas = face_normals_and_areas_t(mesh.sides)
        got = enclosed_volume(V, F, normals_t=normals_t, areas=areas)
        assert got == pytest.approx(enclosed_volume(V, F), rel=1e-14)
        assert got == pytest.approx(exact, rel=1e-13)
        assert enclosed_volume(V, F, mesh.topology.corner_vertices, normals_t=normals_t, areas=areas) == got


def test_reduced_volume():
    assert reduced_volume(4 * np.pi, 4 * np.pi / 3) == pytest.approx(1.0)
    m = helfrich.ellipsoid(1, 1.5, 0.8, resolution=5)
    assert m.reduced_volume == pytest.approx(0.926550, abs=5e-4)  # references.md


def test_vertex_areas_and_normals_on_sphere():
    m = helfrich.icosphere(4)
    A = vertex_areas(m.vertices, m.faces)
    assert A.sum() == pytest.approx(m.area, rel=1e-14)
    n = vertex_normals(m.vertices, m.faces)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, m.vertices), 1.0, atol=1e-3)


def test_total_mean_curvature_converges_at_second_order():
    """M = 1/2 sum theta |E| against int H dA: 4 pi R on a sphere and 2 pi^2 R on a torus of
    revolution (H = (R + 2 r cos phi) / (2 r (R + r cos phi)), dA = r (R + r cos phi) dphi dpsi).
    Both polyhedra converge to their smooth surfaces at second order, and so must M."""
    from conftest import fitted_rate

    h, es, et = [], [], []
    for s, n in zip(range(2, 6), (8, 16, 32, 64)):
        m = helfrich.icosphere(s, radius=1.5)
        h.append(np.sqrt(m.area / m.n_faces))
        es.append(m.total_mean_curvature / (4 * np.pi * 1.5) - 1)
        et.append(helfrich.torus(3.0, 1.0, n).total_mean_curvature / (2 * np.pi**2 * 3.0) - 1)
    assert fitted_rate(h, es) > 1.9 and abs(es[-1]) < 1e-3
    assert fitted_rate(1.0 / np.array([8, 16, 32, 64]), et) > 1.9 and abs(et[-1]) < 1e-3


def test_reduced_area_difference_is_scale_free_and_one_on_a_sphere():
    from helfrich.geometry import reduced_area_difference, total_mean_curvature_for

    m = helfrich.icosphere(5)
    assert abs(m.reduced_area_difference - 1) < 2e-4  # the mesh's M and A, each O(h^2) from the sphere's
    big = m.with_vertices(7.3 * m.vertices)
    assert big.total_mean_curvature == pytest.approx(7.3 * m.total_mean_curvature, rel=1e-13)
    assert big.reduced_area_difference == pytest.approx(m.reduced_area_difference, rel=1e-13)
    # an ellipsoid's Delta a exceeds 1 (Minkowski's inequality M^2 >= 4 pi A for convex bodies)
    assert helfrich.ellipsoid(1, 1, 2, resolution=4).reduced_area_difference > 1.02
    assert reduced_area_difference(5.0, total_mean_curvature_for(5.0, 1.23)) == pytest.approx(1.23, rel=1e-15)


def _irregular_ellipsoid():
    m = helfrich.irregular_icosphere(3, seed=2)
    return m.with_vertices(m.vertices * [1.3, 0.8, 1.0] + [0.2, -0.1, 3.0])


def test_face_sides_are_the_sides_opposite_the_corners():
    m = _irregular_ellipsoid()
    V, F = m.vertices, m.faces
    S = m.sides
    assert S.shape == (3, 3, m.n_faces) and not S.flags.writeable  # [xyz, corner, face]
    for k in range(3):
        np.testing.assert_array_equal(S[:, k].T, V[F[:, (k + 2) % 3]] - V[F[:, (k + 1) % 3]])
    np.testing.assert_array_equal(helfrich.geometry.face_sides(V, F), S)
    # a new position array gets its own sides, not the old mesh's
    moved = m.with_vertices(V * 2.0)
    np.testing.assert_array_equal(moved.sides, 2.0 * S)


def test_kernels_give_the_same_digits_from_the_shared_sides():
    # the shared-gather forms reorder no arithmetic: every value is bit-for-bit the gathered one
    from helfrich.geometry import edge_vectors, edge_vectors_from_sides

    m = _irregular_ellipsoid()
    V, F, t, S = m.vertices, m.faces, m.topology, m.sides
    n0, a0 = face_normals_and_areas(V, F)
    n1, a1 = face_normals_and_areas(V, F, S)
    np.testing.assert_array_equal(n0, n1)
    np.testing.assert_array_equal(a0, a1)
    np.testing.assert_array_equal(corner_cotangents(V, F, a0), corner_cotangents(V, F, a0, S))
    np.testing.assert_array_equal(corner_cotangents(V, F), corner_cotangents(V, F, sides=S))
    # against the gathered-row formulas the kernels replaced
    x0, x1, x2 = (np.ascontiguousarray(V[F[:, k]]) for k in range(3))
    c_rows = helfrich.geometry.cross(x1 - x0, x2 - x0)
    np.testing.assert_array_equal(a0, 0.5 * np.sqrt(np.einsum("ij,ij->i", c_rows, c_rows)))
    np.testing.assert_array_equal(helfrich.geometry.face_areas(V, F), a0)
    dots = np.stack([np.einsum("ij,ij->i", x1 - x0, x2 - x0), np.einsum("ij,ij->i", x2 - x1, x0 - x1),
                     np.einsum("ij,ij->i", x0 - x2, x1 - x2)], axis=1)
    np.testing.assert_array_equal(corner_cotangents(V, F, a0), dots / (2.0 * a0)[:, None])
    e = edge_vectors_from_sides(S, t)  # (3, ne)
    np.testing.assert_array_equal(e.T, edge_vectors(V, t.edges))
    L = np.sqrt(helfrich.geometry.dot_t(e, e))
    np.testing.assert_array_equal(L, edge_lengths(V, t.edges))
    np.testing.assert_array_equal(dihedral_angles(V, t, n0, e.T, L), dihedral_angles(V, t))
    nt, at = helfrich.geometry.face_normals_and_areas_t(S)
    np.testing.assert_array_equal(nt.T, n0)
    np.testing.assert_array_equal(at, a0)
    np.testing.assert_array_equal(helfrich.geometry.dihedral_angles_t(nt, t, e), dihedral_angles(V, t))
    # the component-major products sum as einsum does over C-ordered rows of three
    ef = np.ascontiguousarray(e.T[:m.n_faces])
    np.testing.assert_array_equal(helfrich.geometry.dot_t(nt, e[:, :m.n_faces]), np.einsum("ij,ij->i", n0, ef))
    np.testing.assert_array_equal(helfrich.geometry.cross_t(nt, e[:, :m.n_faces]).T, helfrich.geometry.cross(n0, ef))


def test_corner_vertices_and_edge_sides_index_the_left_face():
    m = _irregular_ellipsoid()
    t = m.topology
    np.testing.assert_array_equal(t.corner_vertices, m.faces.T)
    assert t.corner_vertices.flags.c_contiguous
    k, f = np.divmod(t.edge_sides, t.n_faces)
    np.testing.assert_array_equal(f, t.edge_faces[:, 0])
    np.testing.assert_array_equal(t.faces[f, (k + 1) % 3], t.edges[:, 0])
    np.testing.assert_array_equal(t.faces[f, (k + 2) % 3], t.edges[:, 1])
    # Mesh() keeps its checks' f.T as corner_vertices, unless it flipped an inward mesh's faces
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", helfrich.MeshOrientationWarning)
        flipped = helfrich.Mesh(m.vertices, m.faces[:, ::-1])
    np.testing.assert_array_equal(flipped.topology.corner_vertices, flipped.faces.T)
    np.testing.assert_array_equal(helfrich.Mesh(m.vertices, m.faces).topology.corner_vertices, m.faces.T)
