"""Stability of an equilibrium: the lowest eigenvalues of the constrained second variation.

For normal displacements ``delta X_i = u_i n_i`` (n_i the area-weighted vertex normals)
the second variation of the Lagrangian is the quadratic form ``u . K u`` with

    K = N^T Hess(L) N,      (N u)_i = u_i n_i,

(:class:`helfrich.hessian.LagrangianHessian`), and the eigenvalues are those of the
generalized problem ``K u = lambda M u`` in the L2 metric ``int u^2 dA`` (M the consistent P1
mass matrix), restricted to

* the tangent space of the exact constraints: ``dc_i . N u = 0`` for the area, the volume
  (and M in the bilayer-coupling model); none in penalty mode, whose Hessian has the
  penalties' stiffness instead;
* the M-orthogonal complement of the rigid motions' normal fields (three translations
  ``a . n`` and three rotations ``(omega x x) . n``), which cost no energy.

Normal displacements leave out the tangential reparametrisations of the mesh, which move no
point of the continuous surface but do change the discrete energy: they cannot enter the
spectrum. Units: energy / length^4 (kappa_b / R^4 on a sphere of radius R, where
lambda_l = kappa_b (l - 1) l (l + 1) (l + 2) / R^4, multiplicity 2l + 1; see docs/stability.md).

The eigenproblem is solved by LOBPCG (:func:`scipy.sparse.linalg.lobpcg`) on the operator
products, preconditioned by ``kappa_b^-1 B^-1 A B^-1`` with B = K_1 + M / R0^2 the H1 metric
(K_1 the P1 stiffness matrix, A the lumped mass), deflated so that it inverts the biharmonic
part on the complement of the excluded fields: kappa_b Delta^2 dominates the second variation at
high frequency, and this approximates its inverse to a factor of about 2 on a sphere. On the
few fields through which that model couples to the excluded ones, the operator's own inverse is
used instead (a coarse space). The iteration count hardly grows with the mesh. No dense Hessian
is formed.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from .assembly import lumped_mass, mass_matrix, stiffness_matrix
from .errors import SolverError
from .geometry import vertex_normals
from .hessian import LagrangianHessian, balanced_relative_step
from .options import RelaxOptions
from .solvers import SPDSolver
from .validate import finite_number, integer

__all__ = ["StabilityResult", "stability", "NEGATIVE_TOL"]

NEGATIVE_TOL = 1e-3  # eigenvalues below -NEGATIVE_TOL kappa_b / R0^4 count as unstable
DENSE_MAX = 200  # vertices up to which the reduced operator is formed as a matrix (n Hessian products)
ROUND = 5  # LOBPCG iterations between convergence checks of the wanted pairs
# a converged pair: relative residual <= RESIDUAL_TOL, so |d lambda| <= |r|^2 / gap ~ 1e-4 lambda. The
# products' rounding noise sets a floor under LOBPCG's residuals, ~(R0 / h)^5 / s; the balanced step
# (hessian.balanced_relative_step) keeps it near 1e-3 at 163842 vertices, where s = 1e-4 gave 3e-2
RESIDUAL_TOL = 1e-2
# a rotation whose normal field has an L2 norm below ROTATION_TOL R0 sqrt(area) is a symmetry of the
# shape, not a motion the spectrum must leave out (see _ReducedProblem._excluded)
ROTATION_TOL = 1e-2
STAGNATION = 1e-8  # relative change of the wanted eigenvalues between rounds below which they have converged


@dataclass
class StabilityResult:
    """Lowest eigenpairs of the constrained second variation (:func:`stability`).

    Attributes
    ----------
    eigenvalues : (k,) float
        Ascending, energy / length^4 (the Rayleigh quotient ``u.Ku / int u^2 dA``).
    modes : (k, n, 3) float
        Displacements ``u_i n_i`` of the eigenvectors, normalized to ``int u^2 dA = 1``.
    normal_modes : (k, n) float
        Their normal components u.
    n_negative : int
        Eigenvalues below ``-NEGATIVE_TOL kappa_b / R0^4`` (R0 = sqrt(area / 4 pi)): the number of
        independent directions in which the energy decreases at fixed constraints.
    checked : bool
        Whether every returned pair converged (relative residual below ``RESIDUAL_TOL``). When
        False, ``reason`` says why and the eigenvalues are not a verdict.
    residuals : (k,) float
        ``|K u - lambda M u|_{M^-1} / max(|lambda|, kappa_b / R0^4)``.
    multipliers : tuple
        The multipliers of the Lagrangian (lambda_A, lambda_V[, lambda_M]), as in RelaxResult.
    unit : float
        kappa_b / R0^4, the natural scale of the eigenvalues.
    reduced : (k,) float
        ``eigenvalues / unit``, fixed on creation: dimensionless, so it survives a result's
        conversion to other length units even where the eigenvalues themselves under- or overflow
        (a radius of 1e150 makes them 1e-600).
    vertices : int or None
        Vertices of the mesh the eigenpairs were computed on. It differs from the mesh's own
        count where a refinement level of :func:`helfrich.relax_coarse_to_fine` carries the
        verdict of a coarser level (:meth:`on_refinement`); None where it is not recorded.
    """

    eigenvalues: np.ndarray
    modes: np.ndarray
    normal_modes: np.ndarray
    n_negative: int
    checked: bool
    reason: str
    residuals: np.ndarray
    multipliers: tuple
    unit: float
    iterations: int = 0
    gradient_evaluations: int = 0
    wall_time_s: float = 0.0
    vertices: int | None = None
    reduced: np.ndarray = field(init=False)

    def __post_init__(self):
        self.reduced = np.asarray(self.eigenvalues) / self.unit

    @classmethod
    def unchecked(cls, n_vertices: int, reason: str, multipliers: tuple, unit: float, *, k: int = 0,
                  gradient_evaluations: int = 0, wall_time_s: float = 0.0) -> "StabilityResult":
        """A result that is no verdict (``checked=False``): k NaN eigenvalues, zero modes, ``reason``."""
        nan = np.full(k, math.nan)
        return cls(nan, np.zeros((k, n_vertices, 3)), np.zeros((k, n_vertices)), 0, False, reason, nan,
                   tuple(multipliers), unit, 0, gradient_evaluations, wall_time_s, n_vertices)

    @property
    def stable(self) -> bool:
        """Checked and without a negative eigenvalue."""
        return self.checked and self.n_negative == 0

    def on_refinement(self, prolongation, mesh) -> "StabilityResult":
        """This verdict on a refinement of its mesh: the normal modes carried by ``prolongation``
        ((n_fine, n) sparse, e.g. :func:`helfrich.remesh.loop_subdivision_matrix`, or a product of
        several), renormalized to ``int u^2 dA = 1`` along the vertex normals of ``mesh`` (n_fine
        vertices). Eigenvalues, residuals, the verdict and ``vertices`` stay those computed on the
        coarser mesh: the modes are where to look, not eigenvectors of the finer mesh."""
        U = np.asarray(prolongation @ self.normal_modes.T)  # (n_fine, k)
        a = lumped_mass(mesh.vertices, mesh.topology)
        norm = np.sqrt(a @ (U * U))
        U = (U / np.where(norm > 0, norm, 1.0)).T
        normals = vertex_normals(mesh.vertices, mesh.faces)
        return replace(self, modes=U[:, :, None] * normals[None, :, :], normal_modes=U)

    def to_dict(self) -> dict:
        """The summary record: ``{n_negative, lowest, checked, reason, ...}``, JSON-compatible."""
        vals = self.eigenvalues
        return {"checked": bool(self.checked), "n_negative": int(self.n_negative),
                "lowest": [float(x) for x in vals], "unit": float(self.unit),
                "lowest_reduced": [float(x) for x in self.reduced], "reason": self.reason,
                "max_residual": float(np.max(self.residuals)) if len(self.residuals) else math.nan,
                "gradient_evaluations": int(self.gradient_evaluations), "wall_time_s": float(self.wall_time_s),
                "vertices": None if self.vertices is None else int(self.vertices)}


def natural_unit(mesh, kappa_b: float) -> float:
    """kappa_b / R0^4 with R0 = sqrt(area / 4 pi): the scale of the eigenvalues."""
    return kappa_b / math.sqrt(mesh.area / (4 * math.pi)) ** 4


class _NormalOperator:
    """u (n, b) -> N^T Hess(L) N u, with the normals and the Hessian of one mesh."""

    def __init__(self, hess: LagrangianHessian, normals: np.ndarray):
        self.hess, self.normals = hess, normals

    def __call__(self, U: np.ndarray) -> np.ndarray:
        U = np.asarray(U).reshape(self.normals.shape[0], -1)
        out = np.empty_like(U)
        for j in range(U.shape[1]):  # one pair of gradient evaluations per direction
            HD = self.hess.matvec(U[:, j, None] * self.normals)
            out[:, j] = np.einsum("id,id->i", HD, self.normals)
        return out


class _ReducedProblem:
    """The eigenproblem in w = S u, S = diag(a)^(1/2) with a the lumped mass (vertex areas): the
    L2 metric becomes Euclidean and the problem standard, ``P S^-1 K S^-1 P w = lambda w`` with P
    the orthogonal projection off the excluded directions. (LOBPCG with the consistent mass as B
    stalled at relative residuals of 1e-4 to 1e-3 in its Rayleigh-Ritz postprocessing on a
    2562-vertex sphere, however many iterations it ran.)"""

    def __init__(self, mesh, hess: LagrangianHessian, kappa_b: float):
        V, topo = mesh.vertices, mesh.topology
        self.n = mesh.n_vertices
        self.normals = vertex_normals(V, mesh.faces)
        self.a = lumped_mass(V, topo)
        self.s = np.sqrt(self.a)
        self.R0 = math.sqrt(mesh.area / (4 * math.pi))
        self.unit = natural_unit(mesh, kappa_b)
        self.kappa_b = kappa_b
        self.Y = self._excluded(mesh, hess.constraint_gradients)
        self.B = SPDSolver(stiffness_matrix(V, topo) + mass_matrix(V, topo) / self.R0**2, "direct")
        self.normal_op = _NormalOperator(hess, self.normals)

    def _excluded(self, mesh, constraint_gradients) -> np.ndarray:
        """An orthonormal basis (n, c) of what the spectrum must not contain: S^-1 N^T dc_i (so
        that orthogonality to them is ``dc_i . N u = 0``) and S times the rigid motions' normal
        fields, dropping dependent columns.

        A rotation about an axis of symmetry moves no point of the surface off it: its normal
        field vanishes in the continuum, and on a mesh it is discretization error (relative
        L2 norm 2e-4, 5e-5, 1.4e-5 on the v = 0.8 prolate at 2562, 10242, 40962 vertices, 1.7e-3
        on a 2562-vertex icosphere, against 0.19-0.53 for rotations of a (1, 2, 3) ellipsoid).
        Normalized and kept, that error excluded a direction with a large smooth part: one mode
        of a degenerate pair of the prolate (30.067 and 30.071 kappa_b / R0^4 at 40962 vertices)
        was pushed out of the lowest six. So the rotations' normal fields enter through the
        singular vectors of their (n, 3) block whose singular values are at least
        ``ROTATION_TOL`` R0 sqrt(area), the L2 norm of a rotation's field on a shape without
        that symmetry."""
        X, nrm = mesh.vertices - mesh.vertices.mean(axis=0), self.normals
        cols = [np.einsum("id,id->i", c, nrm) / self.s for c in constraint_gradients]
        cols += [self.s * nrm[:, d] for d in range(3)]
        rotations = np.stack([self.s * np.einsum("id,id->i", np.cross(np.eye(3)[d], X), nrm) for d in range(3)], axis=1)
        U, sv, _ = np.linalg.svd(rotations, full_matrices=False)
        keep = sv >= ROTATION_TOL * self.R0 * math.sqrt(mesh.area)
        cols += list(U[:, keep].T)
        Y = np.stack(cols, axis=1)
        Y = Y / np.linalg.norm(Y, axis=0)
        Q, sv, _ = np.linalg.svd(Y, full_matrices=False)
        return Q[:, sv > 1e-8 * sv[0]]

    def project(self, W: np.ndarray) -> np.ndarray:
        return W - self.Y @ (self.Y.T @ W)

    def operator(self, W: np.ndarray) -> np.ndarray:
        """P S^-1 K S^-1 P W for W (n, b)."""
        W = W.reshape(self.n, -1)
        return self.project(self.normal_op(self.project(W) / self.s[:, None]) / self.s[:, None])

    def _inverse_biharmonic(self, R: np.ndarray) -> np.ndarray:
        """T R = S B^-1 A B^-1 S R / kappa_b for R (n, b): the inverse of the biharmonic part, about."""
        return self.s[:, None] * self.B.solve(self.a[:, None] * self.B.solve(self.s[:, None] * R)) / self.kappa_b

    @functools.cached_property
    def _deflation(self):
        """(T Y (n, c), Cholesky factor of Y^T T Y), made on first use (dense solves need neither)."""
        TY = self._inverse_biharmonic(self.Y)
        return TY, sla.cho_factor(self.Y.T @ TY)

    def _deflated(self, R: np.ndarray) -> np.ndarray:
        """T_P R = (T - T Y (Y^T T Y)^-1 Y^T T) R: the inverse of T^-1 on the complement of Y."""
        TY, factor = self._deflation
        return self._inverse_biharmonic(R) - TY @ sla.cho_solve(factor, TY.T @ R)

    @functools.cached_property
    def _coarse(self):
        """(Z (n, r), 1 / |mu| (r,)): an orthonormal basis of span(P T Y) in which the operator is
        diagonal, mu its eigenvalues there (floored at 1e-3 kappa_b / R0^4). 2r Hessian products."""
        Z, sv, _ = np.linalg.svd(self.project(self._deflation[0]), full_matrices=False)
        Z = Z[:, sv > 1e-8 * sv[0]]
        AZ = self.operator(Z)
        mu, Q = np.linalg.eigh(0.5 * (Z.T @ AZ + AZ.T @ Z))
        return Z @ Q, 1.0 / np.maximum(np.abs(mu), 1e-3 * self.unit)

    def preconditioner(self, R: np.ndarray) -> np.ndarray:
        """T_P R + Z |Z^T K Z|^-1 Z^T R, symmetric positive definite on the complement of Y.

        T_P is the exact inverse of the biharmonic model on the complement; on its own it can be a
        poor inverse of the operator in span(P T Y), the fields through which T^-1 couples the
        complement to Y, and the operator's own inverse is used there instead (a coarse space of
        at most c vectors). Why both parts, measured (benchmarks/RESULTS.md, "Stability checks on
        fine meshes"):

        * projecting T R instead (P T P = T_P + a rank-c term) fails where Y is rough, and the
          rank-c term with it: the area gradient's normal component is the discrete
          mean-curvature normal, noisy on an irregular mesh. On icospheres whose vertices slid
          randomly by 0.2 edges the largest eigenvalue of (P T P) K was 9.5, 37 and 139 at 642,
          2562 and 10242 vertices, and 1.0 with T_P. (On relaxed (1, 1, 2) prolates at v = 0.8 it
          was 102, 3800 and 48 000 at 2562, 10242 and 40962 vertices while the rotation about the
          axis was still excluded, see ``_excluded``; LOBPCG stopped above the verdict's
          residual);
        * T_P alone failed where a low mode lay in that span: the two negative modes of the
          saddle of a 3696-vertex torus at v = 0.75 (-30 kappa_b / R0^4), with the axial
          rotation's field still excluded, sat at -0.105 in its preconditioned spectrum, next
          to the positive cluster from 0.43, and LOBPCG did not converge in 200 iterations (14
          with P T P, where they sat at -1.42; 14 with the coarse space). Without that field
          T_P alone converges there too; the coarse space stays as the guard for low modes
          coupled to Y. It costs 2r products once, and on the 40962-vertex prolate the check
          ends at a residual of 2.8e-4 with it and 1.8e-3 without, in 17 iterations each.
        """
        R = R.reshape(self.n, -1)
        Z, inv = self._coarse
        return self._deflated(R) + Z @ (inv[:, None] * (Z.T @ R))

    def linear_operators(self):
        shape = (self.n, self.n)
        return (spla.LinearOperator(shape, matvec=self.operator, matmat=self.operator, dtype=np.float64),
                spla.LinearOperator(shape, matvec=self.preconditioner, matmat=self.preconditioner, dtype=np.float64))

    def solve_dense(self, k: int):
        """The k lowest pairs from the operator's matrix on the complement of the excluded
        directions (n products): for small meshes, where LOBPCG would switch to a dense solver
        that cannot take the constraints."""
        A = self.operator(np.eye(self.n))
        Q = sla.null_space(self.Y.T)  # orthonormal basis of the complement
        lam, V = np.linalg.eigh(Q.T @ (0.5 * (A + A.T)) @ Q)
        return lam[:k], Q @ V[:, :k], 0

    def solve(self, k: int, tol: float, maxiter: int, seed: int):
        """(eigenvalues (k,), vectors w (n, k), LOBPCG iterations) of the k lowest pairs."""
        block = min(k + 4, (self.n - self.Y.shape[1]) // 3)
        if self.n <= DENSE_MAX or self.n < 5 * block:
            return self.solve_dense(k)
        A_op, T_op = self.linear_operators()
        X = np.random.default_rng(seed).standard_normal((self.n, block))
        iterations, previous = 0, None
        while iterations < maxiter:
            # LOBPCG iterates until every block vector converges, and the block's last vectors (there
            # to speed up the wanted ones) may split a cluster and converge slowly: run it in short
            # rounds and stop when the k wanted pairs have converged
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # non-convergence is judged here, from the residuals
                lam, X, rnorm = spla.lobpcg(A_op, X, M=T_op, Y=self.Y, tol=1e-3 * tol * self.unit,
                                            maxiter=min(ROUND, maxiter - iterations), largest=False,
                                            retResidualNormsHistory=True)
            iterations += max(len(rnorm) - 1, 1)
            order = np.argsort(lam)
            lam, X = lam[order], X[:, order]
            scale = np.maximum(np.abs(lam[:k]), self.unit)
            res = np.asarray(rnorm[-1])[order][:k] / scale
            settled = previous is not None and np.all(np.abs(lam[:k] - previous) <= STAGNATION * scale)
            if np.all(res <= tol) or (settled and np.all(res <= RESIDUAL_TOL)):
                break
            previous = lam[:k].copy()
        return lam[:k], X[:, :k], iterations


def _check_request(mesh, k: int) -> int:
    k = integer("k", k, minimum=1)
    room = mesh.n_vertices - 10
    if 3 * k + 10 > mesh.n_vertices:
        raise ValueError(f"k = {k} eigenvalues need a mesh of more than {3 * k + 10} vertices (LOBPCG works on "
                         f"about 3k vectors outside the ~9 excluded fields); this one has {mesh.n_vertices}: "
                         f"ask for k <= {max(room // 3, 1)}, or refine")
    return k


def stability(mesh, options: RelaxOptions | dict | None = None, *, k: int = 12, multipliers=None,
              tol: float = 1e-4, maxiter: int = 200, seed: int = 0,
              relative_step: float | None = None, **changes) -> StabilityResult:
    """The k lowest eigenvalues of the second variation at fixed constraints, with their modes.

    Parameters
    ----------
    mesh : Mesh
        An equilibrium (a relaxed mesh). Elsewhere the result is the spectrum of the Lagrangian
        with least-squares multipliers, which has no physical meaning.
    options : RelaxOptions or dict, optional
        The physics of the energy, as for :func:`helfrich.relax` (``kappa_b``, ``H0``,
        ``method``, ADE, ``constraints``, ``reduced_area_difference`` for the bilayer-coupling
        constraint); keyword ``changes`` apply on top. Use the relaxation's own options: the
        spectrum is that of the energy that was minimized.
    k : int
        Number of eigenpairs (the lowest, ascending).
    multipliers : sequence of float, optional
        The equilibrium's multipliers (``RelaxResult.multipliers``); default least squares.
    tol, maxiter, seed
        LOBPCG tolerance (relative to the scale of the block), iteration limit and the seed of
        its random start.
    relative_step : float, optional
        Difference step of the Hessian products in mean edges (see
        :class:`helfrich.hessian.LagrangianHessian`). Default
        :func:`helfrich.hessian.balanced_relative_step`: 1e-4 up to ~3300 faces, growing with the
        mesh so that the products' rounding does not set a floor above the verdict's residual.

    Returns
    -------
    StabilityResult

    Notes
    -----
    Cost (lumped estimator): LOBPCG with k + 4 vectors needs 13-19 iterations from 642 to 163842
    vertices, each two gradient evaluations per vector: for k = 12 about 550-800 gradient
    evaluations, 0.22 s at 642 vertices and 0.71 s at 2562 (one BLAS thread, 2026-12-24); for
    the k = 6 of ``relax``, 45 s at 163842. Up to 200 vertices the reduced operator is formed as a
    matrix instead.
    Failure (no convergence, a singular matrix) is reported in ``checked=False`` and ``reason``,
    never raised.

    Examples
    --------
    >>> import helfrich
    >>> res = helfrich.stability(helfrich.icosphere(3), k=5, multipliers=(0.0, 0.0))
    >>> res.n_negative, res.checked, bool(abs(res.eigenvalues[0] / 24 - 1) < 0.05)
    (0, True, True)
    """
    started = time.perf_counter()
    opts = RelaxOptions.coerce(options, **changes)
    k = _check_request(mesh, k)
    tol = finite_number("tol", tol, positive=True)
    maxiter = integer("maxiter", maxiter, minimum=1)
    if relative_step is None:
        relative_step = balanced_relative_step(mesh)
    hess = LagrangianHessian(mesh, opts, multipliers, finite_number("relative_step", relative_step, positive=True))
    n, unit = mesh.n_vertices, natural_unit(mesh, opts.kappa_b)
    try:  # the gradient at X, the metric's factor and LOBPCG can all fail on a degenerate mesh
        prob = _ReducedProblem(mesh, hess, opts.kappa_b)
        lam, W, iterations = prob.solve(k, tol, maxiter, seed)
    except (np.linalg.LinAlgError, sla.LinAlgError, ValueError, NotImplementedError, SolverError) as exc:
        return StabilityResult.unchecked(n, f"the stability computation failed: {exc}", hess.multipliers, unit,
                                         k=k, gradient_evaluations=hess.evaluations,
                                         wall_time_s=time.perf_counter() - started)
    W = W / np.linalg.norm(W, axis=0)
    residuals = np.linalg.norm(prob.operator(W) - W * lam, axis=0) / np.maximum(np.abs(lam), unit)
    checked = bool(np.all(np.isfinite(lam)) and np.all(residuals <= RESIDUAL_TOL))
    reason = "" if checked else (f"LOBPCG did not converge in {maxiter} iterations (largest relative residual "
                                 f"{np.nanmax(residuals):.1e} > {RESIDUAL_TOL:g}): the eigenvalues are estimates, "
                                 "not a verdict")
    U = (W / prob.s[:, None]).T  # int u^2 dA = 1 in the lumped metric
    modes = U[:, :, None] * prob.normals[None, :, :]
    return StabilityResult(lam, modes, U, int(np.sum(lam < -NEGATIVE_TOL * unit)), checked, reason, residuals,
                           hess.multipliers, unit, iterations, hess.evaluations, time.perf_counter() - started, n)

