"""Exact constraints: targets, multipliers and the retraction that puts a mesh back on
{``|S|`` = A0, ``|Omega|`` = V0} and, in the bilayer-coupling model, M = M0 (the total mean
curvature, i.e. the reduced area difference Delta a = M / (4 pi R0) at the fixed area)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .derivatives import face_area_derivatives
from .geometry import (enclosed_volume, face_normals_and_areas, face_normals_and_areas_t, max_volume, reduced_area_difference,
                       total_mean_curvature, total_mean_curvature_for, volume_for_reduced_volume)
from .geometry import reduced_volume as reduced_volume_of
from .gradient import area_gradient, total_mean_curvature_gradient, volume_gradient
from .validate import finite_number

__all__ = ["Targets", "resolve_targets", "retract"]


@dataclass(frozen=True)
class Targets:
    """Target area A0, volume V0 and, for the bilayer-coupling model, total mean curvature M0
    (absolute units of the mesh: length^2, length^3, length; M0 None when it is free)."""

    area: float
    volume: float
    total_mean_curvature: float | None = None

    @property
    def reduced_volume(self) -> float:
        return reduced_volume_of(self.area, self.volume)

    @property
    def reduced_area_difference(self) -> float | None:
        M0 = self.total_mean_curvature
        return None if M0 is None else reduced_area_difference(self.area, M0)

    def values(self) -> tuple:
        """The constrained values (A0, V0) or (A0, V0, M0)."""
        return (self.area, self.volume) if self.total_mean_curvature is None else (
            self.area, self.volume, self.total_mean_curvature)


def resolve_targets(mesh, *, area=None, volume=None, reduced_volume=None, area_fraction=None,
                    volume_fraction=None, reduced_area_difference=None) -> Targets:
    """Targets from absolute values, fractions of the input, or a reduced volume.

    ``area``/``area_fraction``: A0 absolute or as a fraction of the input area (default: the
    input area). ``volume``/``volume_fraction``/``reduced_volume``: at most one; default the
    input volume. ``reduced_area_difference``: Delta a held fixed (bilayer coupling), M0 =
    4 pi R0 Delta a at the target area. Raises ``ValueError`` for conflicting or impossible
    targets (v > 1, a sphere with Delta a other than 1).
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
    if reduced_area_difference is None:
        return Targets(A0, V0)
    da = finite_number("reduced_area_difference", reduced_area_difference)
    if v >= 1.0 - 1e-9 and abs(da - 1.0) > 1e-6:
        raise ValueError(f"unreachable targets: at reduced volume {v:.6f} the surface is the round sphere, whose "
                         f"reduced area difference is 1, not {da:g}")
    return Targets(A0, V0, total_mean_curvature_for(A0, da))


def _constraint_values(mesh, X, n: int, normals=None, areas=None) -> np.ndarray:
    """(|S|, |Omega|) or (|S|, |Omega|, M) at positions X; ``normals``, ``areas`` of its faces if at hand."""
    if areas is None:
        normals, areas = face_normals_and_areas(X, mesh.faces)
    c = [areas.sum(), enclosed_volume(X, mesh.faces)]
    if n == 3:
        c.append(total_mean_curvature(X, mesh.topology, normals))
    return np.array(c)


def _constraint_gradients(m, n: int, normals_t, areas) -> np.ndarray:
    """The constraints' gradients as columns (3 n_vertices, n), from the faces' normals (3, m,
    from ``m.sides``) and areas."""
    D = face_area_derivatives(normals_t, m.sides)
    G = [area_gradient(m, D).ravel(), volume_gradient(m, normals_t.T, areas).ravel()]
    if n == 3:
        G.append(total_mean_curvature_gradient(m).ravel())
    return np.stack(G, axis=1)


def retract(mesh, area: float, volume: float, *, total_mean_curvature: float | None = None, directions=None,
            tol: float = 1e-12, max_iter: int = 12):
    """Move ``mesh`` onto ``|S|`` = area, ``|Omega|`` = volume (and M = total_mean_curvature,
    when given) by Newton steps.

    Parameters
    ----------
    total_mean_curvature : float, optional
        M0 of the bilayer-coupling constraint M = 1/2 sum theta ``|E|`` = M0 (length units).
    directions : sequence of (n, 3) arrays, optional
        Displacement fields D_A, D_V (, D_M) whose combination corrects the constraints. Use
        smooth ones: the Riesz representers of ``d|S|``, ``d|Omega|`` (and dM) in the H^1
        metric (what :func:`helfrich.relax` passes). The default, the Euclidean gradients themselves,
        is the smallest correction but ``d|S|`` is the discrete mean-curvature vector, and
        moving *up* it (to restore area after a volume decrease) is backward
        mean-curvature flow, which amplifies mesh-scale noise.

    Returns (new mesh, relative residual); the residual is inf when the constraint gradients
    are linearly dependent, and stays large when Newton does not converge in ``max_iter``.
    """
    X = mesh.vertices
    target = np.array([area, volume] + ([] if total_mean_curvature is None else [total_mean_curvature]))
    k = target.size
    # relative residuals; M is scaled by the sphere's 4 pi R0 (M0 itself may be near zero)
    scale = np.array([area, volume, 2.0 * np.sqrt(np.pi * area)][:k])
    res = np.inf
    D = None if directions is None else np.stack([np.ravel(d) for d in directions], axis=1)
    if D is not None and D.shape[1] != k:
        raise ValueError(f"retract: {D.shape[1]} correction directions for {k} constraints")
    for _ in range(max_iter):
        m = mesh.with_vertices(X)
        normals_t, areas = face_normals_and_areas_t(m.sides)  # once per step, for values and gradients
        c = _constraint_values(mesh, X, k, normals_t.T, areas) - target
        res = float(np.max(np.abs(c) / scale))
        if res <= tol:
            return m, res
        G = _constraint_gradients(m, k, normals_t, areas)
        Dk = G if D is None else D
        try:
            lam = np.linalg.solve(G.T @ Dk, -c)
        except np.linalg.LinAlgError:  # dependent constraint gradients (degenerate shape): cannot correct
            return m, np.inf
        X = X + (Dk @ lam).reshape(X.shape)
    m = mesh.with_vertices(X)
    return m, float(np.max(np.abs(_constraint_values(mesh, X, k) - target) / scale))
