"""P1 finite-element matrices on flat triangles.

Local (m, 3, 3) blocks are scattered with one ``np.bincount`` into the CSR pattern that
:class:`helfrich.mesh.Topology` computes once per connectivity, so moving vertices only
refreshes values.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .geometry import corner_cotangents, face_areas, vertex_areas

__all__ = ["local_mass", "local_stiffness", "mass_matrix", "lumped_mass", "stiffness_matrix"]

_MASS_REF = (np.ones((3, 3)) + np.eye(3)) / 12.0  # consistent P1 mass on a unit-area triangle


def local_mass(areas: np.ndarray) -> np.ndarray:
    """Consistent P1 mass blocks ``|T|``/12 [[2,1,1],[1,2,1],[1,1,2]]: (m, 3, 3)."""
    return areas[:, None, None] * _MASS_REF


def local_stiffness(cot: np.ndarray) -> np.ndarray:
    """P1 stiffness blocks from corner cotangents (m, 3): (m, 3, 3).

    The entry between corners a and b is -cot(c)/2 with c the third corner; rows sum to 0.
    """
    m = cot.shape[0]
    K = np.empty((m, 3, 3))
    for k in range(3):  # corner k is opposite the local edge ((k+1)%3, (k+2)%3)
        a, b = (k + 1) % 3, (k + 2) % 3
        K[:, a, b] = K[:, b, a] = -0.5 * cot[:, k]
    for k in range(3):
        K[:, k, k] = 0.0
        K[:, k, k] = -(K[:, k, (k + 1) % 3] + K[:, k, (k + 2) % 3])
    return K


def mass_matrix(V: np.ndarray, topo, areas: np.ndarray | None = None) -> sp.csr_matrix:
    """Consistent P1 mass matrix (n, n), symmetric positive definite.

    Assembled edge by edge (the same values, in the same order of summation, as scattering
    :func:`local_mass` blocks, without their 9 m entries): M_ij = (|T_L| + |T_R|) / 12 on every
    edge and M_ii = sum over the faces at i of |T| / 6."""
    if areas is None:
        areas = face_areas(V, topo.faces)
    off = areas * _MASS_REF[0, 1]
    ef = topo.edge_faces
    diag = np.bincount(topo.faces.ravel(), weights=np.repeat(areas * _MASS_REF[0, 0], 3), minlength=topo.n_vertices)
    return topo.pattern.from_edge_values(off[ef[:, 0]] + off[ef[:, 1]], diag)


def lumped_mass(V: np.ndarray, topo, areas: np.ndarray | None = None) -> np.ndarray:
    """Row-sum lumped mass: barycentric vertex areas (n,)."""
    return vertex_areas(V, topo.faces, areas)


def stiffness_matrix(V: np.ndarray, topo, areas: np.ndarray | None = None, cot: np.ndarray | None = None
                     ) -> sp.csr_matrix:
    """P1 stiffness (cotangent Laplacian) K_ij = int grad phi_i . grad phi_j, (n, n), PSD,
    K @ 1 = 0.

    Assembled edge by edge, as :func:`mass_matrix`: K_ij = -(cot of the two corners opposite
    the edge) / 2, and K_ii the sum over the faces at i of minus the face's two off-diagonal
    entries of row i (the values and summation order of :func:`local_stiffness` blocks).
    ``cot`` (m, 3): the corner cotangents, if already at hand."""
    if cot is None:
        cot = corner_cotangents(V, topo.faces, areas)
    c = -0.5 * cot  # (m, 3): the entry between the two corners other than k
    corners = topo.edge_corners
    flat = c.ravel()
    diag = -(np.take(c, [2, 0, 1], axis=1) + np.take(c, [1, 2, 0], axis=1))  # row k: entries (k, k + 1), (k, k + 2)
    diag = np.bincount(topo.faces.ravel(), weights=diag.ravel(), minlength=topo.n_vertices)
    return topo.pattern.from_edge_values(flat[corners[:, 0]] + flat[corners[:, 1]], diag)
