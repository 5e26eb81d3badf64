"""Geometry kernels: pure, vectorized functions of vertex positions and connectivity.

Shapes: ``V`` (n, 3) float64 vertices, ``F`` (m, 3) int64 faces (counter-clockwise from
outside), ``topo`` a :class:`helfrich.mesh.Topology`. No loops over mesh entities.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "face_sides",
    "face_normals_and_areas",
    "face_areas",
    "face_normals",
    "edge_vectors",
    "edge_vectors_from_sides",
    "face_normals_and_areas_t",
    "dihedral_angles_t",
    "cross_t",
    "dot_t",
    "take_t",
    "edge_lengths",
    "dihedral_angles",
    "corner_cotangents",
    "corner_angles",
    "enclosed_volume",
    "signed_volume_per_face",
    "reduced_volume",
    "vertex_areas",
    "vertex_normals",
    "vertex_normal_sums",
    "sum_at_vertices",
    "rows",
]


def rows(A: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``A[idx]`` for an (N, d) array: the rows at ``idx``. ``np.take`` along axis 0 copies whole
    rows and runs 2-6x faster than fancy indexing of a 2-D array (1.3M rows of a (655k, 3)
    array: 0.025 s against 0.11-0.14 s), the same values."""
    return np.take(A, idx, axis=0)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (several times faster than np.cross on them)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def cross_t(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Cross product of component-major vectors: a, b (3, ...) -> (3, ...), into ``out`` if given
    (not overlapping a or b). Each component is a contiguous row, so the products run on whole
    rows (2-3x faster than the (N, 3) form's strided columns); the same arithmetic as
    :func:`cross`, element by element."""
    if out is None:
        out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a[1] * b[2], a[2] * b[1], out=out[0])
    np.subtract(a[2] * b[0], a[0] * b[2], out=out[1])
    np.subtract(a[0] * b[1], a[1] * b[0], out=out[2])
    return out


def dot_t(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product of component-major vectors (3, ...) -> (...), summed in the order in which
    NumPy's ``einsum("ij,ij->i")`` sums a C-ordered row of three, (p0 + p2) + p1 (checked with
    NumPy 1.24 and 2.4), so that both forms give the same digits."""
    out = a[0] * b[0]
    out += a[2] * b[2]
    out += a[1] * b[1]
    return out


def face_sides(V: np.ndarray, F: np.ndarray, corner_vertices: np.ndarray | None = None) -> np.ndarray:
    """The side opposite each corner, component-major: (3, 3, m), ``[d, k, T]`` the component d
    of ``x_{k+2} - x_{k+1}`` (corners counted cyclically), so the three sides run counter-clockwise
    and side k of face T is its local edge k.

    :attr:`helfrich.Mesh.sides` keeps this array for a mesh, so that the geometry and derivative
    kernels (``sides=``) share one gather of the corner positions; the layout makes every
    component of every side a contiguous row (scalar gathers of each coordinate run 3-5x faster
    than gathers of (n, 3) rows, and the kernels' products run on whole rows).
    ``corner_vertices``: ``F.T`` as a C-contiguous (3, m) array, if at hand
    (:attr:`helfrich.mesh.Topology.corner_vertices`)."""
    FT = np.ascontiguousarray(F.T) if corner_vertices is None else corner_vertices
    out = np.empty((3, 3, F.shape[0]))
    for d in range(3):
        x = np.take(np.ascontiguousarray(V[:, d]), FT)  # (3, m): coordinate d of every corner
        for k in range(3):
            np.subtract(x[(k + 2) % 3], x[(k + 1) % 3], out=out[d, k])
    return out


def _cross_sides(sides: np.ndarray) -> np.ndarray:
    """(x1 - x0) x (x2 - x0) per face, component-major (3, m): twice the area vector."""
    # = e_2 x (-e_1) = e_1 x e_2: the same products and differences as the gathered form
    return cross_t(sides[:, 1], sides[:, 2])


def face_normals_and_areas_t(sides: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals, component-major (3, m), and areas (m,) of the faces, from
    :func:`face_sides`."""
    c = _cross_sides(sides)
    two_area = np.sqrt(dot_t(c, c))
    c /= two_area
    return c, 0.5 * two_area


def face_normals_and_areas(V: np.ndarray, F: np.ndarray, sides: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (m, 3) and areas (m,) of the faces; ``sides`` from :func:`face_sides`
    if already at hand (the same digits either way)."""
    nt, areas = face_normals_and_areas_t(face_sides(V, F) if sides is None else sides)
    return np.ascontiguousarray(nt.T), areas


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Face areas (m,)."""
    c = _cross_sides(face_sides(V, F))
    return 0.5 * np.sqrt(dot_t(c, c))


def face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Outward unit face normals (m, 3)."""
    return face_normals_and_areas(V, F)[0]


def edge_vectors(V: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """x_j - x_i for every edge (i, j): (ne, 3)."""
    return rows(V, edges[:, 1]) - rows(V, edges[:, 0])


def take_t(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[:, idx]`` for a component-major (3, N) array: one fast 1-D gather per component."""
    out = np.empty((a.shape[0],) + idx.shape)
    for d in range(a.shape[0]):
        np.take(a[d], idx, out=out[d])
    return out


def edge_vectors_from_sides(sides: np.ndarray, topo) -> np.ndarray:
    """:func:`edge_vectors` of ``topo.edges``, component-major (3, ne), from the faces'
    :func:`face_sides` (3, 3, m): each edge is its left face's side, the same difference of the
    same coordinates."""
    return take_t(sides.reshape(3, -1), topo.edge_sides)


def edge_lengths(V: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``|E|`` for every edge: (ne,)."""
    d = edge_vectors(V, edges)
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def dihedral_angles(V: np.ndarray, topo, normals: np.ndarray | None = None, edges: np.ndarray | None = None,
                    lengths: np.ndarray | None = None) -> np.ndarray:
    """Signed dihedral angle theta_E in (-pi, pi) of every edge: (ne,).

    ``theta_E = atan2((nu_L x nu_R) . tau_E, nu_L . nu_R)`` with ``tau_E`` the unit edge
    vector oriented as in the left face. Positive on convex edges, zero on flat ones; the
    atan2 form keeps full accuracy near flat (where arccos of a dot product does not).
    ``normals`` (m, 3), the edge vectors ``edges`` (ne, 3) (:func:`edge_vectors`) and their
    ``lengths`` (ne,), if already at hand.
    """
    nt = face_normals_and_areas_t(face_sides(V, topo.faces))[0] if normals is None else np.ascontiguousarray(normals.T)
    et = np.ascontiguousarray((edge_vectors(V, topo.edges) if edges is None else edges).T)
    return dihedral_angles_t(nt, topo, et, lengths)


def dihedral_angles_t(normals_t: np.ndarray, topo, edges_t: np.ndarray, lengths: np.ndarray | None = None
                      ) -> np.ndarray:
    """:func:`dihedral_angles` from component-major face normals (3, m) and edge vectors (3, ne).

    The products of :func:`cross_t` and :func:`dot_t`, in their order, one (ne,) row at a time:
    the gathered normals and four rows are live instead of nine (3, ne) arrays (fresh temporaries
    cost page faults wherever the heap cannot keep them; :mod:`helfrich.allocator`)."""
    ef = topo.edge_faces_t
    nl, nr = take_t(normals_t, ef[0]), take_t(normals_t, ef[1])
    L = np.sqrt(dot_t(edges_t, edges_t)) if lengths is None else lengths
    y, c, tau, tmp = (np.empty(L.shape) for _ in range(4))
    for d in (0, 2, 1):  # dot_t's order: (p0 + p2) + p1
        a, b = (d + 1) % 3, (d + 2) % 3
        np.multiply(nl[a], nr[b], out=c)
        c -= np.multiply(nl[b], nr[a], out=tmp)  # (nl x nr)_d
        np.divide(edges_t[d], L, out=tau)
        c *= tau
        if d == 0:  # the first product starts the sum; the empty buffer takes the next one
            y, c = c, y
        else:
            y += c
    x = np.multiply(nl[0], nr[0], out=c)
    x += np.multiply(nl[2], nr[2], out=tmp)
    x += np.multiply(nl[1], nr[1], out=tmp)
    return np.arctan2(y, x, out=tau)


def corner_cotangents(V: np.ndarray, F: np.ndarray, areas: np.ndarray | None = None,
                      sides: np.ndarray | None = None) -> np.ndarray:
    """cot of the interior angle at every corner: (m, 3), corner k of face f; ``sides`` from
    :func:`face_sides` if already at hand."""
    if sides is None:
        sides = face_sides(V, F)
    if areas is None:
        areas = face_normals_and_areas_t(sides)[1]
    # at corner k the sides leaving it are e_{k+2} and -e_{k+1}
    dots = np.stack([dot_t(sides[:, (k + 2) % 3], sides[:, (k + 1) % 3]) for k in range(3)], axis=1)
    return dots / (-2.0 * areas)[:, None]


def corner_angles(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Interior angle (radians) at every corner: (m, 3), via atan2(|u x w|, u . w)."""
    x = [rows(V, F[:, k]) for k in range(3)]
    out = np.empty(F.shape, dtype=np.float64)
    for k in range(3):  # the three corners of every face at once
        u = x[(k + 1) % 3] - x[k]
        w = x[(k + 2) % 3] - x[k]
        out[:, k] = np.arctan2(np.linalg.norm(cross(u, w), axis=1), np.einsum("ij,ij->i", u, w))
    return out


def signed_volume_per_face(V: np.ndarray, F: np.ndarray, corner_vertices: np.ndarray | None = None) -> np.ndarray:
    """(1/6) x_a . (x_b x x_c) per face: (m,); their sum is the enclosed volume.
    ``corner_vertices``: ``F.T`` C-contiguous, if at hand."""
    FT = np.ascontiguousarray(F.T) if corner_vertices is None else corner_vertices
    x = np.empty((3, 3, F.shape[0]))  # [xyz, corner, face]
    for d in range(3):
        np.take(np.ascontiguousarray(V[:, d]), FT, out=x[d])
    out = dot_t(x[:, 0], cross_t(x[:, 1], x[:, 2]))
    out /= 6.0
    return out


def enclosed_volume(V: np.ndarray, F: np.ndarray, corner_vertices: np.ndarray | None = None, *,
                    normals_t: np.ndarray | None = None, areas: np.ndarray | None = None) -> float:
    """``|Omega|`` enclosed by a closed, outward-oriented mesh (positive).

    With the faces' unit normals ``normals_t`` (3, m) and ``areas`` (m,) at hand, as
    ``1/3 sum_T |T| nu_T . (x_a - c)`` (x_a the face's first corner: x_a . (x_b x x_c) =
    x_a . ((x_b - x_a) x (x_c - x_a)), twice the area vector): one gathered corner and no cross
    products, the same value to rounding (a few ulps)."""
    # Shift to the centroid first: the sum is translation invariant but loses digits far from 0.
    c = V.mean(axis=0)
    if normals_t is None or areas is None:
        return float(signed_volume_per_face(V - c, F, corner_vertices).sum())
    first = np.ascontiguousarray(F[:, 0]) if corner_vertices is None else corner_vertices[0]
    h = np.take(V[:, 0] - c[0], first)  # summed over d: the height of x_a over the centroid along nu_T
    h *= normals_t[0]
    for d in (1, 2):
        x = np.take(V[:, d] - c[d], first)
        x *= normals_t[d]
        h += x
    return float(h @ areas) / 3.0


def reduced_volume(area: float, volume: float) -> float:
    """v = 6 sqrt(pi) V / A^(3/2); 1 for a sphere, < 1 otherwise (the one place of this formula)."""
    return float(6.0 * np.sqrt(np.pi) * volume / area**1.5)


def total_mean_curvature(V: np.ndarray, topo, normals: np.ndarray | None = None) -> float:
    """M = int H dA of the discrete surface, ``1/2 sum_E theta_E |E|`` (Steiner's formula, exact
    for the polyhedron: the area-weighted H of a parallel surface at distance d grows as
    ``A + 2 d M + ...``). 4 pi R on a sphere of radius R (in the limit of fine meshes).
    ``normals``: the unit face normals, if already at hand."""
    return float(0.5 * np.dot(dihedral_angles(V, topo, normals), edge_lengths(V, topo.edges)))


def reduced_area_difference(area: float, M: float) -> float:
    """Delta a = M / (4 pi R0) with R0 = sqrt(A / (4 pi)), i.e. M / (2 sqrt(pi A)); 1 for a sphere.

    Seifert's reduced area difference Delta A / (8 pi d R0) for a bilayer of leaflet distance
    d, since the leaflet areas differ by Delta A = 2 d M (the one place of this formula)."""
    return float(M / (2.0 * np.sqrt(np.pi * area)))


def total_mean_curvature_for(area: float, da: float) -> float:
    """M with :func:`reduced_area_difference` (area, M) = da (its inverse)."""
    return float(2.0 * np.sqrt(np.pi * area) * da)


def max_volume(area: float) -> float:
    """Volume of the sphere of area ``area``, A^(3/2) / (6 sqrt(pi)): the largest any closed surface encloses."""
    return volume_for_reduced_volume(area, 1.0)


def volume_for_reduced_volume(area: float, v: float) -> float:
    """V with 6 sqrt(pi) V / A^(3/2) = v (inverse of :func:`reduced_volume`)."""
    return float(v * area**1.5 / (6.0 * np.sqrt(np.pi)))


def vertex_areas(V: np.ndarray, F: np.ndarray, areas: np.ndarray | None = None) -> np.ndarray:
    """Barycentric (lumped-mass) vertex areas A_i = sum_{T ni i} ``|T|`` / 3: (n,)."""
    if areas is None:
        areas = face_areas(V, F)
    return sum_at_vertices(F, areas / 3.0, V.shape[0])


def sum_at_vertices(F: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Add a per-face value (m,) or (m, k) to each of the face's three vertices: (n,) or (n, k)."""
    idx = F.ravel()
    if values.ndim == 1:
        return np.bincount(idx, weights=np.repeat(values, 3), minlength=n)
    return np.stack([np.bincount(idx, weights=np.repeat(values[:, d], 3), minlength=n)
                     for d in range(values.shape[1])], axis=1)


def vertex_normal_sums(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """N_i = sum over faces at i of (x_b - x_a) x (x_c - x_a) (twice the area-weighted normal): (n, 3)."""
    return sum_at_vertices(F, np.ascontiguousarray(_cross_sides(face_sides(V, F)).T), V.shape[0])


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3)."""
    N = vertex_normal_sums(V, F)
    return N / np.linalg.norm(N, axis=1)[:, None]
