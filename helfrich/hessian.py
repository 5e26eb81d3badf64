"""Hessian-vector products of the constrained energy, by central differences of the exact gradient.

For a mesh X with constraints c_i (area ``|S|``, volume ``|Omega|`` and, in the
bilayer-coupling model, the total mean curvature M) the second-order object is the Hessian
of the Lagrangian

    L(X) = J(X) - sum_i lambda_i c_i(X),

J the minimized energy (W, + W_ADE, + the penalty terms in penalty mode, where there are no
multipliers). At an equilibrium, ``dJ = sum_i lambda_i dc_i`` (the multipliers of
:class:`helfrich.RelaxResult`), and the second variation of J along any path that keeps the
constraints is ``D . Hess(L) D`` for its tangent D.

Products are central differences of the exact gradient (:func:`helfrich.energy_and_gradient`):
``Hess(L) D ~ (g_L(X + t D) - g_L(X - t D)) / (2 t)`` with ``t = s h / max_i |D_i|``,
h the mean edge length and s = 1e-4 by default. The truncation error is
O(s^2) relative (the energy varies on the scale of an edge), the rounding error
~ eps / s: measured on a 2562-vertex sphere, the products at s = 1e-2, 1e-3, 1e-4, 1e-5 differ
by 3e-5, 3e-7, 3e-9, 3e-9 (relative), so s = 1e-4 leaves about 3e-9. The state and
adjoint problems are solved by sparse LU here ("direct"): the iterative default stops at a
residual of 1e-10, whose noise divided by t would leave 1e-6.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .geometry import corner_angles, vertex_areas
from .gradient import energy_and_gradient

__all__ = ["LagrangianHessian", "least_squares_multipliers", "balanced_relative_step", "DEFAULT_RELATIVE_STEP"]

DEFAULT_RELATIVE_STEP = 1e-4
# c in balanced_relative_step: (0.12 eps / (2 * 15))^(1/3), from the two measured constants there
BALANCE_COEFFICIENT = 9.6e-7
BALANCE_ANGLE = math.radians(20.0)  # smallest angle of the meshes on which the constants were measured


def balanced_relative_step(mesh) -> float:
    """The difference step s (in mean edges) that balances rounding against truncation on ``mesh``.

    ``max(1e-4, c (R0 / h)^(5/3) min(1, sin(theta_min) / sin(20 deg)))`` with
    R0 / h = sqrt(n_faces / 4 pi), c = 9.6e-7 and theta_min the smallest corner angle. Two errors of
    a product ``Hess(L) D``, relative to a low eigenvalue, measured on relaxed (1, 1, 2) prolates at
    v = 0.8 whose smallest angle is 23 deg (benchmarks/RESULTS.md, "Stability checks on fine
    meshes"):

    * rounding, ~0.12 eps (R0 / h)^5 / s: ``X +- t D`` is rounded to ``eps |X|``, a rough
      displacement that the second variation (~kappa_b / h^4 at the mesh scale) turns into a
      gradient error, then divided by t ~ s h. It grew 32-fold per refinement (2.9e-5 at 10242 vertices, 9.3e-4
      at 40962, for s = 1e-4);
    * truncation, ~15 s^2 on the block vectors of an eigensolver (a residual of 1.5e-3 at
      s = 1e-2 and 40962 vertices), independent of the mesh size. It grows like
      (s / sin theta_min)^2 where a triangle is thin, the angles varying on the scale of its
      height rather than of an edge: hence the factor, which keeps it in place.

    Their sum is least at s^3 = 0.12 eps (R0 / h)^5 / 30. Coarse meshes keep the default 1e-4,
    whose rounding is below 1e-5 there (up to ~3300 faces on a healthy mesh). At 163842 vertices
    and 23 deg this gives 4.6e-3.
    """
    theta = float(corner_angles(mesh.vertices, mesh.faces).min())
    quality = min(1.0, math.sin(theta) / math.sin(BALANCE_ANGLE))
    return max(DEFAULT_RELATIVE_STEP, BALANCE_COEFFICIENT * (mesh.n_faces / (4 * math.pi)) ** (5 / 6) * quality)


def least_squares_multipliers(g: np.ndarray, constraint_gradients: list, weights: np.ndarray) -> tuple:
    """Multipliers lambda minimizing ``sum_i |g_i - sum_k lambda_k c_k,i|^2 / w_i``.

    ``g`` and each constraint gradient are (n, 3); ``weights`` (n,) are vertex areas, so the
    norm is the lumped dual L2 norm and the result does not depend on the mesh density. At an
    equilibrium the residual vanishes and any norm gives the same multipliers.
    """
    if not constraint_gradients:
        return ()
    C = np.stack([c.ravel() for c in constraint_gradients], axis=1)  # (3n, k)
    w = np.repeat(1.0 / weights, 3)
    lam = np.linalg.solve(C.T @ (w[:, None] * C), C.T @ (w * g.ravel()))
    return tuple(float(x) for x in lam)


class LagrangianHessian:
    """Products with the Hessian of the Lagrangian of one mesh (an operator on (n, 3) arrays).

    Parameters
    ----------
    mesh : Mesh
        The point X of the expansion.
    options : RelaxOptions
        Physics of the energy (``kappa_b``, ``H0``, ``method``, ``smoothing``, ADE, penalty or
        exact constraints, ``reduced_area_difference`` for the bilayer-coupling constraint).
    multipliers : sequence of float, optional
        (lambda_A, lambda_V[, lambda_M]) of exact constraints, with ``dJ = sum lambda_i dc_i`` at
        an equilibrium. Default: the least-squares multipliers of the gradient at X
        (:func:`least_squares_multipliers`). Ignored in penalty mode.
    relative_step : float
        s of the difference step ``t = s h / max |D_i|`` (h the mean edge length).

    Attributes
    ----------
    gradient : (n, 3)
        g_L at X: the residual of the equilibrium (zero at an exact one); evaluated on first use,
        like ``constraint_gradients``.
    constraint_gradients : list of (n, 3)
        dc_i at X (empty in penalty mode).
    multipliers : tuple
    """

    def __init__(self, mesh, options, multipliers=None, relative_step: float = DEFAULT_RELATIVE_STEP):
        self.mesh, self.options = mesh, options
        self.bc = options.reduced_area_difference is not None
        self.relative_step = float(relative_step)
        self.edge = math.sqrt(mesh.area / mesh.n_faces)
        self.evaluations = 0
        self.penalty_terms = {}
        if options.penalty:
            t = options.targets(mesh)
            self.penalty_terms = dict(area=t.area, volume=t.volume, c_A=options.c_A, c_V=options.c_V)
        if options.penalty:
            self.multipliers = ()
        elif multipliers is None:
            self.multipliers = least_squares_multipliers(self.base.gradient, self.constraint_gradients,
                                                         vertex_areas(mesh.vertices, mesh.faces))
        else:
            self.multipliers = tuple(float(x) for x in multipliers)
            n_constraints = 3 if self.bc else 2  # area, volume (, M)
            if len(self.multipliers) != n_constraints:
                raise ValueError(f"multipliers must have {n_constraints} values (one per exact "
                                 f"constraint), got {len(self.multipliers)}")

    @functools.cached_property
    def base(self):
        """The evaluation at X, made on first use: the central differences do not need it, so a
        Newton step with given multipliers never pays for it."""
        return self._evaluate(self.mesh.vertices)

    @property
    def constraint_gradients(self) -> list:
        return self._constraints(self.base)

    @property
    def gradient(self) -> np.ndarray:
        return self._lagrangian_gradient(self.base)

    def _evaluate(self, V):
        o = self.options
        self.evaluations += 1
        return energy_and_gradient(self.mesh.with_vertices(V), kappa_b=o.kappa_b, H0=o.H0, method=o.estimator,
                                   solver="direct", mean_curvature_gradient=self.bc, ade_modulus=o.ade_modulus,
                                   reduced_area_difference0=o.reduced_area_difference0, **self.penalty_terms)

    def _constraints(self, ev) -> list:
        if self.options.penalty:
            return []
        return [ev.area_gradient, ev.volume_gradient] + ([ev.mean_curvature_gradient] if self.bc else [])

    def _lagrangian_gradient(self, ev) -> np.ndarray:
        g = ev.gradient
        for lam, c in zip(self.multipliers, self._constraints(ev)):
            g = g - lam * c
        return g

    def lagrangian_gradient(self, V: np.ndarray) -> np.ndarray:
        """g_L (n, 3) at vertex positions ``V`` (n, 3), with the fixed multipliers."""
        return self._lagrangian_gradient(self._evaluate(V))

    def matvec(self, D: np.ndarray) -> np.ndarray:
        """Hess(L) D for a displacement D (n, 3); (n, 3). Two gradient evaluations."""
        D = np.asarray(D, dtype=np.float64)
        size = float(np.abs(D).max())
        if size == 0.0:
            return np.zeros_like(D)
        t = self.relative_step * self.edge / size
        X = self.mesh.vertices
        return (self.lagrangian_gradient(X + t * D) - self.lagrangian_gradient(X - t * D)) / (2.0 * t)

    __matmul__ = matvec
