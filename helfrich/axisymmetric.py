"""Axisymmetric vesicles by a spectral Ritz method: reference energies and shapes that share no
code with the triangle-mesh discretization.

Seifert, Berndl and Lipowsky (Phys. Rev. A 44, 1182, 1991) computed their phase diagrams of
the spontaneous-curvature (SC) and bilayer-coupling (BC) models from the axisymmetric problem:
every branch they draw (prolates, oblates and discocytes, pears, stomatocytes) is a surface of
revolution. This module solves the same problem by minimizing the energy over a spectral
representation of the generating curve, so that mesh results can be compared with a converged
one-dimensional computation at any (v, H0), (v, Δa) or ADE parameters.

The curve
---------
The generating curve runs from the top pole to the bottom pole, parametrized by normalized arc
length ``t`` in [0, 1] and its length ``L``. Its tangent angle is

    psi(t) = pi t + sum_k a_k sin(k pi t),   k = 1 .. K,

so that ``psi(0) = 0`` and ``psi(1) = pi`` (smooth poles: psi is odd about both ends), and

    dr/dt = L cos psi,   dz/dt = -L sin psi.

The meridian curvature is ``psi'(t) / L`` and the parallel one ``sin psi / r``; with the
project's convention (outward normal, H = 1/R on a sphere), ``H = (psi'/L + sin psi / r) / 2``.
A cup (stomatocyte) is the curve whose angle goes past ``3 pi / 2`` at its neck and comes back
to ``pi`` at the inner pole; a cup open at the top would end at ``-pi`` and is represented by its
mirror image.

Integrals are Fejér quadratures on Chebyshev nodes of the first kind (no node at a pole), and
``r(t)`` is the spectral antiderivative of ``L cos psi`` with its closure error spread linearly,
``r(t) = L (int_0^t cos psi - t int_0^1 cos psi)``, so that ``r`` vanishes at both poles while the
optimizer has not yet enforced ``int_0^1 cos psi = 0`` (a constraint). All quantities are scaled
to ``A = 4 pi`` (R0 = 1); ``H0`` is in units of 1/R0.

Energies (normalized by 8 pi kappa_b, as everywhere in helfrich):

    e_bend = W / (8 pi kappa_b) = (1/2) int_0^1 (H - H0)^2 r L dt,
    e_ADE  = pi (kbar / kappa_b) (Δa - Δa0)^2          (= 8 pi^2 kbar (Δa - Δa0)^2 / (8 pi kappa_b)),

with ``Δa = M / (4 pi R0)`` and ``M = int H dA = pi int_0^1 (psi' r + L sin psi) dt``.

The minimization is a feasible Newton method on the constraint manifold (closure, area, volume
and, for the BC model, M): exact gradients (checked by Taylor tests), the Hessian of the
Lagrangian by central differences of them, saddle-free steps (see ``_ConstrainedNewton``), and
a homotopy in v and Δa from the start. Up-down symmetric branches (prolates, oblates,
discocytes) are by default followed in the even modes only.

``eigenvalues=k`` also returns the k lowest eigenvalues of the constrained second variation
within surfaces of revolution: whether a result is a minimum or a saddle there (a symmetric
prolate past its pear instability is a saddle).

What it is for: reference energies (Seifert et al.'s c0 = 0, 2.4 and 3.0 values are met to
their read-off accuracy, tests/test_axisymmetric.py), the bilayer-coupling phase diagram
(benchmarks/bc_axisymmetric.py), and starts: :meth:`AxisymmetricShape.mesh` meshes the shape
for :func:`helfrich.relax`. It knows only surfaces of revolution of genus 0: a
non-axisymmetric branch (a triaxial ellipsoid, a starfish) is not in it.

Examples
--------
>>> from helfrich.axisymmetric import axisymmetric_shape
>>> s = axisymmetric_shape(0.85, "prolate")
>>> s.branch, round(s.energy, 4)
('prolate', 1.2857)
>>> round(axisymmetric_shape(0.85, "oblate").energy, 4)
1.3335
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev as cheb

from .validate import finite_number, integer

__all__ = ["AxisymmetricShape", "axisymmetric_shape", "branch_shapes", "branch_energies", "profile_coefficients",
           "STARTS"]

STARTS = ("sphere", "prolate", "oblate", "pear", "stomatocyte", "budded")
"""Named starts of :func:`axisymmetric_shape`: the families of
:func:`helfrich.generators.branch_start`, and "budded", the two spheres joined by a neck of
:func:`helfrich.generators.budded_pear`."""


class _Basis:
    """Fejér quadrature and spectral integration on ``n`` Chebyshev nodes of [0, 1], and the
    sine modes of psi at those nodes.

    Attributes: ``t`` (n,), ``w`` (n,) quadrature weights (sum 1), ``Q`` (n, n) with
    ``(Q f)_j = int_0^{t_j} f dt`` for f sampled at the nodes, ``S`` (n, K) = sin(k pi t),
    ``C`` (n, K) = k pi cos(k pi t), the derivative of S in t.
    """

    def __init__(self, modes: int, nodes: int):
        j = np.arange(nodes)
        x = -np.cos((2 * j + 1) * np.pi / (2 * nodes))  # increasing in (-1, 1)
        to_coefficients = np.linalg.inv(cheb.chebvander(x, nodes - 1))  # values at x -> Chebyshev series
        antiderivatives = cheb.chebint(np.eye(nodes), lbnd=-1, axis=0)  # of each T_k, from x = -1
        self.Q = 0.5 * cheb.chebval(x, antiderivatives).T @ to_coefficients  # dt = dx / 2
        self.w = 0.5 * cheb.chebval(1.0, antiderivatives) @ to_coefficients
        self.t = 0.5 * (x + 1.0)
        k = np.arange(1, modes + 1)
        self.S = np.sin(np.pi * np.outer(self.t, k))
        self.C = np.pi * k * np.cos(np.pi * np.outer(self.t, k))
        self.modes = modes


@lru_cache(maxsize=8)
def _basis(modes: int, nodes: int) -> _Basis:
    """One basis per (modes, nodes): a continuation calls the solver hundreds of times."""
    return _Basis(modes, nodes)


def _quantities(x: np.ndarray, B: _Basis, H0: float):
    """Values and gradients in x = (L, a_1 .. a_K) of e_bend, A, V, M, the closure integral and
    r at the nodes.

    Returns a dict name -> (value, gradient): gradients (K + 1,), r's (n, K + 1).
    """
    L, a = x[0], x[1:]
    psi = np.pi * B.t + B.S @ a
    dpsi = np.pi + B.C @ a  # d psi / dt
    c, s = np.cos(psi), np.sin(psi)
    closure = B.w @ c
    r = L * (B.Q @ c - B.t * closure)
    P = -s[:, None] * B.S  # d cos(psi) / d a
    R = B.Q @ P - np.outer(B.t, B.w @ P)  # d r / d a, divided by L
    w = B.w
    q = s / r
    g = 0.5 * (dpsi / L + q) - H0
    f = r * g * g
    e = 0.5 * L * (w @ f)
    de_a = 0.5 * L * (w @ ((g * g - g * q)[:, None] * (L * R) + (g * r / L)[:, None] * B.C + (g * c)[:, None] * B.S))
    de_L = 0.5 * (w @ f) + 0.5 * L * (w @ ((g * g - g * q) * r / L - g * r * dpsi / L**2))
    A = 2 * np.pi * L * (w @ r)
    dA_a = 2 * np.pi * L * (w @ (L * R))
    V = np.pi * L * (w @ (r * r * s))
    dV_a = np.pi * L * (w @ ((2 * r * s)[:, None] * (L * R) + (r * r * c)[:, None] * B.S))
    M = np.pi * (w @ (dpsi * r + L * s))
    dM_a = np.pi * (w @ (dpsi[:, None] * (L * R) + r[:, None] * B.C + (L * c)[:, None] * B.S))
    out = {
        "e": (e, np.concatenate([[de_L], de_a])),
        "A": (A, np.concatenate([[2 * A / L], dA_a])),
        "V": (V, np.concatenate([[3 * V / L], dV_a])),
        "M": (M, np.concatenate([[M / L], dM_a])),
        "closure": (closure, np.concatenate([[0.0], w @ P])),
        "r": (r, np.concatenate([(r / L)[:, None], L * R], axis=1)),
    }
    return out


def profile_coefficients(r, z, modes: int = 48):
    """The curve's length and sine coefficients (x = (L, a_1 .. a_K)) fitted to a dense profile.

    Parameters
    ----------
    r, z : (k,) array_like
        A closed profile from one pole (r = 0) to the other, as for
        :func:`helfrich.generators.surface_of_revolution`, in either direction of z. It is
        scaled to area 4 pi and, if it starts at its lower pole, mirrored in z.
    modes : int
        Number of sine modes K.

    Returns
    -------
    x : (K + 1,) ndarray
        ``L`` then ``a_1 .. a_K``: the least-squares fit of ``psi(t) - pi t``.
    """
    r, z = np.asarray(r, dtype=float), np.asarray(z, dtype=float)
    if r.ndim != 1 or r.shape != z.shape or r.size < 8:
        raise ValueError("the profile must be two 1-D arrays of the same length (at least 8 samples)")
    dr, dz = np.diff(r), np.diff(z)
    ds = np.hypot(dr, dz)
    area = np.pi * np.sum((r[1:] + r[:-1]) * ds)
    scale = math.sqrt(4 * math.pi / area)
    if dz[: max(len(dz) // 50, 1)].sum() > 0:  # starts upwards from its lower pole: mirror
        dz = -dz
    psi = np.unwrap(np.arctan2(-dz, dr))
    if abs(psi[0]) > 0.5:
        raise ValueError("the profile must leave its first pole along +r (r increasing)")
    s = np.concatenate([[0.0], np.cumsum(ds)])
    t = 0.5 * (s[1:] + s[:-1]) / s[-1]
    k = np.arange(1, modes + 1)
    S = np.sin(np.pi * np.outer(t, k))
    a, *_ = np.linalg.lstsq(S * np.sqrt(ds)[:, None], (psi - np.pi * t) * np.sqrt(ds), rcond=None)
    return np.concatenate([[s[-1] * scale], a])


def _spheroid(c: float, n: int = 4000):
    th = np.linspace(0.0, np.pi, n)
    return np.sin(th), c * np.cos(th)


def _start_profile(start: str, v: float):
    from . import generators

    if start == "sphere":
        return _spheroid(1.0)
    if start in ("prolate", "oblate"):  # the spheroids of branch_start's mesh starts
        return _spheroid(generators.start_aspect(start, v))
    if start == "pear":
        r, z = _spheroid(generators.start_aspect("prolate", v))
        return r, np.where(z > 0, generators.PEAR_STRETCH * z, z)
    if start == "stomatocyte":
        return generators.stomatocyte_profile(min(max(v, 0.2), 0.85))
    if start == "budded":
        return generators.budded_pear_profile(min(max(v, 0.71), 0.99))
    raise ValueError(f"unknown start {start!r}; use one of {', '.join(STARTS)} or an AxisymmetricShape")


@dataclass
class AxisymmetricShape:
    """An axisymmetric equilibrium (or the last point reached, see ``success``), scaled to A = 4 pi.

    Attributes
    ----------
    energy : float
        e = (W_bend + W_ADE) / (8 pi kappa_b).
    bending_energy : float
        W_bend / (8 pi kappa_b), the Helfrich term alone.
    reduced_volume, reduced_area_difference : float
        v = 6 sqrt(pi) V / A^(3/2) and Δa = M / (4 pi R0) of the shape.
    H0 : float
        Spontaneous curvature, in units of 1/R0.
    coefficients : (K + 1,) ndarray
        ``L`` then the sine coefficients ``a_k`` of psi.
    success : bool
        The reduced gradient fell below 1e-10 and the constraints hold to 1e-8.
    message : str
    branch : str
        "sphere", "prolate", "oblate", "pear" or "stomatocyte", classified from the curve:
        stomatocyte when psi passes 5 pi / 4 (an invagination); up-down asymmetric when the odd
        modes exceed 1e-3 of the coefficients: a pear if taller than wide, else a cup
        (stomatocyte); sphere when every mode is below 1e-4; otherwise prolate or oblate by height
        against width.
    """

    energy: float
    bending_energy: float
    reduced_volume: float
    reduced_area_difference: float
    H0: float
    coefficients: np.ndarray = field(repr=False)
    success: bool
    message: str
    branch: str
    eigenvalues: np.ndarray | None = field(default=None, repr=False)
    """With ``eigenvalues=k``: the k lowest eigenvalues of the constrained second variation
    within surfaces of revolution, over all modes (also for a symmetric solve), in the solver's
    scaled unknowns. Their signs are those of the second variation: a negative one means a
    saddle, e.g. a symmetric prolate past its pear instability."""

    def profile(self, n: int = 2001):
        """(r, z): n points of the generating curve from the top pole to the bottom pole."""
        L, a = self.coefficients[0], self.coefficients[1:]
        t = np.linspace(0.0, 1.0, n)
        k = np.arange(1, a.size + 1)
        psi = np.pi * t + np.sin(np.pi * np.outer(t, k)) @ a
        c, s = np.cos(psi), np.sin(psi)
        h = L / (n - 1)
        r = np.concatenate([[0.0], np.cumsum(0.5 * h * (c[1:] + c[:-1]))])
        z = -np.concatenate([[0.0], np.cumsum(0.5 * h * (s[1:] + s[:-1]))])
        r -= np.linspace(0.0, r[-1], n)  # the trapezoid rule's closure error, as in the solve
        r[0] = r[-1] = 0.0
        return np.maximum(r, 0.0), z

    @property
    def neck_radius(self) -> float | None:
        """The narrowest waist between the poles: the smallest interior local minimum of r along
        the curve (R0 = 1), or None for a curve without one (a prolate, an oblate). For a
        stomatocyte it is the neck that opens the cup, for a pear the waist above its bulb."""
        r, _ = self.profile(8001)
        i = np.flatnonzero((r[1:-1] < r[:-2]) & (r[1:-1] <= r[2:])) + 1
        return float(r[i].min()) if i.size else None

    def mesh(self, edge: float = 0.08):
        """The surface of revolution as a :class:`helfrich.Mesh` (edges about ``edge``, R0 = 1)."""
        from .generators import surface_of_revolution

        r, z = self.profile(int(max(4 * self.coefficients[0] / edge, 2001)))
        # the profile runs downwards; surface_of_revolution's faces point outwards for a
        # profile that runs upwards from its first pole
        return surface_of_revolution(r, -z, edge)

    def project(self, mesh, samples: int = 40001, max_iter: int = 50):
        """The mesh with every vertex moved onto this surface of revolution: a sample of the exact
        shape on the mesh's own connectivity, for telling an estimator's error on that mesh
        from the shape the mesh has relaxed to.

        The mesh is first placed in the shape's frame by its surface moments (exact over the flat
        triangles, :func:`helfrich.branches.principal_axes`): its area centroid on the curve's,
        its axis of revolution the principal axis whose moment is nearest the curve's axial one,
        its sense that of the curve's third axial moment (a pear's bulb or a cup's opening on the
        same side). Those moments are the polyhedron's, off the smooth surface's by O(h^2), so
        the placement is then refined to the rigid motion that minimizes the vertex-area-weighted
        squared distances to the surface (alternating nearest points and the weighted Kabsch
        fit, until the motion is below 1e-12 of the size). Each vertex then goes to the nearest
        point of the generating curve in its meridian plane (the curve sampled at ``samples``
        points, then the nearer of the two adjacent chords), keeping its angle about the axis;
        the result is returned where the input mesh lies. The shape is at A = 4 pi, so the mesh
        should be in units of R0 = 1; nothing is rescaled.

        Parameters
        ----------
        mesh : helfrich.Mesh
            A mesh of this shape's topology (genus 0) near the surface, for example a relaxed one.
        samples : int
            Points of the generating curve searched (its error in the normal is about
            kappa (L / samples)^2 / 8: below 1e-7 for the default and a neck of curvature 50).
        max_iter : int
            Rounds of the rigid fit.

        Returns
        -------
        helfrich.Mesh
            Same faces, vertices on the surface; vertex i's distance from where it was is the
            distance of the mesh from the fitted shape there.

        Raises
        ------
        TypeError
            If ``mesh`` is not a :class:`helfrich.Mesh`.
        MeshError
            If the mesh is not a topological sphere (a surface of revolution of genus 0 has no
            place for a torus's vertices).

        Examples
        --------
        >>> import numpy as np
        >>> from helfrich.axisymmetric import axisymmetric_shape
        >>> s = axisymmetric_shape(0.85, "prolate")
        >>> m = s.mesh(0.1)  # its vertices lie on a 2001-point sample of the curve
        >>> p = s.project(m)
        >>> bool(np.abs(p.vertices - m.vertices).max() < 1e-5)
        True
        >>> bool(np.abs(s.project(p).vertices - p.vertices).max() < 1e-8)  # on the surface: it stays
        True
        """
        from scipy.spatial import cKDTree

        from .branches import _surface_axes
        from .errors import MeshError
        from .geometry import vertex_areas
        from .mesh import Mesh

        if not isinstance(mesh, Mesh):
            raise TypeError(f"project needs a helfrich.Mesh, got {type(mesh).__name__}; "
                            "build one with helfrich.Mesh(vertices, faces)")
        if mesh.topology.euler_characteristic != 2:
            raise MeshError(f"project needs a topological sphere (Euler characteristic 2), got "
                            f"{mesh.topology.euler_characteristic}: a surface of revolution of genus 0 "
                            "cannot stand for this mesh")
        samples, max_iter = integer("samples", samples, minimum=3), integer("max_iter", max_iter, minimum=1)

        r, z = self.profile(samples)
        curve = np.stack([r, z], axis=1)
        tree = cKDTree(curve)

        def on_chord(q, j):
            """Nearest points (n, 2) of the chords (j, j + 1) to q (n, 2), and squared distances (n,)."""
            p0, d = curve[j], curve[j + 1] - curve[j]
            t = np.clip(np.einsum("ij,ij->i", q - p0, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
            foot = p0 + t[:, None] * d
            return foot, np.einsum("ij,ij->i", q - foot, q - foot)

        def feet(P):
            """(n, 3) nearest points of the surface to points P (n, 3) of the shape's frame."""
            rho = np.hypot(P[:, 0], P[:, 1])
            q = np.stack([rho, P[:, 2]], axis=1)
            _, i = tree.query(q)
            # the nearer of the two chords (j, j + 1) at the nearest sample
            before, d_before = on_chord(q, np.maximum(i - 1, 0))
            after, d_after = on_chord(q, np.minimum(i, r.size - 2))
            foot = np.where((d_after < d_before)[:, None], after, before)
            # a point on the axis (a pole) keeps a zero radial part: any direction serves there
            scale = np.divide(foot[:, 0], rho, out=np.zeros_like(rho), where=rho > 0)
            return np.stack([P[:, 0] * scale, P[:, 1] * scale, foot[:, 1]], axis=1)

        # first placement by the surface moments; dA = 2 pi r ds on the curve, trapezoids
        ds = np.hypot(np.diff(r), np.diff(z))
        w = np.pi * (r[1:] + r[:-1]) * ds
        zm = 0.5 * (z[1:] + z[:-1])
        zc = (w * zm).sum() / w.sum()
        axial = (w * (zm - zc) ** 2).sum() / w.sum()
        third = (w * (zm - zc) ** 3).sum() / w.sum()
        c, evals, evecs = _surface_axes(mesh)
        k = int(np.argmin(np.abs(evals - axial)))
        Q = np.roll(evecs, 2 - k, axis=1)  # the axis of revolution last
        if np.linalg.det(Q) < 0:
            Q[:, 0] = -Q[:, 0]
        P = (mesh.vertices - c) @ Q
        # by area, not by vertex: an adaptive mesh crowds its vertices where the curvature is
        wv = vertex_areas(mesh.vertices, mesh.faces)
        wv = wv / wv.sum()
        if abs(third) > 1e-9 * axial ** 1.5 and np.sign(wv @ P[:, 2] ** 3) != np.sign(third):
            Q[:, 1:] = -Q[:, 1:]  # a half turn about the first axis: the sense of the axis flips
            P[:, 1:] = -P[:, 1:]
        P[:, 2] += zc
        # then the rigid motion x -> x R^T + t of least squares, accumulated in (Rc, tc)
        size = np.sqrt(wv @ np.einsum("ij,ij->i", P, P))
        Rc, tc = np.eye(3), np.zeros(3)
        for _ in range(max_iter):
            Y = feet(P)
            pc, yc = wv @ P, wv @ Y
            U, _, Vt = np.linalg.svd((P - pc).T @ (wv[:, None] * (Y - yc)))
            D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
            R = (U @ D @ Vt).T
            t = yc - pc @ R.T
            moved = P @ R.T + t
            step = np.sqrt(wv @ np.einsum("ij,ij->i", moved - P, moved - P))
            P, Rc, tc = moved, R @ Rc, tc @ R.T + t
            if step < 1e-12 * size:
                break
        Y = feet(P)
        # back to the input's place: undo the fit, the offset along the axis and the frame
        V = c + (((Y - tc) @ Rc) - [0.0, 0.0, zc]) @ Q.T
        return mesh.with_vertices(V)

    def distances(self, mesh, **project_options) -> np.ndarray:
        """How far each vertex of ``mesh`` lies from this shape, in units of R0: (n,).

        The mesh is first scaled to a polyhedral area of 4 pi (R0 = 1, the shape's own size: a
        relaxed mesh keeps its start's area, in any unit), then :meth:`project` ed; the distances
        are those of the scaled vertices from their projections. Keyword arguments go to
        :meth:`project`. A mesh whose vertices lie on the surface has less area than it (by
        O(h^2)), so its scaled copy lies outside by about half that deficit.

        Examples
        --------
        >>> import numpy as np
        >>> from helfrich.axisymmetric import axisymmetric_shape
        >>> s = axisymmetric_shape(0.85, "prolate")
        >>> m = s.mesh(0.1)  # vertices on the surface; its area is 0.28 % short of 4 pi
        >>> d = s.distances(m)
        >>> bool(np.allclose(s.distances(m.with_vertices(3.0 * m.vertices)), d))  # any unit
        True
        >>> bool(0.5e-3 < d.mean() < 2e-3)  # about R0 times half the deficit
        True
        """
        from .mesh import Mesh

        if not isinstance(mesh, Mesh):
            raise TypeError(f"distances needs a helfrich.Mesh, got {type(mesh).__name__}; "
                            "build one with helfrich.Mesh(vertices, faces)")
        unit = mesh.with_vertices(np.sqrt(4.0 * np.pi / mesh.area) * mesh.vertices)
        return np.linalg.norm(self.project(unit, **project_options).vertices - unit.vertices, axis=1)

    def to_dict(self) -> dict:
        return {"energy": self.energy, "bending_energy": self.bending_energy, "reduced_volume": self.reduced_volume,
                "reduced_area_difference": self.reduced_area_difference, "H0": self.H0, "branch": self.branch,
                "neck_radius": self.neck_radius, "success": self.success, "message": self.message,
                "coefficients": self.coefficients.tolist()}


def _classify(x: np.ndarray, B: _Basis) -> str:
    a = x[1:]
    psi = np.pi * B.t + B.S @ a
    if psi.max() > 1.25 * np.pi:
        return "stomatocyte"
    odd = np.linalg.norm(a[0::2])
    asymmetric = odd > 1e-3 * max(np.linalg.norm(a), 1e-300) and odd > 1e-6
    if not asymmetric and np.abs(a).max() < 1e-4:
        return "sphere"
    L, c, s = x[0], np.cos(psi), np.sin(psi)
    r = L * (B.Q @ c - B.t * (B.w @ c))
    z = -L * (B.Q @ s)
    height = max(z.max(), 0.0) - min(z.min(), -L * (B.w @ s))
    elongated = height > 2 * r.max()
    if asymmetric:  # a pear, or a cup not yet folded past the vertical
        return "pear" if elongated else "stomatocyte"
    return "prolate" if elongated else "oblate"


def _total_energy(qs, ratio, da0):
    """e_bend (+ e_ADE when ``ratio`` = kbar / kappa_b > 0) and its gradient, from quantities."""
    e, de = qs["e"]
    if ratio > 0:
        M, dM = qs["M"]
        A, dA = qs["A"]
        rA = 2 * math.sqrt(math.pi * A)
        d = M / rA - da0  # Δa = M / (4 pi R0), R0 = sqrt(A / 4 pi)
        dd = dM / rA - 0.5 * (M / rA) * dA / A
        e, de = e + math.pi * ratio * d * d, de + 2 * math.pi * ratio * d * dd
    return e, de


def _constraints(qs, V0, da):
    """Rows (value, gradient): closure, A / 4 pi - 1, V / V0 - 1 and, for BC, M / 4 pi - Δa."""
    rows = [qs["closure"], (qs["A"][0] / (4 * math.pi) - 1, qs["A"][1] / (4 * math.pi)),
            (qs["V"][0] / V0 - 1, qs["V"][1] / V0)]
    if da is not None:
        rows.append((qs["M"][0] / (4 * math.pi) - da, qs["M"][1] / (4 * math.pi)))
    return rows


@dataclass
class _Result:
    x: np.ndarray
    success: bool
    message: str
    violation: float
    """Largest constraint residual at ``x``; infinite when the start could not be projected."""


class _ConstrainedNewton:
    """Minimize the energy at targets (v, Δa): a feasible Newton method on the constraint manifold.

    Each step is the saddle-free Newton step in the tangent space of the constraints (the
    reduced Hessian's eigenvalues taken in absolute value, so that a saddle is left downhill and
    a minimum is reached quadratically), then a Gauss-Newton projection back onto them and
    backtracking on e. The Hessian of the Lagrangian is a central difference of its exact
    gradient. With ``symmetric`` only L and the even modes move (up-down symmetric curves).

    The unknowns are y = (L, k a_k) over the free modes: the energy's Hessian grows like k^2 in
    a_k (it is about sum k^2 a_k^2) and is about uniform in y, which keeps the finite
    differences and the step limit meaningful.
    """

    def __init__(self, B, H0, v, da, ratio, da0, symmetric=False, gtol=1e-10):
        self.B, self.H0, self.da, self.ratio, self.da0, self.gtol = B, H0, da, ratio, da0, gtol
        self.V0 = v * 4 * math.pi / 3
        n = B.modes + 1
        self.free = np.arange(n) if not symmetric else np.concatenate([[0], np.arange(2, n, 2)])
        self.D = np.concatenate([[1.0], np.arange(1.0, n)])[self.free]
        # a symmetric curve closes by itself (cos psi(1 - t) = -cos psi(t)): no closure row
        self.first = 1 if symmetric else 0
        self.symmetric = symmetric

    def full(self, y):
        x = self.template.copy()
        x[self.free] = y / self.D
        return x

    def evaluate(self, y):
        """(e, its gradient in y, constraint residuals, their Jacobian in y, r > 0 everywhere)."""
        qs = _quantities(self.full(y), self.B, self.H0)
        e, de = _total_energy(qs, self.ratio, self.da0)
        rows = _constraints(qs, self.V0, self.da)[self.first:]
        c = np.array([r[0] for r in rows])
        J = np.array([r[1][self.free] for r in rows]) / self.D
        return e, de[self.free] / self.D, c, J, bool(np.all(qs["r"][0] > 0) and np.isfinite(e))

    def project(self, y):
        """Gauss-Newton onto the constraints: (y, None) when it fails or leaves r > 0."""
        _, _, c, J, ok = self.evaluate(y)
        for _ in range(20):
            if not ok:
                return y, None
            if np.abs(c).max() < 1e-13:
                return y, c
            y = y - J.T @ np.linalg.solve(J @ J.T, c)
            _, _, c, J, ok = self.evaluate(y)
        return y, (c if ok and np.abs(c).max() < 1e-11 else None)

    def lagrangian_hessian(self, y, lam, h=1e-5):
        n = y.size
        H = np.empty((n, n))
        for j in range(n):  # n ~ 25-100 gradient evaluations of ~1 ms each
            yp, ym = y.copy(), y.copy()
            yp[j] += h
            ym[j] -= h
            _, gp, _, Jp, _ = self.evaluate(yp)
            _, gm, _, Jm, _ = self.evaluate(ym)
            H[:, j] = ((gp - Jp.T @ lam) - (gm - Jm.T @ lam)) / (2 * h)
        return 0.5 * (H + H.T)

    def step(self, y, g, J):
        """The saddle-free Newton direction in the tangent space, at most 1 long in y (about a
        radian of tangent angle); None once the reduced gradient is below gtol."""
        lam = np.linalg.lstsq(J.T, g, rcond=None)[0]
        Q, _ = np.linalg.qr(J.T, mode="complete")
        Z = Q[:, J.shape[0]:]
        gz = Z.T @ g
        if np.abs(gz).max() < self.gtol:
            return None
        mu, U = np.linalg.eigh(Z.T @ self.lagrangian_hessian(y, lam) @ Z)
        mu = np.maximum(np.abs(mu), 1e-8 * max(np.abs(mu).max(), 1e-300))
        d = Z @ (U @ ((U.T @ -gz) / mu))
        return d / max(1.0, np.linalg.norm(d))

    def line_search(self, y, e, g, d):
        """Backtracking on e along d, each trial projected: (y, e, g, J) or None."""
        alpha = 1.0
        for _ in range(40):
            yt, c = self.project(y + alpha * d)
            if c is not None:
                et, gt, _, Jt, ok = self.evaluate(yt)
                if ok and et <= e + 1e-4 * alpha * (g @ d) + 1e-14 * abs(e):
                    return yt, et, gt, Jt
            alpha *= 0.5
        return None

    def lowest_eigenvalues(self, x, count):
        """The ``count`` lowest eigenvalues of the reduced Hessian of the Lagrangian at a
        stationary x (in y; congruent to the second variation, so the signs are its signs)."""
        self.template = x.copy()
        y = x[self.free] * self.D
        _, g, _, J, _ = self.evaluate(y)
        lam = np.linalg.lstsq(J.T, g, rcond=None)[0]
        Q, _ = np.linalg.qr(J.T, mode="complete")
        Z = Q[:, J.shape[0]:]
        return np.linalg.eigvalsh(Z.T @ self.lagrangian_hessian(y, lam) @ Z)[:count]

    def violation(self, x):
        return max(abs(r[0]) for r in _constraints(_quantities(x, self.B, self.H0), self.V0, self.da))

    def run(self, x0, max_iter) -> _Result:
        self.template = x0.copy()
        if self.symmetric:
            self.template[1::2] = 0.0
        y = self.template[self.free] * self.D
        if not self.evaluate(y)[4]:
            return _Result(x0, False, "the start has r <= 0 between its poles", float("inf"))
        y, c = self.project(y)
        if c is None:
            return _Result(x0, False, "the constraints could not be reached from the start (a homotopy step "
                           "too long, or no such shape on this branch)", float("inf"))
        e, g, _, J, _ = self.evaluate(y)
        message, success = "iteration limit reached", False
        for _ in range(int(max_iter)):
            d = self.step(y, g, J)
            if d is None:
                message, success = "converged", True
                break
            found = self.line_search(y, e, g, d)
            if found is None:
                message = "no step lowers the energy (line search failed)"
                break
            y, e, g, J = found
        x = self.full(y)
        return _Result(x, success, message, self.violation(x))


def axisymmetric_shape(reduced_volume: float, start="prolate", H0: float = 0.0,
                       reduced_area_difference: float | None = None, ade_modulus: float = 0.0,
                       reduced_area_difference0: float | None = None, kappa_b: float = 1.0,
                       modes: int = 48, nodes: int | None = None, max_iter: int = 1000,
                       symmetric: bool | None = None, eigenvalues: int = 0) -> AxisymmetricShape:
    """Minimize the energy of an axisymmetric vesicle at fixed area (4 pi), volume and, in the
    bilayer-coupling model, total mean curvature.

    Parameters
    ----------
    reduced_volume : float
        Target v in (0, 1].
    start : str or AxisymmetricShape
        One of :data:`STARTS`, or a previous result (continuation: its coefficients, padded or
        cut to ``modes``).
    H0 : float
        Spontaneous curvature (1/R0; the SC model). ``c0 = 2 H0 R0`` in Seifert's notation.
    reduced_area_difference : float, optional
        Δa held exactly (the BC model).
    ade_modulus, reduced_area_difference0 : float, optional
        The ADE term ``(2 pi kbar / A)(M - M0)^2``: kbar in the units of ``kappa_b`` and Δa0.
    modes, nodes : int
        Sine modes K of psi and quadrature nodes (default 4 K + 64). A smooth prolate or
        discocyte converges to 1e-8 in e with 32 modes; necks need more (see the tests).
    max_iter : int
        Newton iterations per homotopy step.
    symmetric : bool, optional
        Keep the curve up-down symmetric (only the even modes move). By default True for the
        sphere, prolate and oblate starts and for a previous result on those branches: their
        branches are then followed where they are saddles of the asymmetric modes (as Seifert
        et al. follow them), instead of sliding onto a pear by rounding.
    eigenvalues : int
        Also compute this many lowest eigenvalues of the constrained second variation at the
        result, over all modes (:attr:`AxisymmetricShape.eigenvalues`): the stability within
        surfaces of revolution.

    Returns
    -------
    AxisymmetricShape

    Examples
    --------
    >>> s = axisymmetric_shape(0.9, "prolate")
    >>> s.branch, round(s.energy, 4), round(s.reduced_area_difference, 4)
    ('prolate', 1.1896, 1.0504)
    >>> bc = axisymmetric_shape(0.9, s, reduced_area_difference=1.06)  # BC: continued from s
    >>> bc.branch, round(bc.energy, 4)
    ('prolate', 1.3132)
    """
    v = finite_number("reduced_volume", reduced_volume, positive=True)
    if v > 1.0:
        raise ValueError(f"reduced_volume must be at most 1 (a sphere), got {v}")
    H0 = finite_number("H0", H0)
    kappa_b = finite_number("kappa_b", kappa_b, positive=True)
    kbar = finite_number("ade_modulus", ade_modulus, nonnegative=True)
    if (kbar > 0) != (reduced_area_difference0 is not None):
        raise ValueError("the ADE term needs both ade_modulus > 0 and reduced_area_difference0")
    da0 = None if reduced_area_difference0 is None else finite_number("reduced_area_difference0", reduced_area_difference0)
    da = None if reduced_area_difference is None else finite_number("reduced_area_difference", reduced_area_difference)
    modes = int(modes)
    if modes < 4:
        raise ValueError(f"modes must be at least 4, got {modes}")
    B = _basis(modes, int(nodes) if nodes is not None else 4 * modes + 64)
    if symmetric is None:
        family = start.branch if isinstance(start, AxisymmetricShape) else start
        symmetric = family in ("sphere", "prolate", "oblate")
    if isinstance(start, AxisymmetricShape):
        x0 = np.zeros(modes + 1)
        k = min(modes + 1, start.coefficients.size)
        x0[:k] = start.coefficients[:k]
    else:
        x0 = profile_coefficients(*_start_profile(start, v), modes=modes)
    q0 = _quantities(x0, B, H0)
    v_start = float(6 * math.sqrt(math.pi) * q0["V"][0] / q0["A"][0] ** 1.5)
    da_start = float(q0["M"][0] / (2 * math.sqrt(math.pi * q0["A"][0])))
    # a homotopy, as in relax: from a start far from the targets the projection onto the
    # constraints leaves the region where their linearization describes the curve. The targets
    # move in steps of at most 0.03 in v and 0.02 in Δa; a step whose projection fails is halved
    # (down to 1/4096 of the way) and the next one grows again by 1.5. Near the SC line Δa is
    # nearly fixed by A and V (see the module notes), so steps there are short.
    df = 1.0 / max(1, int(math.ceil(abs(v - v_start) / 0.03)),
                   int(math.ceil(abs(da - da_start) / 0.02)) if da is not None else 1)
    x, f, steps = x0, 0.0, 0
    res = _Result(x0, False, "no step taken", float("inf"))
    while f < 1.0:
        ft = min(1.0, f + df)
        solver = _ConstrainedNewton(B, H0, v_start + ft * (v - v_start),
                                    None if da is None else da_start + ft * (da - da_start),
                                    kbar / kappa_b, da0, symmetric)
        rt = solver.run(x, max_iter)
        if rt.violation == float("inf"):  # the projection failed: shorter step
            if df < 1.0 / 4096:
                res = rt
                break
            df *= 0.5
            continue
        x, f, res, steps = rt.x, ft, rt, steps + 1
        df *= 1.5
    qs = _quantities(x, B, H0)
    e_bend = float(qs["e"][0])
    e = float(_total_energy(qs, kbar / kappa_b, da0)[0])
    A = qs["A"][0]
    ok = bool(res.success and res.violation < 1e-8 and np.isfinite(e))
    msg = res.message if res.violation < 1e-8 else f"{res.message}; constraint violation {res.violation:.1e}"
    if f < 1.0:
        msg = f"{msg}; the homotopy stopped {f:.0%} of the way from the start to the targets"
    if steps > 1:
        msg = f"{msg} (after a homotopy in {steps} steps from v = {v_start:.3f}" + \
            (f", Δa = {da_start:.3f})" if da is not None else ")")
    lowest = None
    if eigenvalues and ok:
        lowest = _ConstrainedNewton(B, H0, v, da, kbar / kappa_b, da0).lowest_eigenvalues(x, int(eigenvalues))
    return AxisymmetricShape(
        energy=e, bending_energy=e_bend,
        reduced_volume=float(6 * math.sqrt(math.pi) * qs["V"][0] / A**1.5),
        reduced_area_difference=float(qs["M"][0] / (2 * math.sqrt(math.pi * A))), H0=H0,
        coefficients=x, success=ok, message=str(msg), branch=_classify(x, B), eigenvalues=lowest)


def branch_shapes(volumes, branch: str = "prolate", H0: float = 0.0, modes: int = 24) -> dict:
    """The shapes of one branch at each reduced volume, by continuation in v from the sphere
    downwards: v -> :class:`AxisymmetricShape`, for the volumes where the solve converged on that
    branch (the continuation restarts from ``branch``'s own start after one where it did not).
    Arguments as for :func:`branch_energies`."""
    out, prev = {}, None
    for v in sorted((float(x) for x in volumes), reverse=True):
        s = axisymmetric_shape(v, branch if prev is None else prev, H0=H0, modes=modes)
        if s.success and s.branch == branch:
            out[v] = s
            prev = s
        else:
            prev = None
    return out


def branch_energies(volumes, branch: str = "prolate", H0: float = 0.0, modes: int = 24) -> dict:
    """e on one branch at each reduced volume, by continuation in v from the sphere downwards.

    Parameters
    ----------
    volumes : iterable of float
        Reduced volumes; solved in decreasing order, each from the previous result.
    branch : str
        A start of :data:`STARTS` ("prolate" and "oblate" are followed up-down symmetric).
    H0 : float
        Spontaneous curvature (1/R0).
    modes : int
        Sine modes (24 give smooth prolates and discocytes to 1e-8).

    Returns
    -------
    dict
        v -> e for the volumes where the solve converged on that branch; the continuation
        restarts from ``branch``'s own start after a volume where it did not.

    Examples
    --------
    >>> e = branch_energies([0.9, 0.8], "oblate")
    >>> round(e[0.9], 4), round(e[0.8], 4)
    (1.2179, 1.4525)
    """
    return {v: s.energy for v, s in branch_shapes(volumes, branch, H0, modes).items()}
