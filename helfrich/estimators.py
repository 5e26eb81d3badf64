"""Mean-curvature estimators: one class per discretization, each owning its state solve,
its bending energy and the exact shape gradient of that energy.

Sign convention: H = (k1 + k2)/2 with outward normals, so H = 1/R > 0 on a sphere.

On flat triangles all curvature sits on the edges: edge E carries the signed dihedral
angle theta_E (> 0 where convex). Paired with P1 hat functions this gives the right-hand
side ``b_i = 1/4 sum_{E ni i} theta_E |E|`` (``sum b = 1/2 sum theta |E|``, Steiner's total
mean curvature). Each estimator turns b, or the mesh directly, into a nodal field ``kappa``:

:class:`Regularized` (``"regularized"``)
    ``(M + alpha K) kappa = b`` and, for the energy, a second pass
    ``(M + alpha K) kappa2 = M kappa``. The energy
    ``(kappa - H0)^T M (kappa - H0) + 2 alpha kappa2^T K kappa2`` cancels the O(alpha)
    smoothing bias of ``kappa^T M kappa`` exactly, leaving O(alpha^2), while the mesh-scale
    noise of b (which does *not* vanish under refinement on irregular meshes) is damped
    like (h^2/alpha)^2. With ``alpha = c h R0`` (``h = sqrt(|S|/m)``, ``R0 = sqrt(|S|/4 pi)``,
    ``c = smoothing``) both errors are O(h^2); see ``benchmarks/curvature_variants.py``.
:class:`Consistent` (``"consistent"``)
    ``M kappa = b``: the lowest-order lifting of the distributional shape operator of
    Neunteufel, Schöberl and Sturm.
:class:`Lumped` (``"lumped"``)
    ``kappa_i = b_i / A_i`` with barycentric A_i: the vertex dihedral (Steiner) formula.
:class:`Cotan` (``"cotan"``)
    ``H_i = n_i . (K x)_i / (2 A_i)``: the cotangent-Laplacian mean-curvature normal,
    signed with the area-weighted vertex normal n_i.

Adding an estimator means writing one class with the three methods of :class:`Estimator`
and registering it in :data:`ESTIMATORS`; energy, gradient, relaxation, the command line
and the Taylor tests pick it up from there.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

from .assembly import mass_matrix, stiffness_matrix
from .derivatives import (
    Scatter,
    add_cotangent_terms,
    add_cross_terms,
    add_jump_terms_by_face,
    add_face_area_terms,
    corner_values,
    mass_form_weights,
    stiffness_form_weights,
)
from .geometry import (
    corner_cotangents,
    dihedral_angles_t,
    dot_t,
    edge_vectors_from_sides,
    face_normals_and_areas_t,
    vertex_areas,
    vertex_normal_sums,
)
from .solvers import SPDSolver
from .validate import finite_number

__all__ = ["Estimator", "CurvatureState", "Regularized", "Consistent", "Lumped", "Cotan", "ESTIMATORS",
           "METHODS", "DEFAULT_SMOOTHING", "STATE_RTOL", "ANALYSIS_RTOL", "get_estimator", "jump_rhs",
           "smoothing_length2"]

DEFAULT_SMOOTHING = 0.1

STATE_RTOL = 1e-10
"""Relative residual of the state solves behind energies, gradients and Hessians. The energy must
be a smooth function of the vertices to this level: central differences of it over a step of
1e-6 (the Taylor tests, a user's gradient check) divide the solver's noise by the step."""

ANALYSIS_RTOL = 1e-8
"""Relative residual of the state solves behind :func:`helfrich.mean_curvature`. On the 1.3M-face
irregular icosphere it moves H by 1.2e-8 at most (its discretization error there: 7.9e-3) and
the energy by 1.3e-10 relative (3.5e-9 on a 642-vertex ellipsoid), and it takes a third less
time than ``STATE_RTOL``."""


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
    estimator : Estimator
        The estimator that solved this state (``method`` is its name).
    kappa : (n,) float64
        Nodal mean curvature H (our sign convention).
    b : (n,) jump right-hand side.  theta, lengths : (ne,) dihedral angles, edge lengths.
    areas : (m,) face areas.  normals_t : (3, m) unit face normals, component-major
    (``normals`` is the (m, 3) view of them).
    vertex_areas : (n,) barycentric areas.
    M, K : sparse (n, n) consistent mass and stiffness (None where unused).
    alpha : float
        Smoothing area of the regularized lifting (0 otherwise).
    smoothing : float
        Its dimensionless c (0 otherwise).
    kappa2 : (n,) float64 or None
        Second smoothing pass (regularized only).
    solver : SPDSolver or None
        Factorization of the state matrix, reused by the adjoint.
    vertex_normals, vertex_normal_sums : (n, 3) or None
        Unit and unnormalized area-weighted vertex normals (cotan only).
    cot : (m, 3) or None
        Corner cotangents (where K is assembled; the gradient reuses them).
    rtol : float
        Relative residual the state's linear solves met: 0 where there is no iterative solve
        (lumped, cotan, a direct factorization).
    """

    estimator: "Estimator"
    kappa: np.ndarray
    b: np.ndarray
    theta: np.ndarray
    lengths: np.ndarray
    areas: np.ndarray
    normals_t: np.ndarray
    vertex_areas: np.ndarray
    M: sp.csr_matrix | None = None
    K: sp.csr_matrix | None = None
    alpha: float = 0.0
    smoothing: float = 0.0
    kappa2: np.ndarray | None = None
    solver: SPDSolver | None = None
    vertex_normals: np.ndarray | None = None
    vertex_normal_sums: np.ndarray | None = None
    cot: np.ndarray | None = None
    rtol: float = 0.0

    @property
    def normals(self) -> np.ndarray:
        """(m, 3) unit face normals (a view of ``normals_t``)."""
        return self.normals_t.T

    @property
    def total_mean_curvature(self) -> float:
        """M = int H dA = 1/2 sum_E theta_E ``|E|`` (Steiner), the same for every estimator."""
        return float(0.5 * np.dot(self.theta, self.lengths))

    @property
    def method(self) -> str:
        return self.estimator.name

    @property
    def total_area(self) -> float:
        return float(self.areas.sum())


@dataclass(frozen=True)
class Adjoint:
    """Adjoint fields of one gradient evaluation: ``sigma`` (n,) is the energetic conjugate of
    kappa (dW = sigma . db + explicit terms); ``sigma2`` (n,) that of the second smoothing
    pass (regularized only). Both None for estimators without a state problem (cotan)."""

    sigma: np.ndarray | None = None
    sigma2: np.ndarray | None = None


@runtime_checkable
class Estimator(Protocol):
    """What the energy, the gradient and the optimizer need from a curvature estimator."""

    name: str

    def state(self, mesh, solver: str = "auto", rtol: float = STATE_RTOL,
              start: CurvatureState | None = None) -> CurvatureState:
        """Solve the state problem on ``mesh`` to relative residual ``rtol``. ``start``, a state
        of the same mesh and estimator solved to a looser tolerance, is refined: its geometry
        and matrices are reused and its fields are the warm starts (a new state is returned)."""

    def bending(self, st: CurvatureState, kappa_b: float, H0: float) -> float:
        """W = 2 kappa_b int (H - H0)^2 of the discrete field held by ``st``."""

    def bending_gradient(self, mesh, st: CurvatureState, kappa_b: float, H0: float,
                         D: np.ndarray) -> tuple[np.ndarray, Adjoint]:
        """dW/dX (n, 3) and the adjoint fields; D (3, 3, m) face-area derivatives
        (:func:`helfrich.derivatives.face_area_derivatives`), which the estimator may overwrite:
        the caller's last use of them (scaling them in place saves the largest temporary of the
        gradient, three (3, m) arrays)."""


def _geometry(estimator, mesh) -> CurvatureState:
    """The quantities every estimator shares: normals, areas, dihedral angles, b."""
    V, topo = mesh.vertices, mesh.topology
    F, sides = topo.faces, mesh.sides
    normals_t, areas = face_normals_and_areas_t(sides)
    e = edge_vectors_from_sides(sides, topo)
    lengths = np.sqrt(dot_t(e, e))
    theta = dihedral_angles_t(normals_t, topo, e, lengths)
    b = jump_rhs(theta, lengths, topo.edges, topo.n_vertices)
    return CurvatureState(estimator, None, b, theta, lengths, areas, normals_t, vertex_areas(V, F, areas))


def _tightened(start: CurvatureState, rtol: float) -> CurvatureState:
    """A copy of ``start`` (sharing its geometry and matrices) whose solver iterates to ``rtol``."""
    solver = start.solver.with_rtol(rtol)
    return replace(start, solver=solver, rtol=solver.achieved_rtol)


def _vertex_area_bending(st: CurvatureState, kappa_b: float, H0: float) -> float:
    """W = 2 kappa_b sum_i A_i (kappa_i - H0)^2 with barycentric A_i (the nodal estimators)."""
    k = st.kappa - H0
    return float(2.0 * kappa_b * (k @ (st.vertex_areas * k)))


def _jump_terms(mesh, st: CurvatureState, S: Scatter, D, w_face, sigma) -> np.ndarray:
    """Add the face-area terms and sigma^T db, then scatter: the tail of every lifted gradient.

    sigma^T db = sum_E 1/4 (sigma_i + sigma_j) (theta d|E| + |E| dtheta)."""
    topo = mesh.topology
    add_face_area_terms(S, D, w_face, overwrite=True)
    add_jump_terms_by_face(S, st.normals_t, st.areas, mesh.sides, topo.face_edges_t, topo.corner_vertices, sigma,
                           st.theta)
    return S.result()


class Lumped:
    """Vertex dihedral (Steiner) formula ``kappa_i = b_i / A_i``; W = 2 kappa_b sum_i A_i (kappa_i - H0)^2.

    Coercive: mesh-scale wrinkles raise its energy, which makes it the default for relaxation."""

    name = "lumped"

    def state(self, mesh, solver: str = "auto", rtol: float = STATE_RTOL, start=None) -> CurvatureState:
        if start is not None:
            return start  # exact: nothing to refine
        st = _geometry(self, mesh)
        st.kappa = st.b / st.vertex_areas
        return st

    def bending(self, st, kappa_b, H0):
        return _vertex_area_bending(st, kappa_b, H0)

    def bending_gradient(self, mesh, st, kappa_b, H0, D):
        sigma = 4.0 * kappa_b * (st.kappa - H0)
        beta = corner_values(mesh.topology, 2.0 * kappa_b * (H0**2 - st.kappa**2))  # weight of dA_i
        w_face = (beta[0] + beta[1] + beta[2]) / 3.0
        del beta  # not held through the scatter below
        return _jump_terms(mesh, st, Scatter(mesh.topology), D, w_face, sigma), Adjoint(sigma)

    def __repr__(self):
        return "Lumped()"


class Consistent:
    """Lowest-order lifting ``M kappa = b`` (consistent P1 mass matrix)."""

    name = "consistent"

    def state(self, mesh, solver: str = "auto", rtol: float = STATE_RTOL, start=None) -> CurvatureState:
        if start is not None:
            st = _tightened(start, rtol)
            st.kappa = st.solver.solve(st.b, x0=start.kappa)
            return st
        st = _geometry(self, mesh)
        st.M = mass_matrix(mesh.vertices, mesh.topology, st.areas)
        st.solver = SPDSolver(st.M, solver, rtol=rtol, reordering=mesh.topology.cg_reordering)
        st.rtol = st.solver.achieved_rtol
        st.kappa = st.solver.solve(st.b, x0=st.b / st.vertex_areas)
        return st

    def bending(self, st, kappa_b, H0):
        k = st.kappa - H0
        return float(2.0 * kappa_b * (k @ (st.M @ k)))

    def bending_gradient(self, mesh, st, kappa_b, H0, D):
        km = st.kappa - H0
        sigma = 4.0 * kappa_b * km
        kmc, sc, kc = (corner_values(mesh.topology, u) for u in (km, sigma, st.kappa))
        w_face = mass_form_weights([(2.0 * kappa_b, kmc, kmc), (-1.0, sc, kc)])
        return _jump_terms(mesh, st, Scatter(mesh.topology), D, w_face, sigma), Adjoint(sigma)

    def __repr__(self):
        return "Consistent()"


class Regularized:
    """Regularized lifting ``(M + alpha K) kappa = b`` with the bias-cancelling second pass;
    ``alpha = smoothing * h * R0``. Accurate on irregular meshes (the default for evaluation)."""

    name = "regularized"

    def __init__(self, smoothing: float = DEFAULT_SMOOTHING):
        self.smoothing = finite_number("smoothing", smoothing, positive=True)

    def state(self, mesh, solver: str = "auto", rtol: float = STATE_RTOL, start=None) -> CurvatureState:
        if start is not None:
            st = _tightened(start, rtol)
            st.kappa = st.solver.solve(st.b, x0=start.kappa)
            st.kappa2 = st.solver.solve(st.M @ st.kappa, x0=start.kappa2)
            return st
        V, topo = mesh.vertices, mesh.topology
        st = _geometry(self, mesh)
        st.smoothing = self.smoothing
        st.M = mass_matrix(V, topo, st.areas)
        st.cot = corner_cotangents(V, topo.faces, st.areas, mesh.sides)
        st.K = stiffness_matrix(V, topo, st.areas, cot=st.cot)
        st.alpha = smoothing_length2(st.total_area, topo.n_faces, self.smoothing)
        # M and K share the topology's pattern: add their value arrays, no sparse addition
        A = sp.csr_matrix((st.M.data + st.alpha * st.K.data, st.M.indices, st.M.indptr), shape=st.M.shape)
        st.solver = SPDSolver(A, solver, rtol=rtol, reordering=topo.cg_reordering)
        st.rtol = st.solver.achieved_rtol
        # warm starts: the lumped estimate for kappa, kappa itself for its smoothed copy
        st.kappa = st.solver.solve(st.b, x0=st.b / st.vertex_areas)
        st.kappa2 = st.solver.solve(st.M @ st.kappa, x0=st.kappa)
        return st

    def bending(self, st, kappa_b, H0):
        k = st.kappa - H0
        q = k @ (st.M @ k) + 2.0 * st.alpha * (st.kappa2 @ (st.K @ st.kappa2))
        return float(2.0 * kappa_b * q)

    def bending_gradient(self, mesh, st, kappa_b, H0, D):
        V, F = mesh.vertices, mesh.faces
        k1, k2, a = st.kappa, st.kappa2, st.alpha
        M, K = st.M, st.K
        S = Scatter(mesh.topology)
        Kk2 = K @ k2
        # adjoints share the state factorization. sigma is warm-started from its smooth limit
        # 4 kappa_b (k2 - H0) + sigma2, sigma2 from 0 (an extrapolated guess 8 kappa_b (k1 - k2)
        # measured slower). They enter only the gradient, which nothing differences (the
        # Hessian's products solve directly), so CG may iterate in single precision
        sigma2 = st.solver.solve(8.0 * kappa_b * a * Kk2, smooth=False)
        sigma = st.solver.solve(M @ (4.0 * kappa_b * (k1 - H0) + sigma2), x0=4.0 * kappa_b * (k2 - H0) + sigma2,
                                smooth=False)
        # the four fields at the face corners, each a contiguous (3, m) gather shared by both forms
        c1, c2, cs, cs2 = (corner_values(mesh.topology, u) for u in (k1, k2, sigma, sigma2))
        cm = c1 - H0
        w_face = mass_form_weights([(2.0 * kappa_b, cm, cm), (-1.0, cs, c1), (1.0, cs2, c1), (-1.0, cs2, c2)])
        w_corner = stiffness_form_weights([(4.0 * kappa_b * a, c2, c2), (-a, cs, c1), (-a, cs2, c2)], F.shape[0])
        w_face = w_face + add_cotangent_terms(S, st.areas, st.cot, w_corner, mesh.sides)
        # alpha = c |S| / sqrt(4 pi m): d alpha = alpha / |S| d|S|
        c_alpha = 4.0 * kappa_b * (k2 @ Kk2) - sigma @ (K @ k1) - sigma2 @ Kk2
        w_face = w_face + c_alpha * a / st.total_area
        return _jump_terms(mesh, st, S, D, w_face, sigma), Adjoint(sigma, sigma2)

    def __repr__(self):
        return f"Regularized(smoothing={self.smoothing!r})"


class Cotan:
    """Cotangent-Laplacian mean-curvature normal ``H_i = n_i . (K x)_i / (2 A_i)``; no state problem."""

    name = "cotan"

    def state(self, mesh, solver: str = "auto", rtol: float = STATE_RTOL, start=None) -> CurvatureState:
        if start is not None:
            return start  # no solve: nothing to refine
        V, topo = mesh.vertices, mesh.topology
        st = _geometry(self, mesh)
        st.cot = corner_cotangents(V, topo.faces, st.areas, mesh.sides)
        st.K = stiffness_matrix(V, topo, st.areas, cot=st.cot)
        N = vertex_normal_sums(V, topo.faces)
        st.vertex_normal_sums, st.vertex_normals = N, N / np.linalg.norm(N, axis=1)[:, None]
        st.kappa = np.einsum("ij,ij->i", st.K @ V, st.vertex_normals) / (2.0 * st.vertex_areas)
        return st

    def bending(self, st, kappa_b, H0):
        return _vertex_area_bending(st, kappa_b, H0)

    def bending_gradient(self, mesh, st, kappa_b, H0, D):
        """W = 2 kappa_b sum_i A_i (H_i - H0)^2, H_i = n_i . (K X)_i / (2 A_i), ``n_i = N_i / |N_i|``."""
        V, F = mesh.vertices, mesh.faces
        H, K, nv = st.kappa, st.K, st.vertex_normals
        KX = K @ V
        w = 2.0 * kappa_b * (H - H0)  # dW = sum w [dn.(KX) + n.(dK X) + n.(K dX)] + area terms
        S = Scatter(mesh.topology)
        p = w[:, None] * nv
        S.vertex += K @ p  # sum_i p_i . (K dX)_i
        tp = mesh.topology
        w_corner = stiffness_form_weights([(1.0, corner_values(tp, p), corner_values(tp, V))], F.shape[0])
        w_area = add_cotangent_terms(S, st.areas, st.cot, w_corner, mesh.sides)
        # n_i = N_i / |N_i|, N_i = sum_T c_T: dn_i = (I - n n^T) dN_i / |N_i|
        Nn = np.linalg.norm(st.vertex_normal_sums, axis=1)
        q = w[:, None] * (KX - np.einsum("ij,ij->i", nv, KX)[:, None] * nv) / Nn[:, None]
        add_cross_terms(S, mesh.sides, np.ascontiguousarray(q[F].sum(1).T))
        # A_i terms: 2 kappa_b (H - H0)^2 dA_i - 2 kappa_b 2 (H - H0) H dA_i
        beta = 2.0 * kappa_b * (H - H0) ** 2 - 2.0 * w * H
        add_face_area_terms(S, D, w_area + beta[F].sum(1) / 3.0)
        return S.result(), Adjoint()

    def __repr__(self):
        return "Cotan()"


ESTIMATORS = {"regularized": Regularized, "consistent": Consistent, "lumped": Lumped, "cotan": Cotan}
"""Name -> estimator class: the one place a method name is turned into an object."""

METHODS = tuple(ESTIMATORS)


def get_estimator(method="regularized", smoothing: float = DEFAULT_SMOOTHING) -> Estimator:
    """The estimator for ``method``: a name of :data:`ESTIMATORS` or an :class:`Estimator`
    instance (returned as is). ``smoothing`` configures :class:`Regularized` only.

    Examples
    --------
    >>> from helfrich.estimators import get_estimator
    >>> get_estimator("regularized", smoothing=0.2)
    Regularized(smoothing=0.2)
    """
    if isinstance(method, str):
        if method not in ESTIMATORS:
            raise ValueError(f"unknown curvature method {method!r}; choose one of {', '.join(METHODS)}")
        cls = ESTIMATORS[method]
        return cls(smoothing) if cls is Regularized else cls()
    if isinstance(method, Estimator):
        return method
    raise ValueError(f"method must be one of {', '.join(METHODS)} or an Estimator, got {method!r}")
