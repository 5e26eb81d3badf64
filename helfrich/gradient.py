"""Exact shape gradient dJ/dX of the discrete energy, by the adjoint method.

Every estimator of :mod:`helfrich.curvature` gives a discrete energy W(X); this module
differentiates exactly that function of the vertex positions X (n, 3). The derivation is
written out in ``docs/gradient.md``; the names here follow it.

Building blocks (all vectorized, one scatter per call):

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

from dataclasses import dataclass

import numpy as np

from .curvature import DEFAULT_SMOOTHING, CurvatureState, curvature_state
from .energy import EnergyTerms, check_parameters, energy
from .geometry import corner_cotangents, cross, face_normals_and_areas

__all__ = [
    "EnergyGradient",
    "energy_and_gradient",
    "shape_gradient",
    "area_gradient",
    "volume_gradient",
    "Scatter",
]


class Scatter:
    """Accumulates derivative contributions per face corner, per edge stencil (i, j, k, l)
    and per vertex; ``result`` scatters them to the vertices with two sparse products."""

    def __init__(self, topo):
        self.topo = topo
        # slot-major layouts: every update below touches contiguous (m, 3) or (ne, 3) blocks
        self.corner = np.zeros((3, topo.n_faces, 3))  # [corner, face, xyz]
        self.edge = np.zeros((4, topo.n_edges, 3))  # [(i, j, k, l), edge, xyz]
        self.vertex = np.zeros((topo.n_vertices, 3))

    def result(self) -> np.ndarray:
        t = self.topo
        return (self.vertex + t.corner_scatter @ self.corner.reshape(-1, 3)
                + t.edge_stencil_scatter @ self.edge.reshape(-1, 3))


# --- derivative kernels: each adds sum_entity w * d(quantity)/dX to a Scatter -----------------


def face_area_derivatives(V, F, normals) -> np.ndarray:
    """``d|T|/dx_a`` for every corner a of every face: (3, m, 3), [a, T] = 1/2 nu_T x (x_c - x_b)."""
    D = np.empty((3, F.shape[0], 3))
    x = [V[F[:, k]] for k in range(3)]
    half_n = 0.5 * normals
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        D[a] = cross(half_n, x[c] - x[b])
    return D


def add_face_area_terms(S: Scatter, D, w_face) -> None:
    """Add sum_T w_T ``d|T|/dX``, with D from :func:`face_area_derivatives`."""
    S.corner += w_face[None, :, None] * D


def add_edge_length_terms(S: Scatter, V, edges, lengths, w_edge) -> None:
    """Add sum_E w_E ``d|E|/dX``."""
    e = V[edges[:, 1]] - V[edges[:, 0]]
    g = (w_edge / lengths)[:, None] * e
    S.edge[1] += g
    S.edge[0] -= g


def add_dihedral_terms(S: Scatter, V, topo, normals, areas, lengths, w_edge) -> None:
    """Add sum_E w_E dtheta_E/dX (theta as in :func:`helfrich.geometry.dihedral_angles`)."""
    i, j = topo.edges[:, 0], topo.edges[:, 1]
    k, l = topo.edge_opposite[:, 0], topo.edge_opposite[:, 1]
    fl, fr = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    xi = V[i]
    e = V[j] - xi
    inv_l2 = 1.0 / (lengths * lengths)
    s_k = (np.einsum("ij,ij->i", V[k] - xi, e) * inv_l2)[:, None]
    s_l = (np.einsum("ij,ij->i", V[l] - xi, e) * inv_l2)[:, None]
    gk = (-w_edge * lengths / (2.0 * areas[fl]))[:, None] * normals[fl]
    gl = (-w_edge * lengths / (2.0 * areas[fr]))[:, None] * normals[fr]
    S.edge[2] += gk
    S.edge[3] += gl
    S.edge[0] -= gk + gl - s_k * gk - s_l * gl
    S.edge[1] -= s_k * gk + s_l * gl


def add_cotangent_terms(S: Scatter, V, F, areas, cot, w_corner) -> np.ndarray:
    """Add sum_{T,k} w_Tk dcot_Tk/dX except its ``d|T|`` part, which is returned as face
    weights (m,) for :func:`add_face_area_terms`; ``w_corner`` (m, 3)."""
    x = [V[F[:, k]] for k in range(3)]
    inv_2A = 1.0 / (2.0 * areas)
    # d cot_k = [d(u.w) - 2 cot_k dA] / (2A)
    w_area = -2.0 * np.einsum("ij,ij->i", w_corner, cot) * inv_2A
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        u, w = x[a] - x[k], x[b] - x[k]
        s = (w_corner[:, k] * inv_2A)[:, None]
        S.corner[a] += s * w
        S.corner[b] += s * u
        S.corner[k] -= s * (u + w)
    return w_area


def add_volume_terms(S: Scatter, V, F, w: float) -> None:
    """Add w ``d|Omega|/dX``."""
    Vc = V - V.mean(axis=0)  # the gradient is translation invariant; centring keeps digits
    x = [Vc[F[:, k]] for k in range(3)]
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        S.corner[a] += (w / 6.0) * cross(x[b], x[c])


# --- bilinear forms of the matrix derivatives ---------------------------------------------------


def mass_form_weights(F, pairs) -> np.ndarray:
    """Face weights w_T with sum_pairs c u^T dM v = sum_T w_T ``d|T|``; pairs of (c, u, v)."""
    w = np.zeros(F.shape[0])
    for c, u, v in pairs:
        uf, vf = u[F], v[F]
        w += c * (uf.sum(1) * vf.sum(1) + np.einsum("ij,ij->i", uf, vf)) / 12.0
    return w


def stiffness_form_weights(F, pairs) -> np.ndarray:
    """Corner weights (m, 3) with sum_pairs c u^T dK v = sum_{T,k} w_Tk dcot_Tk.

    u, v may be (n,) or (n, d) (then the form is summed over components)."""
    w = np.zeros(F.shape)
    for c, u, v in pairs:
        for k in range(3):
            a, b = F[:, (k + 1) % 3], F[:, (k + 2) % 3]
            du, dv = u[a] - u[b], v[a] - v[b]
            prod = du * dv if du.ndim == 1 else np.einsum("ij,ij->i", du, dv)
            w[:, k] += 0.5 * c * prod
    return w


def _cross_matrix_terms(S: Scatter, V, F, Q) -> None:
    """Add d/dX of sum_T Q_T . c_T with c_T = (x_b - x_a) x (x_c - x_a); Q (m, 3)."""
    xa, xb, xc = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    gb = cross(xc - xa, Q)
    gc = cross(Q, xb - xa)
    S.corner[1] += gb
    S.corner[2] += gc
    S.corner[0] -= gb + gc


# --- per-method bending gradients ---------------------------------------------------------------


def _bending_gradient(mesh, st: CurvatureState, kappa_b: float, H0: float, D: np.ndarray):
    """Returns (gradient (n, 3), sigma (n,) or None); D from :func:`face_area_derivatives`."""
    V, topo = mesh.vertices, mesh.topology
    F = topo.faces
    S = Scatter(topo)
    if st.method == "lumped":
        sigma = 4.0 * kappa_b * (st.kappa - H0)
        beta = 2.0 * kappa_b * (H0**2 - st.kappa**2)  # weight of dA_i
        w_face = beta[F].sum(1) / 3.0
    elif st.method == "consistent":
        km = st.kappa - H0
        sigma = 4.0 * kappa_b * km
        w_face = mass_form_weights(F, [(2.0 * kappa_b, km, km), (-1.0, sigma, st.kappa)])
    elif st.method == "regularized":
        k1, k2, a = st.kappa, st.kappa2, st.alpha
        M, K = st.M, st.K
        Kk2 = K @ k2
        # adjoints share the state factorization; warm starts from their smooth limits
        # warm start sigma from its smooth limit 4 kappa_b (k2 - H0) + sigma2 (sigma2 from 0: an
        # extrapolated guess 8 kappa_b (k1 - k2) measured slower)
        sigma2 = st.solver.solve(8.0 * kappa_b * a * Kk2)
        sigma = st.solver.solve(M @ (4.0 * kappa_b * (k1 - H0) + sigma2), x0=4.0 * kappa_b * (k2 - H0) + sigma2)
        km = k1 - H0
        w_face = mass_form_weights(F, [(2.0 * kappa_b, km, km), (-1.0, sigma, k1), (1.0, sigma2, k1), (-1.0, sigma2, k2)])
        w_corner = stiffness_form_weights(F, [(4.0 * kappa_b * a, k2, k2), (-a, sigma, k1), (-a, sigma2, k2)])
        cot = corner_cotangents(V, F, st.areas)
        w_face = w_face + add_cotangent_terms(S, V, F, st.areas, cot, w_corner)
        # alpha = c |S| / sqrt(4 pi m): d alpha = alpha / |S| d|S|
        c_alpha = 4.0 * kappa_b * (k2 @ Kk2) - sigma @ (K @ k1) - sigma2 @ Kk2
        w_face = w_face + c_alpha * a / st.total_area
        st.extra["sigma2"] = sigma2
    elif st.method == "cotan":
        return _cotan_gradient(mesh, st, kappa_b, H0, D), None
    else:  # pragma: no cover - curvature_state validates the method
        raise ValueError(st.method)
    add_face_area_terms(S, D, w_face)
    # sigma^T db = sum_E 1/4 (sigma_i + sigma_j) (theta d|E| + |E| dtheta)
    s_edge = 0.25 * sigma[topo.edges].sum(1)
    add_edge_length_terms(S, V, topo.edges, st.lengths, s_edge * st.theta)
    add_dihedral_terms(S, V, topo, st.normals, st.areas, st.lengths, s_edge * st.lengths)
    return S.result(), sigma


def _cotan_gradient(mesh, st: CurvatureState, kappa_b: float, H0: float, D: np.ndarray) -> np.ndarray:
    """W = 2 kappa_b sum_i A_i (H_i - H0)^2, H_i = n_i . (K X)_i / (2 A_i), n_i = N_i/|N_i|."""
    V, F = mesh.vertices, mesh.faces
    H, K = st.kappa, st.K
    nv = st.extra["vertex_normals"]
    KX = K @ V
    w = 2.0 * kappa_b * (H - H0)  # dW = sum w [dn.(KX) + n.(dK X) + n.(K dX)] + area terms
    S = Scatter(mesh.topology)
    p = w[:, None] * nv
    S.vertex += K @ p  # sum_i p_i . (K dX)_i
    cot = corner_cotangents(V, F, st.areas)
    w_area = add_cotangent_terms(S, V, F, st.areas, cot, stiffness_form_weights(F, [(1.0, p, V)]))
    # n_i = N_i / |N_i|, N_i = sum_T c_T: dn_i = (I - n n^T) dN_i / |N_i|
    Nn = np.linalg.norm(st.extra["vertex_normal_sums"], axis=1)
    q = w[:, None] * (KX - np.einsum("ij,ij->i", nv, KX)[:, None] * nv) / Nn[:, None]
    _cross_matrix_terms(S, V, F, q[F].sum(1))
    # A_i terms: 2 kappa_b (H - H0)^2 dA_i - 2 kappa_b 2 (H - H0) H dA_i
    beta = 2.0 * kappa_b * (H - H0) ** 2 - 2.0 * w * H
    add_face_area_terms(S, D, w_area + beta[F].sum(1) / 3.0)
    return S.result()


def area_gradient(mesh, D: np.ndarray | None = None) -> np.ndarray:
    """``d|S|/dX`` (n, 3); D (3, m, 3) from :func:`face_area_derivatives` if already at hand."""
    if D is None:
        normals, _ = face_normals_and_areas(mesh.vertices, mesh.faces)
        D = face_area_derivatives(mesh.vertices, mesh.faces, normals)
    return mesh.topology.corner_scatter @ D.reshape(-1, 3)


def volume_gradient(mesh) -> np.ndarray:
    """``d|Omega|/dX`` (n, 3)."""
    S = Scatter(mesh.topology)
    add_volume_terms(S, mesh.vertices, mesh.faces, 1.0)
    return S.result()


@dataclass
class EnergyGradient:
    """Objective, its terms and their gradients. Unpacks as ``J, G = result``.

    Attributes
    ----------
    total : float
        J = bending + area_penalty + volume_penalty.
    gradient : (n, 3) float64
        dJ/dX.
    terms : EnergyTerms
    bending_gradient, area_penalty_gradient, volume_penalty_gradient : (n, 3)
    area_gradient, volume_gradient : (n, 3)
        ``d|S|/dX`` and ``d|Omega|/dX`` (for exact constraints).
    sigma : (n,) or None
        Adjoint (energetic conjugate of kappa); None for "cotan", which has no state problem.
    state : CurvatureState
    """

    total: float
    gradient: np.ndarray
    terms: EnergyTerms
    bending_gradient: np.ndarray
    area_penalty_gradient: np.ndarray
    volume_penalty_gradient: np.ndarray
    area_gradient: np.ndarray
    volume_gradient: np.ndarray
    sigma: np.ndarray | None
    state: CurvatureState

    def __iter__(self):
        return iter((self.total, self.gradient))


def energy_and_gradient(mesh, kappa_b=1.0, H0=0.0, area=None, volume=None, c_A=0.0, c_V=0.0, *,
                        method: str = "regularized", smoothing: float = DEFAULT_SMOOTHING,
                        solver: str = "auto") -> EnergyGradient:
    """Objective J and its exact shape gradient dJ/dX.

    J = 2 kappa_b int (H - H0)^2 + c_A (``|S|`` - A0)^2 + c_V (``|Omega|`` - V0)^2, with the discrete
    H of ``method`` (see :func:`helfrich.mean_curvature`). The gradient is the derivative of
    exactly the number returned (up to the tolerance of the linear solves, relative 1e-10).

    Parameters
    ----------
    mesh : Mesh
    kappa_b, H0, area, volume, c_A, c_V
        As in :func:`helfrich.energy`; ``area`` and ``volume`` are the targets A0, V0.
    method, smoothing, solver
        Curvature variant and its linear solver.

    Returns
    -------
    EnergyGradient
        Unpacks as ``J, G``; G (n, 3) float64.

    Examples
    --------
    >>> import helfrich, numpy as np
    >>> J, G = helfrich.energy_and_gradient(helfrich.icosphere(3))
    >>> G.shape, bool(np.abs(G.sum(axis=0)).max() < 1e-10)
    ((642, 3), True)
    """
    kappa_b, H0, area, volume, c_A, c_V = check_parameters(kappa_b, H0, area, volume, c_A, c_V)
    st = curvature_state(mesh, method, smoothing, solver)
    terms = energy(mesh, kappa_b, H0, area, volume, c_A, c_V, state=st)
    D = face_area_derivatives(mesh.vertices, mesh.faces, st.normals)
    gW, sigma = _bending_gradient(mesh, st, kappa_b, H0, D)
    gA = area_gradient(mesh, D)
    gV = volume_gradient(mesh)
    gpA = 2.0 * c_A * (terms.area - area) * gA if area is not None and c_A > 0 else np.zeros_like(gA)
    gpV = 2.0 * c_V * (terms.volume - volume) * gV if volume is not None and c_V > 0 else np.zeros_like(gV)
    return EnergyGradient(terms.total, gW + gpA + gpV, terms, gW, gpA, gpV, gA, gV, sigma, st)


def shape_gradient(mesh, **kwargs) -> np.ndarray:
    """dJ/dX (n, 3) only; keyword arguments as :func:`energy_and_gradient`."""
    return energy_and_gradient(mesh, **kwargs).gradient

