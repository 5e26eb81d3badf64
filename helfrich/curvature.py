"""Mean curvature of closed triangle meshes: the lifted distributional curvature
(state problem) and classical baselines.

Sign convention: H = (k1 + k2)/2 with outward normals, so H = 1/R > 0 on a sphere.

On flat triangles all curvature sits on the edges: edge E carries the signed dihedral
angle theta_E (> 0 where convex). Paired with P1 hat functions this gives the
right-hand side ``b_i = 1/4 sum_{E ni i} theta_E |E|`` (``sum b = 1/2 sum theta |E|``,
Steiner's total mean curvature). A P1 field ``kappa`` is obtained from b:

``"regularized"`` (default)
    ``(M + alpha K) kappa = b`` and, for the energy, a second pass
    ``(M + alpha K) kappa2 = M kappa``. The energy
    ``(kappa - H0)^T M (kappa - H0) + 2 alpha kappa2^T K kappa2`` cancels the O(alpha)
    smoothing bias of ``kappa^T M kappa`` exactly, leaving O(alpha^2), while the mesh-scale
    noise of b (which does *not* vanish under refinement on irregular meshes) is damped
    like (h^2/alpha)^2. With ``alpha = c h R0`` (``h = sqrt(|S|/m)``, ``R0 = sqrt(|S|/4 pi)``,
    ``c = smoothing``) both errors are O(h^2); see ``benchmarks/curvature_variants.py``.
``"consistent"``
    ``M kappa = b`` (the seed's lowest-order lifting).
``"lumped"``
    ``kappa_i = b_i / A_i`` with barycentric A_i: the vertex dihedral (Steiner) formula.
``"cotan"``
    ``H_i = n_i . (K x)_i / (2 A_i)``: the cotangent-Laplacian mean-curvature normal,
    signed with the area-weighted vertex normal n_i.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .assembly import mass_matrix, stiffness_matrix
from .geometry import dihedral_angles, edge_lengths, face_normals_and_areas, vertex_areas, vertex_normal_sums
from .solvers import SPDSolver

__all__ = ["METHODS", "DEFAULT_SMOOTHING", "CurvatureState", "curvature_state", "mean_curvature", "jump_rhs"]

METHODS = ("regularized", "consistent", "lumped", "cotan")
DEFAULT_SMOOTHING = 0.1


def jump_rhs(theta: np.ndarray, lengths: np.ndarray, edges: np.ndarray, n: int) -> np.ndarray:
    """b_i = 1/4 sum over edges E at i of theta_E ``|E|``: (n,)."""
    w = 0.25 * theta * lengths
    return np.bincount(edges.ravel(), weights=np.repeat(w, 2), minlength=n)


def smoothing_length2(area: float, n_faces: int, smoothing: float) -> float:
    """alpha = c h R0 = c ``|S|`` / sqrt(4 pi m), an area (length^2), so energies stay scale invariant."""
    return smoothing * area / np.sqrt(4.0 * np.pi * n_faces)


@dataclass
class CurvatureState:
    """Everything the energy and its shape gradient need from one geometry.

    Attributes
    ----------
    method : str
    kappa : (n,) float64
        Nodal mean curvature H (our sign convention).
    kappa2 : (n,) float64 or None
        Second smoothing pass (``"regularized"`` only).
    b : (n,) jump right-hand side.  theta, lengths : (ne,) dihedral angles, edge lengths.
    areas : (m,) face areas.  normals : (m, 3) unit face normals.
    vertex_areas : (n,) barycentric areas.
    M, K : sparse (n, n) consistent mass and stiffness (None where unused).
    alpha : float
        Smoothing area of the regularized lifting (0 otherwise).
    solver : SPDSolver or None
        Factorization of the state matrix, reused by the adjoint.
    """

    method: str
    kappa: np.ndarray
    b: np.ndarray
    theta: np.ndarray
    lengths: np.ndarray
    areas: np.ndarray
    normals: np.ndarray
    vertex_areas: np.ndarray
    M: sp.csr_matrix | None = None
    K: sp.csr_matrix | None = None
    alpha: float = 0.0
    smoothing: float = 0.0
    kappa2: np.ndarray | None = None
    solver: SPDSolver | None = None
    extra: dict = field(default_factory=dict)

    @property
    def total_area(self) -> float:
        return float(self.areas.sum())


def _check_method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"unknown curvature method {method!r}; choose one of {', '.join(METHODS)}")
    return method


def curvature_state(mesh, method: str = "regularized", smoothing: float = DEFAULT_SMOOTHING,
                    solver: str = "auto") -> CurvatureState:
    """Solve the state problem of ``method`` on ``mesh``.

    Parameters
    ----------
    mesh : Mesh
    method : {"regularized", "consistent", "lumped", "cotan"}
    smoothing : float
        Dimensionless c of ``alpha = c h R0`` ("regularized" only), > 0.
    solver : {"auto", "direct", "cg"}
        Linear solver for the state (and adjoint) problems.
    """
    _check_method(method)
    V, topo = mesh.vertices, mesh.topology
    F = topo.faces
    normals, areas = face_normals_and_areas(V, F)
    theta = dihedral_angles(V, topo, normals)
    lengths = edge_lengths(V, topo.edges)
    b = jump_rhs(theta, lengths, topo.edges, topo.n_vertices)
    A_v = vertex_areas(V, F, areas)
    st = CurvatureState(method, None, b, theta, lengths, areas, normals, A_v)
    if method == "lumped":
        st.kappa = b / A_v
    elif method == "cotan":
        st.K = stiffness_matrix(V, topo, areas)
        N = vertex_normal_sums(V, F)
        n_v = N / np.linalg.norm(N, axis=1)[:, None]
        st.extra["vertex_normals"], st.extra["vertex_normal_sums"] = n_v, N
        st.kappa = np.einsum("ij,ij->i", st.K @ V, n_v) / (2.0 * A_v)
    elif method == "consistent":
        st.M = mass_matrix(V, topo, areas)
        st.solver = SPDSolver(st.M, solver)
        st.kappa = st.solver.solve(b, x0=b / A_v)
    else:
        if not smoothing > 0:
            raise ValueError(f"smoothing must be > 0 for the regularized lifting, got {smoothing!r}")
        st.smoothing = float(smoothing)
        st.M = mass_matrix(V, topo, areas)
        st.K = stiffness_matrix(V, topo, areas)
        st.alpha = smoothing_length2(st.total_area, topo.n_faces, smoothing)
        # M and K share the topology's pattern: add their value arrays, no sparse addition
        A = sp.csr_matrix((st.M.data + st.alpha * st.K.data, st.M.indices, st.M.indptr), shape=st.M.shape)
        st.solver = SPDSolver(A, solver)
        # warm starts: the lumped estimate for kappa, kappa itself for its smoothed copy
        st.kappa = st.solver.solve(b, x0=b / A_v)
        st.kappa2 = st.solver.solve(st.M @ st.kappa, x0=st.kappa)
    return st


def mean_curvature(mesh, method: str = "regularized", smoothing: float = DEFAULT_SMOOTHING) -> np.ndarray:
    """Nodal mean curvature H = (k1 + k2)/2 (n,), positive on an outward sphere (H = 1/R).

    Parameters
    ----------
    mesh : Mesh
        Closed, outward-oriented.
    method : {"regularized", "consistent", "lumped", "cotan"}
        See the module docstring. The default stays accurate on irregular meshes.
    smoothing : float
        Dimensionless smoothing of the regularized lifting.

    Examples
    --------
    >>> import helfrich
    >>> H = helfrich.mean_curvature(helfrich.icosphere(4, radius=2.0))
    >>> bool(abs(H.mean() - 0.5) < 1e-3)
    True
    """
    return curvature_state(mesh, method, smoothing).kappa
