"""Exact area and volume constraints: targets, multipliers and the retraction that puts a
mesh back on {``|S|`` = A0, ``|Omega|`` = V0}."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import enclosed_volume, face_areas, max_volume, volume_for_reduced_volume
from .geometry import reduced_volume as reduced_volume_of
from .gradient import area_gradient, volume_gradient
from .validate import finite_number

__all__ = ["Targets", "resolve_targets", "retract"]


@dataclass(frozen=True)
class Targets:
    """Target area A0 and volume V0 (absolute units of the mesh)."""

    area: float
    volume: float

    @property
    def reduced_volume(self) -> float:
        return reduced_volume_of(self.area, self.volume)


def resolve_targets(mesh, *, area=None, volume=None, reduced_volume=None, area_fraction=None,
                    volume_fraction=None) -> Targets:
    """Targets from absolute values, fractions of the input, or a reduced volume.

    ``area``/``area_fraction``: A0 absolute or as a fraction of the input area (default: the
    input area). ``volume``/``volume_fraction``/``reduced_volume``: at most one; default the
    input volume. Raises ``ValueError`` for conflicting or impossible targets (v > 1).
    """
    A_in, V_in = mesh.area, mesh.volume
    if area is not None and area_fraction is not None:
        raise ValueError("give area or area_fraction, not both")
    given = [x is not None for x in (volume, volume_fraction, reduced_volume)]
    if sum(given) > 1:
        raise ValueError("give at most one of volume, volume_fraction and reduced_volume")
    for name, x in (("area", area), ("area_fraction", area_fraction), ("volume", volume),
                    ("volume_fraction", volume_fraction), ("reduced_volume", reduced_volume)):
        if x is not None:
            finite_number(name, x, positive=True)
    A0 = float(area) if area is not None else A_in * (float(area_fraction) if area_fraction is not None else 1.0)
    if reduced_volume is not None:
        if reduced_volume > 1.0:
            raise ValueError(f"reduced volume must be in (0, 1] (1 is a sphere), got {reduced_volume}")
        V0 = volume_for_reduced_volume(A0, float(reduced_volume))
    elif volume is not None:
        V0 = float(volume)
    else:
        V0 = V_in * (float(volume_fraction) if volume_fraction is not None else 1.0)
    v = reduced_volume_of(A0, V0)
    if v > 1.0 + 1e-12:
        raise ValueError(
            f"unreachable targets: no closed surface of area {A0:.6g} encloses volume {V0:.6g} (reduced volume "
            f"{v:.6f} > 1; the sphere of that area encloses {max_volume(A0):.6g})"
        )
    return Targets(A0, V0)


def retract(mesh, area: float, volume: float, *, directions=None, tol: float = 1e-12, max_iter: int = 12):
    """Move ``mesh`` onto ``|S|`` = area, ``|Omega|`` = volume by Newton steps.

    Parameters
    ----------
    directions : pair of (n, 3) arrays, optional
        Displacement fields D_A, D_V whose combination corrects the constraints. Use smooth
        ones: the Riesz representers of ``d|S|`` and ``d|Omega|`` in the H^1 metric (what
        :func:`helfrich.relax` passes). The default, the Euclidean gradients themselves,
        is the smallest correction but ``d|S|`` is the discrete mean-curvature vector, and
        moving *up* it (to restore area after a volume decrease) is backward
        mean-curvature flow, which amplifies mesh-scale noise.

    Returns (new mesh, relative residual); the residual is inf when the constraint gradients
    are linearly dependent, and stays large when Newton does not converge in ``max_iter``.
    """
    X = mesh.vertices
    F = mesh.faces
    res = np.inf
    D = None if directions is None else np.stack([np.ravel(d) for d in directions], axis=1)
    for _ in range(max_iter):
        m = mesh.with_vertices(X)
        c = np.array([face_areas(X, F).sum() - area, enclosed_volume(X, F) - volume])
        res = max(abs(c[0]) / area, abs(c[1]) / volume)
        if res <= tol:
            return m, res
        G = np.stack([area_gradient(m).ravel(), volume_gradient(m).ravel()], axis=1)
        Dk = G if D is None else D
        try:
            lam = np.linalg.solve(G.T @ Dk, -c)
        except np.linalg.LinAlgError:  # dA and dV parallel (degenerate shape): cannot correct
            return m, np.inf
        X = X + (Dk @ lam).reshape(X.shape)
    m = mesh.with_vertices(X)
    c = np.array([face_areas(X, F).sum() - area, enclosed_volume(X, F) - volume])
    return m, max(abs(c[0]) / area, abs(c[1]) / volume)
