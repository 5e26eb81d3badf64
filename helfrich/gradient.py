"""Exact shape gradient dJ/dX of the discrete energy, by the adjoint method.

Every estimator of :mod:`helfrich.estimators` gives a discrete energy W(X) and
differentiates exactly that function of the vertex positions X (n, 3), from the kernels
of :mod:`helfrich.derivatives`; the derivation is written out in ``docs/gradient.md``.
This module adds the area, volume and penalty terms and packages the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import math

from .derivatives import Scatter, add_edge_terms_by_face, face_area_derivatives, scatter_corners, scatter_faces
from .curvature import curvature_state, refined
from .energy import EnergyTerms, check_ade, check_parameters, energy
from .estimators import DEFAULT_SMOOTHING, STATE_RTOL, Adjoint, CurvatureState, Estimator
from .geometry import dihedral_angles_t, dot_t, edge_vectors_from_sides, face_normals_and_areas_t

__all__ = [
    "EnergyGradient",
    "energy_and_gradient",
    "shape_gradient",
    "area_gradient",
    "volume_gradient",
    "total_mean_curvature_gradient",
    "reduced_area_difference_gradient",
]


def area_gradient(mesh, D: np.ndarray | None = None) -> np.ndarray:
    """``d|S|/dX`` (n, 3); D (3, 3, m) from :func:`helfrich.derivatives.face_area_derivatives`
    if already at hand."""
    if D is None:
        D = face_area_derivatives(face_normals_and_areas_t(mesh.sides)[0], mesh.sides)
    return scatter_corners(mesh.topology, D)


def volume_gradient(mesh, normals: np.ndarray | None = None, areas: np.ndarray | None = None) -> np.ndarray:
    """``d|Omega|/dX`` (n, 3): (1/3) sum over the faces at each vertex of ``|T| nu_T``.

    The derivative of 1/6 sum_T x_a . (x_b x x_c) at vertex a is 1/6 sum_T x_b x x_c, and on a
    closed fan that equals 1/6 sum_T (x_b - x_a) x (x_c - x_a) (the extra terms telescope around
    the vertex), i.e. the area vectors: no cross products beyond the normals, which the caller
    usually has (``normals``, ``areas`` of the faces)."""
    if normals is None or areas is None:
        normals_t, areas = face_normals_and_areas_t(mesh.sides)
    else:
        normals_t = np.asarray(normals).T
    return scatter_faces(mesh.topology, (areas / 3.0) * normals_t)


def total_mean_curvature_gradient(mesh, state: CurvatureState | None = None) -> np.ndarray:
    """dM/dX (n, 3) of M = 1/2 sum_E theta_E ``|E|``: ``1/2 sum_E (|E| dtheta_E + theta_E d|E|)``.

    ``state`` (any estimator's, of this mesh) supplies the angles, lengths and normals."""
    topo = mesh.topology
    if state is None:
        normals_t, areas = face_normals_and_areas_t(mesh.sides)
        e = edge_vectors_from_sides(mesh.sides, topo)
        lengths = np.sqrt(dot_t(e, e))
        theta = dihedral_angles_t(normals_t, topo, e, lengths)
    else:
        normals_t, areas, theta, lengths = state.normals_t, state.areas, state.theta, state.lengths
    S = Scatter(topo)
    add_edge_terms_by_face(S, normals_t, areas, mesh.sides, topo.face_edges_t, 0.5 * theta, 0.5 * lengths)
    return S.result()


def reduced_area_difference_gradient(area: float, M: float, dA: np.ndarray, dM: np.ndarray) -> np.ndarray:
    """d(Delta a)/dX of Delta a = M / (2 sqrt(pi A)): ``(dM - M dA / (2 A)) / (2 sqrt(pi A))``."""
    return (dM - (M / (2.0 * area)) * dA) / (2.0 * math.sqrt(math.pi * area))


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
    mean_curvature_gradient : (n, 3) or None
        dM/dX of the total mean curvature (computed with the ADE term, or when asked for).
    ade_gradient : (n, 3) or None
        dW_ADE/dX (None without the ADE term).
    sigma : (n,) or None
        Adjoint (energetic conjugate of kappa: the change of W per unit change of the
        jump right-hand side b); None for "cotan", which has no state problem.
    state : CurvatureState
    adjoint : Adjoint
        All adjoint fields of the estimator (``sigma`` and, regularized, ``sigma2``).
    """

    total: float
    gradient: np.ndarray
    terms: EnergyTerms
    bending_gradient: np.ndarray
    area_penalty_gradient: np.ndarray
    volume_penalty_gradient: np.ndarray
    area_gradient: np.ndarray
    volume_gradient: np.ndarray
    state: CurvatureState
    adjoint: Adjoint
    mean_curvature_gradient: np.ndarray | None = None
    ade_gradient: np.ndarray | None = None

    @property
    def sigma(self) -> np.ndarray | None:
        return self.adjoint.sigma

    def __iter__(self):
        return iter((self.total, self.gradient))


def energy_and_gradient(mesh, kappa_b=1.0, H0=0.0, area=None, volume=None, c_A=0.0, c_V=0.0, *,
                        method: str | Estimator = "regularized", smoothing: float = DEFAULT_SMOOTHING,
                        solver: str = "auto", state: CurvatureState | None = None, ade_modulus: float = 0.0,
                        reduced_area_difference0: float | None = None,
                        mean_curvature_gradient: bool = False) -> EnergyGradient:
    """Objective J and its exact shape gradient dJ/dX.

    J = 2 kappa_b int (H - H0)^2 + W_ADE + c_A (``|S|`` - A0)^2 + c_V (``|Omega|`` - V0)^2, with
    the discrete H of ``method`` (see :func:`helfrich.mean_curvature`) and the ADE term
    W_ADE = 8 pi^2 kbar (Delta a - Delta a0)^2 when ``ade_modulus`` kbar > 0
    (:func:`helfrich.energy`). The gradient is the derivative of
    exactly the number returned (up to the tolerance of the linear solves, relative 1e-10).

    Parameters
    ----------
    mesh : Mesh
    kappa_b, H0, area, volume, c_A, c_V
        As in :func:`helfrich.energy`; ``area`` and ``volume`` are the targets A0, V0.
    method, smoothing, solver
        Curvature estimator (name or instance, see :mod:`helfrich.estimators`) and its
        linear solver.
    state : CurvatureState, optional
        An already solved state of this mesh (then method, smoothing and solver are its own).
    ade_modulus, reduced_area_difference0 : float, optional
        The ADE term's kbar and Delta a0.
    mean_curvature_gradient : bool
        Also return dM/dX (always computed with the ADE term).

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
    kbar, da0 = check_ade(ade_modulus, reduced_area_difference0)
    # the gradient is exact for the state to STATE_RTOL: a looser one (mean_curvature's) is refined
    st = (curvature_state(mesh, method, smoothing, solver, rtol=STATE_RTOL) if state is None
          else refined(mesh, state, STATE_RTOL, solver))
    terms = energy(mesh, kappa_b, H0, area, volume, c_A, c_V, state=st, ade_modulus=kbar,
                   reduced_area_difference0=da0)
    D = face_area_derivatives(st.normals_t, mesh.sides)
    gA = area_gradient(mesh, D)
    gW, adjoint = st.estimator.bending_gradient(mesh, st, kappa_b, H0, D)  # may overwrite D
    del D
    gV = volume_gradient(mesh, st.normals, st.areas)
    gpA = 2.0 * c_A * (terms.area - area) * gA if area is not None and c_A > 0 else np.zeros_like(gA)
    gpV = 2.0 * c_V * (terms.volume - volume) * gV if volume is not None and c_V > 0 else np.zeros_like(gV)
    G = gW + gpA + gpV
    gM = total_mean_curvature_gradient(mesh, st) if (mean_curvature_gradient or kbar > 0) else None
    g_ade = None
    if kbar > 0:
        dda = reduced_area_difference_gradient(terms.area, terms.total_mean_curvature, gA, gM)
        g_ade = 16.0 * math.pi**2 * kbar * (terms.reduced_area_difference - da0) * dda
        G = G + g_ade
    return EnergyGradient(terms.total, G, terms, gW, gpA, gpV, gA, gV, st, adjoint, gM, g_ade)


def shape_gradient(mesh, **kwargs) -> np.ndarray:
    """dJ/dX (n, 3) only; keyword arguments as :func:`energy_and_gradient`."""
    return energy_and_gradient(mesh, **kwargs).gradient

