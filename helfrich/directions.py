"""Search directions of the relaxation: one class per optimizer, behind one small protocol.

:class:`helfrich.optimize.Relaxation` asks its direction object for a direction, for the first
trial step of the line search, and tells it about rejected and accepted steps and when its
memory is stale (a remesh, a homotopy step). Adding an optimizer means writing one class and
registering it in :data:`DIRECTIONS`; the option ``optimizer`` and ``--optimizer`` pick it up.

:class:`LBFGS` (``"lbfgs"``)
    L-BFGS two-loop recursion in the H1 metric B (B^-1 as the scaled initial inverse Hessian),
    pairs of constrained gradients.
:class:`Gradient` (``"gradient"``)
    The plain H1 descent of the method paper with an adaptive step: accept and grow it by 1.5,
    or halve it.
:class:`Newton` (``"newton"``)
    Truncated Newton-Krylov: preconditioned conjugate gradients on the Hessian of the Lagrangian
    (:class:`helfrich.hessian.LagrangianHessian`) in the tangent space of the constraints,
    preconditioned by the H1 metric projected onto that space, stopped by an Eisenstat-Walker
    forcing term or at negative curvature (Steihaug); the line search starts from the full step.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from .geometry import vertex_areas
from .hessian import LagrangianHessian

__all__ = ["Direction", "LBFGS", "Gradient", "Newton", "DIRECTIONS", "make_direction"]

NEWTON_MAX_CG = 60  # conjugate-gradient iterations per Newton step (each: two gradient evaluations)


class Direction(Protocol):
    """What the relaxation needs from an optimizer."""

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
    name = "lbfgs"

    def __init__(self, memory: int):
        self.memory = memory
        self.s_list: list = []
        self.y_list: list = []

    def direction(self, run, cg) -> np.ndarray:
        return -_two_loop(cg.gc, cg.zc, self.s_list, self.y_list, run.metric)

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
            self.s_list.append(s), self.y_list.append(y)
            if len(self.s_list) > self.memory:
                self.s_list.pop(0), self.y_list.pop(0)

    def forget(self):
        self.s_list.clear(), self.y_list.clear()


class Gradient:
    name = "gradient"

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

    def __init__(self):
        self.cg_iterations: list = []

    def _preconditioner(self, run):
        """r -> T r projected onto the constraints' tangent space, (T - T C (C^T T C)^-1 C^T T) r
        (symmetric; it keeps the iterates tangent), with T = B^-1 A B^-1, A the lumped mass: the
        inverse of the biharmonic operator that dominates the Hessian at high frequencies, so the
        CG iterations do not grow as the mesh is refined (with T = B^-1 they grow like 1/h)."""
        a = vertex_areas(run.mesh.vertices, run.mesh.faces)[:, None]

        def T(r):
            return run.metric.solve(a * run.metric.solve(r))

        cons = [] if run.penalty else run.constraint_gradients(run.current)
        TC = [T(c) for c in cons]
        gram = np.array([[np.sum(c * z) for z in TC] for c in cons]) if cons else None

        def apply(r):
            z = T(r)
            if cons:
                mu = np.linalg.solve(gram, [np.sum(c * z) for c in cons])
                for m, tc in zip(mu, TC):
                    z = z - m * tc
            return z
        return apply

    def direction(self, run, cg) -> np.ndarray:
        hess = LagrangianHessian(run.mesh, run.options, None if run.penalty else run.lam)
        prec = self._preconditioner(run)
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
    """The direction object of ``options.optimizer``."""
    cls = DIRECTIONS[options.optimizer]
    return cls(options.memory) if cls is LBFGS else cls()


def _two_loop(g, z, s_list, y_list, metric) -> np.ndarray:
    """L-BFGS two-loop recursion with B^-1 (scaled) as the initial inverse Hessian; z = B^-1 g."""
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
    # s^T y / y^T B^-1 y costs a solve, but the cheaper s^T y / s^T B s overshoots: measured
    # 9 line-search trials per iteration instead of ~1.5
    gamma = np.sum(s * y) / np.sum(y * metric.solve(y))
    r = gamma * metric.solve(q)
    for (s, y, rho), a in zip(zip(s_list, y_list, rhos), reversed(alphas)):
        b = rho * np.sum(y * r)
        r += (a - b) * s
    return r
