"""Canham-Helfrich-Evans energy of the discrete curvature field, with area and volume
penalties.

    W = 2 kappa_b int (H - H0)^2 dA              (bending; e = W / (8 pi kappa_b))
    J = W + c_A (``|S|`` - A0)^2 + c_V (``|Omega|`` - V0)^2

H0 is in the same sign convention as H (H0 > 0 favours sphere-like bending); Seifert's
reduced spontaneous curvature is c0 = 2 H0 R0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


from .estimators import DEFAULT_SMOOTHING, CurvatureState, get_estimator
from .geometry import enclosed_volume, max_volume, reduced_volume
from .validate import finite_number

__all__ = ["EnergyTerms", "energy", "bending_energy", "bending_from_state", "check_parameters"]


@dataclass(frozen=True)
class EnergyTerms:
    """All terms of the objective for one mesh (floats).

    ``total = bending + area_penalty + volume_penalty``; ``e = bending / (8 pi kappa_b)``.
    ``area_error`` and ``volume_error`` are relative to their targets (0 without one).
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


def bending_from_state(st: CurvatureState, kappa_b: float = 1.0, H0: float = 0.0) -> float:
    """W = 2 kappa_b int (H - H0)^2 of the discrete field held by ``st`` (its estimator's energy)."""
    return st.estimator.bending(st, kappa_b, H0)


def energy(mesh, kappa_b=1.0, H0=0.0, area=None, volume=None, c_A=0.0, c_V=0.0, *,
           method: str = "regularized", smoothing: float = DEFAULT_SMOOTHING,
           state: CurvatureState | None = None) -> EnergyTerms:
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

    Examples
    --------
    >>> import helfrich
    >>> t = helfrich.energy(helfrich.icosphere(4), H0=0.5)
    >>> bool(abs(t.e - 0.25) < 2e-3)  # sphere: (1 - H0 R)^2 = 0.25, to the mesh's accuracy
    True
    """
    kappa_b, H0, area, volume, c_A, c_V = check_parameters(kappa_b, H0, area, volume, c_A, c_V)
    st = state if state is not None else get_estimator(method, smoothing).state(mesh)
    W = bending_from_state(st, kappa_b, H0)
    A = st.total_area
    Vol = enclosed_volume(mesh.vertices, mesh.faces)
    pA = c_A * (A - area) ** 2 if area is not None else 0.0
    pV = c_V * (Vol - volume) ** 2 if volume is not None else 0.0
    return EnergyTerms(
        total=W + pA + pV,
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
    )


def bending_energy(mesh, kappa_b=1.0, H0=0.0, *, method: str = "regularized",
                   smoothing: float = DEFAULT_SMOOTHING) -> float:
    """Bending energy W = 2 kappa_b int (H - H0)^2 dA of ``mesh`` (float).

    Examples
    --------
    >>> import helfrich, math
    >>> W = helfrich.bending_energy(helfrich.icosphere(5))
    >>> bool(abs(W / (8 * math.pi) - 1) < 2e-4)
    True
    """
    kappa_b, H0, *_ = check_parameters(kappa_b, H0)
    est = get_estimator(method, smoothing)
    return est.bending(est.state(mesh), kappa_b, H0)
