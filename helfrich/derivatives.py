"""Derivative kernels of the discrete geometry with respect to the vertex positions X (n, 3).

Every estimator's shape gradient (:mod:`helfrich.estimators`) is assembled from these
blocks; the derivation is written out in ``docs/gradient.md`` and the names follow it.
All kernels are vectorized and add into one :class:`Scatter`, which scatters to the
vertices with sparse products.

Per-face and per-corner vectors are component-major: (3, m) for one vector per face (``[d, T]``)
and (3, 3, m) for one per corner (``[d, k, T]``), the layout of :attr:`helfrich.Mesh.sides`.
Every product then runs on contiguous rows instead of the strided columns of (m, 3) arrays
(2-3x faster per operation, measured at 20k and 1.3M faces). ``normals_t`` are the faces' unit
normals in this layout (:func:`helfrich.geometry.face_normals_and_areas_t`).

* ``d|T|``:  dA_T/dx_a = 1/2 nu_T x (x_c - x_b)               (a, b, c cyclic)
* ``d|E|``:  ``d|E|/dx_j`` = -``d|E|/dx_i`` = e / ``|e|``
* ``dtheta``: ``dtheta/dx_k = -|e| / (2 A_L) nu_L``, ``dtheta/dx_l = -|e| / (2 A_R) nu_R``, and
  ``dtheta/dx_i = -(1 - s_k) dtheta/dx_k - (1 - s_l) dtheta/dx_l``,
  ``dtheta/dx_j = -s_k dtheta/dx_k - s_l dtheta/dx_l``,  ``s = (x - x_i) . e / |e|^2``
* ``dcot``:  cot_k = (u . w) / (2 A_T) with u, w the sides leaving corner k
* ``d|Omega|``: ``d|Omega|/dx_a`` = 1/6 sum_T x_b x x_c

Bilinear forms of the matrix derivatives reduce to these: ``u^T dM v`` to area weights
``(U V + sum_a u_a v_a) / 12`` per face (U = sum over the corners), and
``u^T dK v = 1/2 sum_k dcot_k (u_a - u_b)(v_a - v_b)`` to corner weights.
"""

from __future__ import annotations

import numpy as np

from .geometry import cross, cross_t, dot_t, rows

__all__ = ["Scatter", "face_area_derivatives", "add_face_area_terms", "add_edge_length_terms", "add_dihedral_terms",
           "add_edge_terms_by_face", "add_jump_terms_by_face",
           "add_cotangent_terms", "add_volume_terms", "add_cross_terms", "corner_values", "mass_form_weights",
           "stiffness_form_weights", "scatter_corners", "scatter_faces", "face_blocks", "FACE_BLOCK"]


class Scatter:
    """Accumulates derivative contributions per face corner, per edge stencil (i, j, k, l)
    and per vertex; ``result`` scatters them to the vertices with sparse products."""

    def __init__(self, topo):
        self.topo = topo
        # per corner: component-major (3, 3, m); per edge stencil: (4, ne, 3), the reference kernels'
        self._corner = None
        self._edge = None
        self.vertex = np.zeros((topo.n_vertices, 3))

    @property
    def corner(self) -> np.ndarray:
        """(3, 3, m) [xyz, corner, face], allocated on first use (or set by the first
        :func:`add_face_area_terms`, which then writes it without a zeroed array to add to)."""
        if self._corner is None:
            self._corner = np.zeros((3, 3, self.topo.n_faces))
        return self._corner

    @property
    def edge(self) -> np.ndarray:
        """(4, ne, 3) [(i, j, k, l), edge, xyz], allocated on first use: the estimators add their
        edge terms face by face (:func:`add_edge_terms_by_face`), so most gradients never need it."""
        if self._edge is None:
            self._edge = np.zeros((4, self.topo.n_edges, 3))
        return self._edge

    def result(self) -> np.ndarray:
        t = self.topo
        out = self.vertex if self._corner is None else self.vertex + scatter_corners(t, self._corner)
        if self._edge is not None:
            out += t.edge_stencil_scatter @ self._edge.reshape(-1, 3)
        return out


BINCOUNT_MIN_FACES = 250_000
"""From this many faces on, :func:`scatter_corners` sums with ``np.bincount`` instead of sparse
products. Measured on the 2-core VM (medians of 7, one component of a (3, 3, m) array each):
at 82k faces the product took 0.62-0.67 ms against 1.05-1.24 for bincount (the vector it
gathers from stays in cache); at 328k faces 6.4-6.8 against 5.8 ms, and at 1.3M faces 31.5
against 24.3-24.9 ms (the product's random gathers miss the cache, bincount writes into the
smaller vertex array). Both add each vertex's corners in ascending order: the same digits."""


def scatter_corners(topo, C: np.ndarray) -> np.ndarray:
    """Sum per-corner vectors C (3, 3, m) at the vertices: (n, 3), per component one sparse
    product or, on large meshes, one ``np.bincount`` (:data:`BINCOUNT_MIN_FACES`). Either sums each
    vertex's corners in the order of their flat index k m + f, as one product with 3 columns would."""
    out = np.empty((topo.n_vertices, 3))
    if topo.n_faces >= BINCOUNT_MIN_FACES:
        idx = topo.corner_vertices.reshape(-1)  # (3 m,) corner-major, the columns of corner_scatter
        for d in range(3):
            out[:, d] = np.bincount(idx, weights=C[d].reshape(-1), minlength=topo.n_vertices)
        return out
    for d in range(3):
        out[:, d] = topo.corner_scatter @ C[d].ravel()
    return out


def scatter_faces(topo, P: np.ndarray) -> np.ndarray:
    """Add a per-face vector P (3, m) to each of the face's three vertices: (n, 3)."""
    out = np.empty((topo.n_vertices, 3))
    for d in range(3):
        out[:, d] = topo.vertex_faces_matrix @ P[d]
    return out


FACE_BLOCK = 32_768
"""Faces per block of the per-face kernels that make several temporaries (edge, jump, face-area,
cotangent, mass- and stiffness-form terms):
each block's rows (256 KiB) stay in cache, and the temporaries, a block's size, are reused from
the heap instead of being page-faulted anew on large meshes. Every face's arithmetic is the same
as in one pass, so are the digits. Measured on the 2-core VM, the jump terms alone: at 328k faces
15.6-16.2 ms against 18.7-19.6 in one pass, at 1.3M faces 62-71 ms against 100 ms (and 300-440 ms
in the passes that page-faulted their temporaries); blocks of 4096 faces were slower (21-23 and
82-94 ms), their Python overhead showing."""


def face_blocks(m: int):
    """Slices of at most :data:`FACE_BLOCK` consecutive faces covering range(m)."""
    return [slice(f, min(f + FACE_BLOCK, m)) for f in range(0, m, FACE_BLOCK)]


# --- derivative kernels: each adds sum_entity w * d(quantity)/dX to a Scatter -----------------


def face_area_derivatives(normals_t: np.ndarray, sides: np.ndarray) -> np.ndarray:
    """``d|T|/dx_a`` for every corner a of every face, (3, 3, m): ``[:, a, T] = 1/2 nu_T x
    (x_c - x_b)``, from the unit normals (3, m) and :attr:`helfrich.Mesh.sides` (3, 3, m)."""
    D = np.empty(sides.shape)
    for f in face_blocks(normals_t.shape[1]):  # temporaries of a block's size (FACE_BLOCK)
        half_n = 0.5 * normals_t[:, f]
        for a in range(3):
            cross_t(half_n, sides[:, a, f], out=D[:, a, f])  # x_c - x_b is the side opposite a
    return D


def add_face_area_terms(S: Scatter, D, w_face, overwrite: bool = False) -> None:
    """Add sum_T w_T ``d|T|/dX``, with D (3, 3, m) from :func:`face_area_derivatives`;
    ``overwrite``: D is not needed afterwards, and is scaled in place (no temporary)."""
    if overwrite:
        D *= w_face
        if S._corner is None:  # the first corner terms: they become the corner array
            S._corner = D
        else:
            S._corner += D
        return
    if S._corner is None:  # the first corner terms: one product, no zeroed array and no temporary
        S._corner = np.multiply(w_face, D)
        return
    for a in range(3):  # per corner: (3, m) temporaries
        S.corner[:, a] += w_face * D[:, a]


def add_edge_length_terms(S: Scatter, V, edges, lengths, w_edge) -> None:
    """Add sum_E w_E ``d|E|/dX``."""
    e = rows(V, edges[:, 1]) - rows(V, edges[:, 0])
    g = (w_edge / lengths)[:, None] * e
    S.edge[1] += g
    S.edge[0] -= g


def add_dihedral_terms(S: Scatter, V, topo, normals, areas, lengths, w_edge) -> None:
    """Add sum_E w_E dtheta_E/dX (theta as in :func:`helfrich.geometry.dihedral_angles`)."""
    i, j = topo.edges[:, 0], topo.edges[:, 1]
    k, l = topo.edge_opposite[:, 0], topo.edge_opposite[:, 1]
    fl, fr = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    xi = rows(V, i)
    e = rows(V, j) - xi
    inv_l2 = 1.0 / (lengths * lengths)
    s_k = (np.einsum("ij,ij->i", rows(V, k) - xi, e) * inv_l2)[:, None]
    s_l = (np.einsum("ij,ij->i", rows(V, l) - xi, e) * inv_l2)[:, None]
    gk = (-w_edge * lengths / (2.0 * areas[fl]))[:, None] * rows(normals, fl)
    gl = (-w_edge * lengths / (2.0 * areas[fr]))[:, None] * rows(normals, fr)
    S.edge[2] += gk
    S.edge[3] += gl
    gj = s_k * gk
    gj += s_l * gl  # -dtheta/dx_j
    S.edge[1] -= gj
    gk += gl
    gk -= gj  # -dtheta/dx_i = (1 - s_k) g_k + (1 - s_l) g_l
    S.edge[0] -= gk


def add_edge_terms_by_face(S: Scatter, normals_t, areas, sides, face_edges_t, w_length, w_dihedral) -> None:
    """Add sum_E (w_length_E ``d|E|/dX`` + w_dihedral_E dtheta_E/dX) face by face, into the corners.

    The same sum as :func:`add_edge_length_terms` + :func:`add_dihedral_terms`, regrouped: each
    edge's terms split between its two faces. In face T, corner c faces the side e_c from
    corner p = c + 1 to q = c + 2. The dihedral part is gamma_c nu_T with
    gamma_c = -w_dihedral ``|E_c|`` / (2 ``|T|``) at c, -(1 - t_c) gamma_c nu_T at p and -t_c gamma_c nu_T
    at q, t_c = (x_c - x_p) . e_c / ``|e_c|^2`` (the same formula in T_L and in T_R, which
    traverses the edge backwards: there t_c is 1 - s). The length part is half of the edge's,
    +-w_length / 2 e_c / ``|e_c|`` at q and p. Every term is then a scalar times nu_T or a side,
    per face: no gathers of edge stencils and one scatter (with the face-area terms) instead of two.
    ``normals_t`` (3, m), ``sides`` (3, 3, m), ``face_edges_t`` (3, m)
    (:attr:`helfrich.mesh.Topology.face_edges_t`), ``w_length`` and ``w_dihedral`` (ne,).

    The faces go in blocks (:data:`FACE_BLOCK`), each with three (3, b) arrays and two (b,) rows
    live, every product written in place in the order of the formulas above. Temporaries the size
    of the mesh were page-faulted anew on every call wherever the heap could not keep them
    (:mod:`helfrich.allocator`), which cost as much as the arithmetic (benchmarks/RESULTS.md,
    "fewer temporaries, and glibc's thresholds at import")."""
    C = S.corner
    for f in face_blocks(areas.size):
        fe = face_edges_t[:, f]  # (3, b): the edge opposite each corner
        _edge_terms_by_face(C[:, :, f], normals_t[:, f], areas[f], sides[:, :, f], np.take(w_length, fe),
                            np.take(w_dihedral, fe), times_length=False)


def add_jump_terms_by_face(S: Scatter, normals_t, areas, sides, face_edges_t, corner_vertices, sigma, theta) -> None:
    """:func:`add_edge_terms_by_face` for sigma^T db, b_i = 1/4 sum_E theta_E ``|E|`` over the edges at i:
    the weights s_E theta_E and s_E ``|E|`` with s_E = (sigma_i + sigma_j) / 4, made per face from
    sigma at the corners (3, m) and theta at the sides (3, m), and ``|E|`` from the face's own side
    (the digits of ``lengths``: the same coordinates, squared): two gathers of 3 m values instead
    of two of ne and two of 3 m, and no (ne,) temporaries. ``sigma`` (n,), ``theta`` (ne,),
    ``corner_vertices`` (3, m) (:attr:`helfrich.mesh.Topology.corner_vertices`)."""
    C = S.corner
    for f in face_blocks(areas.size):
        sc = np.take(sigma, corner_vertices[:, f])  # (3, b)
        s = np.empty_like(sc)
        for c in range(3):  # side c runs between corners c + 1 and c + 2: s_E = (sigma_i + sigma_j) / 4 either way
            np.add(sc[(c + 1) % 3], sc[(c + 2) % 3], out=s[c])
        del sc
        s *= 0.25
        w_length = np.take(theta, face_edges_t[:, f])
        w_length *= s
        _edge_terms_by_face(C[:, :, f], normals_t[:, f], areas[f], sides[:, :, f], w_length, s, times_length=True)


def _edge_terms_by_face(C, normals_t, areas, sides, beta, gamma, times_length: bool) -> None:
    """The kernel of :func:`add_edge_terms_by_face` on b faces, adding into their corners C (3, 3, b),
    from per-face weights (3, b) that it overwrites: ``beta`` the length weights, ``gamma`` the
    dihedral ones, or (``times_length``) the dihedral ones divided by ``|E|``."""
    e = [sides[:, c] for c in range(3)]  # e_c = x_{c+2} - x_{c+1}, the side opposite corner c: (3, m)
    # beta becomes w_l / (2 |E|), gamma -w_d |E| / (2 |T|)
    t = np.empty_like(gamma)  # |E|^2, then t_c
    row = np.empty_like(areas)
    for c in range(3):
        L2 = t[c]
        np.multiply(e[c][0], e[c][0], out=L2)  # dot_t's order: (p0 + p2) + p1
        L2 += np.multiply(e[c][2], e[c][2], out=row)
        L2 += np.multiply(e[c][1], e[c][1], out=row)
        L = np.sqrt(L2, out=row)
        if times_length:
            gamma[c] *= L  # w_d = s |E|
        gamma[c] *= L
        np.negative(gamma[c], out=gamma[c])
        beta[c] *= 0.5
        beta[c] /= L
    inv_2A = np.divide(0.5, areas)
    gamma *= inv_2A
    # x_c - x_p = -e_{c-1}; t_c = -(e_{c-1} . e_c) / |e_c|^2
    for c in range(3):
        a, b = e[c - 1], e[c]
        np.multiply(a[0], b[0], out=row)
        row += a[2] * b[2]
        row += a[1] * b[1]
        np.negative(row, out=row)
        np.divide(row, t[c], out=t[c])
    del inv_2A
    g = np.empty_like(areas)
    for r in range(3):
        a, b = (r - 1) % 3, (r + 1) % 3  # r is p of the side opposite a, q of the side opposite b
        # g = gamma_r - (1 - t_a) gamma_a - t_b gamma_b
        np.subtract(1.0, t[a], out=row)
        row *= gamma[a]
        np.subtract(gamma[r], row, out=g)
        np.multiply(t[b], gamma[b], out=row)
        g -= row
        for d in range(3):
            Cd = C[d, r]
            Cd += np.multiply(g, normals_t[d], out=row)
            Cd += np.multiply(beta[b], e[b][d], out=row)
            Cd -= np.multiply(beta[a], e[a][d], out=row)


def add_cotangent_terms(S: Scatter, areas, cot, w_corner, sides) -> np.ndarray:
    """Add sum_{T,k} w_Tk dcot_Tk/dX except its ``d|T|`` part, which is returned as face
    weights (m,) for :func:`add_face_area_terms`; ``w_corner`` and ``cot`` (m, 3), ``sides``
    (3, 3, m). In blocks of faces (:data:`FACE_BLOCK`)."""
    C = S.corner
    w_area = np.empty_like(areas)
    for f in face_blocks(areas.size):
        w_area[f] = _cotangent_terms(C[:, :, f], areas[f], cot[f], w_corner[f], sides[:, :, f])
    return w_area


def _cotangent_terms(C, areas, cot, w_corner, sides) -> np.ndarray:
    """:func:`add_cotangent_terms` on b faces, adding into their corners C (3, 3, b)."""
    inv_2A = 1.0 / (2.0 * areas)
    # d cot_k = [d(u.w) - 2 cot_k dA] / (2A)
    w_area = -2.0 * np.einsum("ij,ij->i", w_corner, cot) * inv_2A
    row = np.empty_like(areas)  # the products one row at a time, in place: no (3, b) temporaries
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        # the sides leaving corner k: u = x_a - x_k = e_b, w = x_b - x_k = -e_a
        u, mw = sides[:, b], sides[:, a]
        s = w_corner[:, k] * inv_2A
        for d in range(3):
            C[d, a] -= np.multiply(s, mw[d], out=row)
            C[d, b] += np.multiply(s, u[d], out=row)
            np.subtract(u[d], mw[d], out=row)
            row *= s
            C[d, k] -= row
    return w_area


def add_volume_terms(S: Scatter, V, F, w: float) -> None:
    """Add w ``d|Omega|/dX``."""
    Vc = V - V.mean(axis=0)  # the gradient is translation invariant; centring keeps digits
    x = np.stack([np.take(np.ascontiguousarray(Vc[:, d]), F.T) for d in range(3)])  # (3, 3, m)
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        S.corner[:, a] += (w / 6.0) * cross_t(x[:, b], x[:, c])


# --- bilinear forms of the matrix derivatives ---------------------------------------------------


def corner_values(topo, u: np.ndarray) -> np.ndarray:
    """A vertex field u (n,) or (n, d) at every face corner: (3, m) or (3, m, d), corner-major
    (one gather, shared by the bilinear forms below)."""
    return np.take(u, topo.corner_vertices, axis=0)


def mass_form_weights(pairs) -> np.ndarray:
    """Face weights w_T with sum_pairs c u^T dM v = sum_T w_T ``d|T|``; pairs of (c, u, v) with
    u, v the fields' :func:`corner_values` (3, m). In blocks of faces (:data:`FACE_BLOCK`)."""
    m = pairs[0][1].shape[1]
    w = np.empty(m)
    for f in face_blocks(m):
        w[f] = _mass_form_block([(c, u[:, f], v[:, f]) for c, u, v in pairs])
    return w


def _mass_form_block(pairs) -> np.ndarray:
    w = None
    for c, u, v in pairs:
        dot = u[0] * v[0]
        dot += u[2] * v[2]  # the order of numpy's einsum over three terms: the same digits as before
        dot += u[1] * v[1]
        term = (u[0] + u[1] + u[2]) * (v[0] + v[1] + v[2])
        term += dot
        term *= c
        term /= 12.0
        if w is None:
            w = term
        else:
            w += term
    return w


def stiffness_form_weights(pairs, m: int) -> np.ndarray:
    """Corner weights (m, 3) with sum_pairs c u^T dK v = sum_{T,k} w_Tk dcot_Tk.

    u, v: :func:`corner_values` (3, m) or (3, m, d) (then the form is summed over components).
    In blocks of faces (:data:`FACE_BLOCK`)."""
    w = np.zeros((3, m))
    for f in face_blocks(m):
        wf = w[:, f]
        for c, u, v in pairs:
            for k in range(3):
                a, b = (k + 1) % 3, (k + 2) % 3
                du, dv = u[a][f] - u[b][f], v[a][f] - v[b][f]
                prod = du * dv if du.ndim == 1 else np.einsum("ij,ij->i", du, dv)
                wf[k] += 0.5 * c * prod
    return np.ascontiguousarray(w.T)  # (m, 3) C-ordered: einsum over it sums in the usual order


def add_cross_terms(S: Scatter, sides, Q) -> None:
    """Add d/dX of sum_T Q_T . c_T with c_T = (x_b - x_a) x (x_c - x_a); Q (3, m), ``sides`` (3, 3, m)."""
    # x_c - x_a = -e_1, x_b - x_a = e_2
    gb = cross_t(Q, sides[:, 1])
    gc = cross_t(Q, sides[:, 2])
    C = S.corner
    C[:, 1] += gb
    C[:, 2] += gc
    C[:, 0] -= gb + gc
