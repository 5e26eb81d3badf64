"""Search directions of the relaxation: one class per optimizer, behind one small protocol.

:class:`helfrich.optimize.Relaxation` asks its direction object for a direction, for the first
trial step of the line search, and tells it about rejected and accepted steps and when its
memory is stale (a remesh, a homotopy step). Adding an optimizer means writing one class and
registering it in :data:`DIRECTIONS`; the option ``optimizer`` and ``--optimizer`` pick it up.

:class:`LBFGS` (``"lbfgs"``)
    L-BFGS two-loop recursion in the H1 metric B (B^-1 as the scaled initial inverse Hessian),
    pairs of constrained gradients; the metric of the pairs from stored Riesz maps, not new solves.
:class:`Gradient` (``"gradient"``)
    The plain H1 descent of the method paper with an adaptive step: accept and grow it by 1.5,
    or halve it.
:class:`Newton` (``"newton"``)
    Truncated Newton-Krylov: preconditioned conjugate gradients on the Hessian of the Lagrangian
    (:class:`helfrich.hessian.LagrangianHessian`) in the tangent space of the constraints, without
    the rigid motions (which cost no energy, so the Hessian does not resist them), preconditioned
    by the H1 metric projected onto that space, stopped by an Eisenstat-Walker
    forcing term or at negative curvature (Steihaug); the line search starts from the full step.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from .hessian import LagrangianHessian

__all__ = ["Direction", "LBFGS", "Gradient", "Newton", "DIRECTIONS", "make_direction", "RigidMotions"]

NEWTON_MAX_CG = 60  # conjugate-gradient iterations per Newton step (each: two gradient evaluations)
# eigenvalues of the excluded directions' Gram matrix (unit columns) below this fraction of the
# largest are dependent ones and are dropped
GRAM_CUTOFF = 1e-10


class Direction(Protocol):
    """What the relaxation needs from an optimizer.

    ``rigid_free``: whether the relaxation takes the rigid motions out of the gradient, the
    constraints' gradients and every direction (:class:`RigidMotions`). An optimizer whose
    directions nothing else bounds along them needs it (Newton: the Hessian does not resist a
    rigid motion); in the H1 metric of L-BFGS and of the plain descent the mass term M / R0^2
    bounds them already, and their runs are left as they were.
    """

    rigid_free: bool

    def direction(self, run, cg) -> np.ndarray:
        """A direction p (n, 3) for the constrained gradient ``cg`` of ``run``'s current mesh."""

    def first_step(self, h: float, pmax: float, initial_step: float | None) -> float:
        """The line search's first trial step t (vertex moves ``t |p|``); ``h`` is the mean edge,
        ``pmax`` the largest vertex move of p."""

    def rejected(self, t: float) -> None:
        """The line search halved its step to ``t``."""

    def accepted(self, run, trial, cg, new) -> None:
        """The step to ``trial`` (with evaluation ``new``) was taken from ``cg``."""

    def forget(self) -> None:
        """Drop what no longer describes the current mesh."""


class LBFGS:
    """L-BFGS in the H1 metric G, with G (scaled) as the initial inverse Hessian.

    G is the relaxation's Riesz map, B^-1 or, with ``normal_motion``, P B^-1 P (P the
    projection on the vertex normals, renewed every iteration). The two-loop recursion needs
    G y of the newest pair (its scale) and G q for the recursion's q = g - sum_i a_i y_i.
    y is a difference of constrained gradients whose Riesz maps the relaxation computes anyway,
    so G y is the same difference of those maps, and G q = G g - sum_i a_i G y_i: no solve.
    This takes the solves of an iteration from 5 vectors to 3 (the gradient and the two
    constraint gradients); on a refactored metric the stored G y are solved again in one batch.
    With ``normal_motion`` G changes with the normals between the two maps of a difference, so
    G q is solved; the difference still gives the scale (any positive scale is valid, and it is
    a few per cent off) where solves are expensive (the multigrid metric above 700k vertices,
    3.3 s per component at 655k), and G y is solved where they are cheap (the direct factor),
    so that those runs keep their exact iterates.
    """

    name = "lbfgs"
    rigid_free = False

    def __init__(self, memory: int):
        self.memory = memory
        self.s_list: list = []
        self.y_list: list = []
        self.zy_list: list = []  # G y of each pair (None: not known yet)
        self._metric = None  # the metric the stored G y belong to
        self._pending = None  # (point, multipliers, G gc, metric) of the step behind the newest pair

    def direction(self, run, cg) -> np.ndarray:
        exact = run.metric.normals is None  # G the same linear map for every stored G y
        if exact or run.metric.solver.method != "direct":
            self._update_riesz_maps(run, cg, exact)
        else:
            self.zy_list = [None] * len(self.y_list)
        return -_two_loop(cg.gc, cg.zc, self.s_list, self.y_list, self.zy_list, run.metric, exact)

    def _update_riesz_maps(self, run, cg, exact: bool) -> None:
        pending, self._pending = self._pending, None
        if exact and self._metric is not run.metric:  # refactored: every stored G y is stale
            if self.y_list:
                Z = run.metric.solve(np.concatenate(self.y_list, axis=1))
                self.zy_list = [Z[:, 3 * i:3 * i + 3] for i in range(len(self.y_list))]
            self._metric = run.metric
            return
        if pending is not None and self.zy_list and self.zy_list[-1] is None:
            point, lam_old, zc_old, metric_old = pending
            if point is run.current and run.directions is not None and (metric_old is run.metric or not exact):
                # G of gc_new (taken with the old multipliers) from this point's Riesz maps
                z = cg.zc
                for l_new, l_old, zc_i in zip(run.lam, lam_old, run.directions):
                    z = z + (l_new - l_old) * zc_i
                self.zy_list[-1] = z - zc_old
        if exact:
            for i, zy in enumerate(self.zy_list):  # a pair whose step the run did not follow
                if zy is None:
                    self.zy_list[i] = run.metric.solve(self.y_list[i])

    def first_step(self, h, pmax, initial_step):
        return 1.0 if self.s_list else (initial_step or 0.2) * h / pmax

    def rejected(self, t):
        pass

    def accepted(self, run, trial, cg, new):
        # pairs in the metric of the constrained gradients; keep only curvature-positive ones
        gc_new = run.objective_gradient(new)
        for li, a in zip(run.lam, run.constraint_gradients(new)):
            gc_new = gc_new - li * a
        s, y = trial.mesh.vertices - run.mesh.vertices, gc_new - cg.gc
        if np.sum(s * y) > 1e-12 * math.sqrt(np.sum(s * s) * np.sum(y * y)):
            self.s_list.append(s), self.y_list.append(y), self.zy_list.append(None)
            self._pending = (new, tuple(run.lam), cg.zc, run.metric)
            if len(self.s_list) > self.memory:
                self.s_list.pop(0), self.y_list.pop(0), self.zy_list.pop(0)

    def forget(self):
        self.s_list.clear(), self.y_list.clear(), self.zy_list.clear()
        self._pending = None


class Gradient:
    name = "gradient"
    rigid_free = False

    def __init__(self):
        self.step = None

    def direction(self, run, cg) -> np.ndarray:
        return -cg.zc

    def first_step(self, h, pmax, initial_step):
        return self.step if self.step is not None else (initial_step or 0.1) * h / pmax

    def rejected(self, t):
        self.step = t

    def accepted(self, run, trial, cg, new):
        self.step = 1.5 * trial.t

    def forget(self):
        pass


class Newton:
    """Truncated Newton-Krylov steps (see the module docstring).

    Attributes
    ----------
    cg_iterations : list of int
        Conjugate-gradient iterations of every step, for reports and tests.
    """

    name = "newton"
    rigid_free = True

    def __init__(self):
        self.cg_iterations: list = []

    def _preconditioner(self, run, motions: "RigidMotions"):
        """r -> T r projected onto the complement of the excluded directions C,
        (T - T C (C^T T C)^+ C^T T) r (symmetric; it keeps every iterate p with C^T p = 0), with
        T = B^-1 A B^-1, A the lumped mass: the inverse of the biharmonic operator that dominates
        the Hessian at high frequencies, so the CG iterations do not grow as the mesh is refined
        (with T = B^-1 they grow like 1/h).

        C holds the constraints' gradients (the step stays tangent to them) and the rigid motions'
        dual fields (:class:`RigidMotions`): the energy does not change under a translation
        or rotation, so the Hessian has no stiffness against them, and a CG solve on it can return
        a large rigid component. With normal motion that component is not even rigid: a vertex
        that moves only along its normal translates the surface by sliding across it, so the
        triangles shear (measured: a coarse discocyte's volume centroid moved by 0.4 R0 between
        two remeshings, its smallest angle falling from 30 to 11 degrees).
        """
        a = motions.areas  # the lumped vertex areas (n, 1) of this mesh

        def T(r):
            return run.metric.solve(a * run.metric.solve(r))

        cons = [] if run.penalty else list(run.constraint_gradients(run.current))
        cons += motions.duals
        # unit columns, so that one relative cutoff drops what depends on the others (the rotation
        # about an axis of symmetry has no normal field) whatever the units of each
        norms = [np.linalg.norm(c) for c in cons]
        cons = [c / n for c, n in zip(cons, norms) if n > 0]
        TC = [T(c) for c in cons]
        pinv = _pseudo_inverse(np.array([[np.sum(c * z) for z in TC] for c in cons]))

        def apply(r):
            z = T(r)
            mu = pinv @ np.array([np.sum(c * z) for c in cons])
            for m, tc in zip(mu, TC):
                z = z - m * tc
            return z
        return apply

    def direction(self, run, cg) -> np.ndarray:
        hess = LagrangianHessian(run.mesh, run.options, None if run.penalty else run.lam)
        prec = self._preconditioner(run, cg.motions)  # the rigid motions of constrained_gradient
        forcing = min(0.5, max(cg.norm, 0.0))  # quadratic convergence near a minimum
        p = np.zeros_like(cg.gc)
        r = -cg.gc
        z = prec(r)
        d, rz = z.copy(), float(np.sum(r * z))
        rz0 = rz
        for j in range(NEWTON_MAX_CG):
            Hd = hess.matvec(d)
            dHd = float(np.sum(d * Hd))
            if dHd <= 1e-14 * float(np.sum(d * d)) * abs(rz0) / max(float(np.sum(z * z)), 1e-300) or not math.isfinite(dHd):
                # negative curvature (Steihaug): the last positive-curvature iterate, or at the start
                # the preconditioned gradient (the line search scales it)
                self.cg_iterations.append(j)
                return p if j else d
            alpha = rz / dHd
            p += alpha * d
            r -= alpha * Hd
            z = prec(r)
            rz_new = float(np.sum(r * z))
            if rz_new <= forcing**2 * rz0:
                self.cg_iterations.append(j + 1)
                return p
            d = z + (rz_new / rz) * d
            rz = rz_new
        self.cg_iterations.append(NEWTON_MAX_CG)
        return p

    def first_step(self, h, pmax, initial_step):
        return 1.0

    def rejected(self, t):
        pass

    def accepted(self, run, trial, cg, new):
        pass

    def forget(self):
        pass


DIRECTIONS = {"lbfgs": LBFGS, "gradient": Gradient, "newton": Newton}


def make_direction(options) -> Direction:
    """The direction object of ``options.resolved_optimizer``."""
    cls = DIRECTIONS[options.resolved_optimizer]
    return cls(options.memory) if cls is LBFGS else cls()


class RigidMotions:
    """The six rigid motions as a relaxation can make them, on one mesh.

    ``fields`` are (P u)_i for the translations u = e_k and the rotations u = e_k x (X_i - centroid),
    each (n, 3), with P the motion's projection (the metric's: onto the vertex normals with
    ``normal_motion``, else the identity); ``duals`` are ``areas_i (P u)_i``, so that
    ``d . duals[k] = 0`` says that a displacement d has no component along the k-th field in the
    lumped L2 product. The rotation about an axis of symmetry has no normal field: its column of
    the Gram matrix is (nearly) zero, and it is dropped, not divided by.
    """

    def __init__(self, V: np.ndarray, areas: np.ndarray, project):
        """V (n, 3) vertex positions, areas (n,) lumped vertex areas, project: P on (n, 3) arrays."""
        X = V - V.mean(axis=0)
        raw = [np.broadcast_to(e, V.shape) for e in np.eye(3)] + [np.cross(e, X) for e in np.eye(3)]
        self.fields = [project(np.ascontiguousarray(u)) for u in raw]
        self.areas = areas[:, None]
        gram = np.array([[np.sum(self.areas * d * f) for f in self.fields] for d in self.fields])
        scale = np.sqrt(np.maximum(np.diag(gram), 0.0))
        live = scale > GRAM_CUTOFF * scale.max()
        inv = np.where(live, 1.0 / np.where(live, scale, 1.0), 0.0)
        # unit diagonal: one cutoff for all
        self._pinv = inv[:, None] * _pseudo_inverse(gram * np.outer(inv, inv)) * inv[None, :]

    def annihilating(self, G: np.ndarray) -> np.ndarray:
        """G - sum_k mu_k duals[k] (n, 3) with ``(G - ...) . fields[j] = 0`` for every motion j: a
        gradient that does nothing along the rigid motions (for the exact gradient of an energy
        that does not change under them, and without normal motion, mu is rounding)."""
        mu = self._pinv @ np.array([np.sum(G * f) for f in self.fields])
        return G - self.areas * sum(m * f for m, f in zip(mu, self.fields))

    def orthogonal(self, P: np.ndarray) -> np.ndarray:
        """P - sum_k nu_k fields[k] (n, 3) with ``(P - ...) . duals[j] = 0`` for every motion j: a
        displacement without rigid part. Along it an annihilated gradient has the slope of the
        gradient it came from (their difference is a combination of the duals)."""
        nu = self._pinv @ np.array([np.sum(self.areas * f * P) for f in self.fields])
        return P - sum(m * f for m, f in zip(nu, self.fields))

    @property
    def duals(self) -> list:
        """``areas_i fields[k]_i``, each (n, 3) (made on demand: six (n, 3) arrays)."""
        return [self.areas * f for f in self.fields]


def _pseudo_inverse(gram: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of a symmetric positive semidefinite Gram matrix (k, k): eigenvalues below
    GRAM_CUTOFF times the largest belong to dependent columns and are dropped."""
    w, Q = np.linalg.eigh(gram)
    keep = w > GRAM_CUTOFF * w.max()
    return (Q[:, keep] / w[keep]) @ Q[:, keep].T


def _two_loop(g, z, s_list, y_list, zy_list, metric, exact: bool) -> np.ndarray:
    """L-BFGS two-loop recursion with G = ``metric.solve`` (scaled) as the initial inverse
    Hessian; z = G g.

    ``zy_list`` holds G y of every pair (None where unknown). If ``exact`` (the stored maps are
    G's), G q comes from them with no solve; otherwise G q is solved and only the newest G y
    is used, for the scale (solved where unknown or not positive)."""
    if not s_list:
        return z
    q = g.copy()
    alphas = []
    rhos = [1.0 / np.sum(y * s) for s, y in zip(s_list, y_list)]
    for s, y, rho in zip(reversed(s_list), reversed(y_list), reversed(rhos)):
        a = rho * np.sum(s * q)
        alphas.append(a)
        q -= a * y
    s, y = s_list[-1], y_list[-1]
    # the scale s^T y / y^T G y, not the cheaper s^T y / s^T B s, which overshoots: measured
    # 9 line-search trials per iteration instead of ~1.5
    yzy = np.sum(y * zy_list[-1]) if zy_list[-1] is not None else 0.0
    if not (yzy > 0 and math.isfinite(yzy)):
        yzy = np.sum(y * metric.solve(y))
    if exact:  # q = g - sum_i a_i y_i (alphas run newest first)
        zq = z.copy()
        for a, zyi in zip(alphas, reversed(zy_list)):
            zq -= a * zyi
    else:
        zq = metric.solve(q)
    r = (np.sum(s * y) / yzy) * zq
    for (s, y, rho), a in zip(zip(s_list, y_list, rhos), reversed(alphas)):
        b = rho * np.sum(y * r)
        r += (a - b) * s
    return r
