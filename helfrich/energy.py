"""Canham-Helfrich-Evans energy of the discrete curvature field, with the area-difference
elasticity term and area and volume penalties.

    W = 2 kappa_b int (H - H0)^2 dA              (bending; e = W / (8 pi kappa_b))
    W_ADE = (2 pi kbar / A) (M - M0)^2 = 8 pi^2 kbar (Delta a - Delta a0)^2
    J = W + W_ADE + c_A (``|S|`` - A0)^2 + c_V (``|Omega|`` - V0)^2

M = int H dA = 1/2 sum_E theta_E ``|E|`` is the total mean curvature of the polyhedron and
Delta a = M / (4 pi R0), R0 = sqrt(A / 4 pi), the reduced area difference (1 for a sphere).
W_ADE is Miao et al.'s (kbar pi / (2 A d^2)) (Delta A - Delta A0)^2 with Delta A = 2 d M; it is
absent unless the ADE modulus kbar > 0.

H0 is in the same sign convention as H (H0 > 0 favours sphere-like bending); Seifert's
reduced spontaneous curvature is c0 = 2 H0 R0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


from .curvature import curvature_state
from .estimators import DEFAULT_SMOOTHING, CurvatureState
from .geometry import enclosed_volume, max_volume, reduced_area_difference, reduced_volume
from .validate import finite_number

__all__ = ["EnergyTerms", "energy", "bending_energy", "bending_from_state", "ade_energy", "check_parameters",
           "check_ade"]


@dataclass(frozen=True)
class EnergyTerms:
    """All terms of the objective for one mesh (floats).

    ``total = bending + ade + area_penalty + volume_penalty``; ``e = bending / (8 pi kappa_b)``
    (the ADE term is not in ``e``). ``area_error`` and ``volume_error`` are relative to their
    targets (0 without one). ``total_mean_curvature`` M (length) and
    ``reduced_area_difference`` Delta a are reported in every model.
    """

    total: float
    bending: float
    area_penalty: float
    volume_penalty: float
    e: float
    area: float
    volume: float
    reduced_volume: float
    area_error: float
    volume_error: float
    kappa_b: float
    H0: float
    method: str
    total_mean_curvature: float = math.nan
    reduced_area_difference: float = math.nan
    ade: float = 0.0
    ade_modulus: float = 0.0
    reduced_area_difference0: float | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def check_parameters(kappa_b=1.0, H0=0.0, area=None, volume=None, c_A=0.0, c_V=0.0):
    """Validate the physical parameters; returns them as floats (targets may be None).

    Raises ``ValueError`` naming the bad parameter.
    """
    kappa_b = finite_number("kappa_b (bending modulus)", kappa_b, positive=True)
    H0 = finite_number("H0 (spontaneous mean curvature)", H0)
    c_A = finite_number("c_A (area penalty)", c_A, nonnegative=True)
    c_V = finite_number("c_V (volume penalty)", c_V, nonnegative=True)
    if area is not None:
        area = finite_number("area (target A0)", area, positive=True)
    if volume is not None:
        volume = finite_number("volume (target V0)", volume, positive=True)
    if c_A > 0 and area is None:
        raise ValueError("c_A > 0 needs a target area (area=A0)")
    if c_V > 0 and volume is None:
        raise ValueError("c_V > 0 needs a target volume (volume=V0)")
    if area is not None and volume is not None and volume > max_volume(area) * (1 + 1e-12):
        raise ValueError(
            f"no closed surface of area {area:g} encloses volume {volume:g}: the sphere bound is "
            f"V0 <= A0^(3/2) / (6 sqrt(pi)) = {max_volume(area):g} (reduced volume "
            f"{reduced_volume(area, volume):.6g} > 1)"
        )
    return kappa_b, H0, area, volume, c_A, c_V


def check_ade(ade_modulus=0.0, reduced_area_difference0=None):
    """Validate the ADE parameters kbar (>= 0, energy units) and Delta a0; returns them as floats.

    A modulus > 0 needs Delta a0, and Delta a0 is meaningless without one."""
    kbar = finite_number("ade_modulus (ADE modulus kbar)", ade_modulus, nonnegative=True)
    if reduced_area_difference0 is None:
        if kbar > 0:
            raise ValueError("ade_modulus > 0 needs the preferred reduced area difference reduced_area_difference0 "
                             "(Delta a0; 1 is a sphere's)")
        return kbar, None
    da0 = finite_number("reduced_area_difference0 (Delta a0)", reduced_area_difference0)
    if kbar == 0:
        raise ValueError("reduced_area_difference0 has no effect without ade_modulus > 0 (the ADE modulus kbar)")
    return kbar, da0


def ade_energy(area: float, M: float, ade_modulus: float, reduced_area_difference0: float) -> float:
    """W_ADE = 8 pi^2 kbar (Delta a - Delta a0)^2 = (2 pi kbar / A) (M - M0)^2, M0 = 4 pi R0 Delta a0."""
    if ade_modulus == 0:
        return 0.0
    return 8.0 * math.pi**2 * ade_modulus * (reduced_area_difference(area, M) - reduced_area_difference0) ** 2


def bending_from_state(st: CurvatureState, kappa_b: float = 1.0, H0: float = 0.0) -> float:
    """W = 2 kappa_b int (H - H0)^2 of the discrete field held by ``st`` (its estimator's energy)."""
    return st.estimator.bending(st, kappa_b, H0)


def energy(mesh, kappa_b=1.0, H0=0.0, area=None, volume=None, c_A=0.0, c_V=0.0, *,
           method: str = "regularized", smoothing: float = DEFAULT_SMOOTHING,
           state: CurvatureState | None = None, ade_modulus: float = 0.0,
           reduced_area_difference0: float | None = None) -> EnergyTerms:
    """Every term of J for ``mesh`` in one call.

    Parameters
    ----------
    mesh : Mesh
    kappa_b : float
        Bending modulus (> 0), in energy units.
    H0 : float
        Spontaneous mean curvature (1/length), sign convention of H.
    area, volume : float, optional
        Targets A0, V0 of the penalties (needed when c_A, c_V > 0).
    c_A, c_V : float
        Penalty stiffnesses (>= 0).
    method, smoothing
        Curvature estimator (name or :class:`helfrich.estimators.Estimator`), see
        :mod:`helfrich.estimators`.
    state : CurvatureState, optional
        Reuse an already solved state of the same mesh and method.
    ade_modulus, reduced_area_difference0 : float, optional
        ADE modulus kbar (>= 0, energy units) and preferred reduced area difference Delta a0
        of the term W_ADE (see the module docstring); off by default.

    Examples
    --------
    >>> import helfrich
    >>> t = helfrich.energy(helfrich.icosphere(4), H0=0.5)
    >>> bool(abs(t.e - 0.25) < 2e-3)  # sphere: (1 - H0 R)^2 = 0.25, to the mesh's accuracy
    True
    """
    kappa_b, H0, area, volume, c_A, c_V = check_parameters(kappa_b, H0, area, volume, c_A, c_V)
    kbar, da0 = check_ade(ade_modulus, reduced_area_difference0)
    st = state if state is not None else curvature_state(mesh, method, smoothing)
    W = bending_from_state(st, kappa_b, H0)
    A = st.total_area
    M = st.total_mean_curvature
    Vol = enclosed_volume(mesh.vertices, mesh.faces, mesh.topology.corner_vertices, normals_t=st.normals_t,
                          areas=st.areas)
    pA = c_A * (A - area) ** 2 if area is not None else 0.0
    pV = c_V * (Vol - volume) ** 2 if volume is not None else 0.0
    W_ade = ade_energy(A, M, kbar, da0)
    return EnergyTerms(
        total=W + W_ade + pA + pV,
        bending=W,
        area_penalty=pA,
        volume_penalty=pV,
        e=W / (8.0 * math.pi * kappa_b),
        area=A,
        volume=Vol,
        reduced_volume=reduced_volume(A, Vol),
        area_error=(A - area) / area if area is not None else 0.0,
        volume_error=(Vol - volume) / volume if volume is not None else 0.0,
        kappa_b=kappa_b,
        H0=H0,
        method=st.method,
        total_mean_curvature=M,
        reduced_area_difference=reduced_area_difference(A, M),
        ade=W_ade,
        ade_modulus=kbar,
        reduced_area_difference0=da0,
    )


def bending_energy(mesh, kappa_b=1.0, H0=0.0, *, method: str = "regularized",
                   smoothing: float = DEFAULT_SMOOTHING) -> float:
    """Bending energy W = 2 kappa_b int (H - H0)^2 dA of ``mesh`` (float). The curvature state
    is shared with :func:`helfrich.mean_curvature` on the same mesh (solved once).

    Examples
    --------
    >>> import helfrich, math
    >>> W = helfrich.bending_energy(helfrich.icosphere(5))
    >>> bool(abs(W / (8 * math.pi) - 1) < 2e-4)
    True
    """
    kappa_b, H0, *_ = check_parameters(kappa_b, H0)
    return bending_from_state(curvature_state(mesh, method, smoothing), kappa_b, H0)
