"""Relaxation to equilibrium shapes under exact area and volume constraints.

Each iteration:

1. Evaluate W and dW/dX (:func:`helfrich.energy_and_gradient`), and ``d|S|``, ``d|Omega|``.
2. Riesz map in the surface H^1 metric B = K + M / R0^2 (per component), and Lagrange
   multipliers (lambda_A, lambda_V) that make the direction tangent to the constraints:
   ``g_c = g - lambda_A dA - lambda_V dV`` with ``<dA, B^-1 g_c> = <dV, B^-1 g_c> = 0``.
   The reported gradient norm is the dual norm ``R0 sqrt(g_c . B^-1 g_c) / (8 pi kappa_b)``.
3. Direction: L-BFGS in the B metric (``optimizer="lbfgs"``, default) or the seed's plain
   H^1 descent (``"gradient"``: accept and increase the step, or reject and reduce it).
   With ``normal_motion`` the direction keeps only its component along the vertex
   normals, so vertices do not drift tangentially and triangles do not degenerate.
4. Backtracking line search on W (Armijo), every trial point retracted onto the exact
   constraints; trial steps that fold or crush triangles are rejected.
5. Every ``redistribute_every`` iterations, tangential redistribution of the vertices.

Volume targets far from the start are reached by a homotopy: the constraint moves towards
the target by at most ``volume_rate`` (relative) per iteration; energies are compared only
at fixed constraints, so the accepted steps decrease W monotonically.
"""

from __future__ import annotations

import json
import math
import numbers
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .assembly import mass_matrix, stiffness_matrix
from .constraints import Targets, resolve_targets, retract
from .curvature import DEFAULT_SMOOTHING
from .energy import EnergyTerms, check_parameters, energy
from .errors import MeshError
from .mesh import Mesh
from .geometry import corner_angles, face_normals_and_areas, vertex_normals
from .gradient import energy_and_gradient
from .intersections import self_intersections
from .io import atomic_path
from .remesh import delaunay_flips, fair, max_dihedral_deg, onto_moment_ellipsoid, quality, redistribute_tangentially
from .solvers import SPDSolver

__all__ = ["RelaxResult", "relax", "relax_coarse_to_fine", "STATUSES", "OPTIMIZERS"]

STATUSES = ("converged", "max_iterations", "stalled", "line_search_failed", "non_finite", "mesh_degenerate", "interrupted")
# an energy that stops changing with a dual gradient norm above STALL_GNORM on triangles that
# have collapsed below STALL_ANGLE_DEG has stalled (a fine mesh of an irregular start can keep a
# dual norm near 1 at its converged shape, with good triangles: that is not a stall)
STALL_GNORM = 0.1
STALL_ANGLE_DEG = 5.0
OPTIMIZERS = ("lbfgs", "gradient")
CREASE_DEG = 40.0  # a stalled run on an input with sharper dihedral angles is restarted once ...
FAIRED_DEG = 30.0  # ... from a smooth stand-in (fairing, for non-star-shaped inputs, stops below this)
QUALITY_EVERY = 5  # iterations between checks of the smallest angle (redistribution on demand)
RETRACTION_TOL = 1e-8  # relative constraint residual below which a retracted trial counts as on target
METRIC_EVERY = 10  # iterations between refactorizations of the H1 metric (any SPD metric is valid)


@dataclass
class RelaxResult:
    """Outcome of :func:`relax`.

    ``mesh`` is the last accepted mesh and every figure is computed on it. ``status`` is one
    of ``converged``, ``max_iterations``, ``stalled`` (the energy stopped changing while the
    gradient is still large: a degenerate mesh or a crease), ``line_search_failed``,
    ``non_finite``, ``mesh_degenerate``, ``interrupted``. ``history`` has one dict per iteration.
    """

    mesh: object
    terms: EnergyTerms
    status: str
    message: str
    iterations: int
    wall_time_s: float
    targets: Targets
    history: list = field(default_factory=list)
    quality: dict = field(default_factory=dict)
    gradient_norm: float = math.nan
    relative_energy_change: float = math.nan
    multipliers: tuple = (math.nan, math.nan)
    sigma: np.ndarray | None = None
    H: np.ndarray | None = None
    e_check: float = math.nan
    """e of the final mesh with the other estimator ("regularized" if ``method`` is not):
    their difference estimates the discretization error."""
    warnings: list = field(default_factory=list)
    """Reasons to distrust the result although the status may be ``converged``."""

    @property
    def energy(self) -> float:
        return self.terms.bending

    @property
    def e(self) -> float:
        return self.terms.e

    @property
    def reduced_volume(self) -> float:
        return self.terms.reduced_volume

    @property
    def area_error(self) -> float:
        return self.terms.area / self.targets.area - 1.0

    @property
    def volume_error(self) -> float:
        return self.terms.volume / self.targets.volume - 1.0

    @property
    def converged(self) -> bool:
        return self.status == "converged"


class _Metric:
    """Riesz map of one geometry: B^-1 with B = K + M / R0^2 per component, factored once;
    with ``normal_motion`` the operator is P B^-1 P, P the projection on the vertex normals,
    so directions, multipliers and the dual norm all refer to normal motion."""

    def __init__(self, mesh, R0: float, normal_motion: bool):
        V, t = mesh.vertices, mesh.topology
        B = stiffness_matrix(V, t) + mass_matrix(V, t) / R0**2
        # direct: CG on this K-dominated matrix needs hundreds of iterations (1.9 s per relax
        # iteration at 41k vertices against 0.1 s at 10k). COLAMD: on these matrices it factors
        # 1.15-1.7x and solves 1.1-1.4x faster than MMD on A^T A, with less fill (measured
        # 10k-164k vertices; 164k: 8.0 s against 9.2 s, 37.8M against 45.6M nonzeros)
        self.solver = SPDSolver(B, "direct" if mesh.n_vertices <= 250_000 else "cg", rtol=1e-8, ordering="COLAMD")
        self.normals = vertex_normals(V, mesh.faces) if normal_motion else None

    def project(self, G: np.ndarray) -> np.ndarray:
        """P G for G (n, 3k)."""
        if self.normals is None:
            return G
        n = self.normals
        k = G.shape[1] // 3
        Gr = G.reshape(G.shape[0], k, 3)
        return (np.einsum("ikd,id->ik", Gr, n)[:, :, None] * n[:, None, :]).reshape(G.shape)

    def solve(self, G: np.ndarray) -> np.ndarray:
        return self.project(self.solver.solve(self.project(G)))


def _folded(V_old, V_new, F, min_cos=0.5, min_area_ratio=0.05, old=None) -> bool:
    """A face turned by more than 60 degrees or shrank 20-fold; ``old`` = precomputed
    (normals, areas) of ``V_old``."""
    n_old, a_old = face_normals_and_areas(V_old, F) if old is None else old
    n_new, a_new = face_normals_and_areas(V_new, F)
    if not np.all(np.isfinite(n_new)):
        return True
    return bool(np.einsum("ij,ij->i", n_old, n_new).min() < min_cos or (a_new / a_old).min() < min_area_ratio)


def _inverted(V_old, F_old, V_new, F_new, min_cos=0.5) -> bool:
    """A face of the new mesh (other connectivity allowed) turned more than 60 degrees away from
    the old surface's normal at its corners, or degenerate. The remeshing test: comparing face
    by face with the old mesh rejects every repair of collapsed triangles, whose own normals
    are meaningless (measured: all redistributions of a 6k-vertex box start refused)."""
    n_new, a_new = face_normals_and_areas(V_new, F_new)
    if not (np.all(np.isfinite(n_new)) and a_new.min() > 0):
        return True
    nv = vertex_normals(V_old, F_old)[F_new].sum(axis=1)
    nv /= np.linalg.norm(nv, axis=1)[:, None]
    return bool(np.einsum("ij,ij->i", nv, n_new).min() < min_cos)


def _atomic_save_npz(path: Path, **arrays) -> None:
    with atomic_path(path, suffix=".npz") as tmp:  # np.savez appends .npz to other names
        np.savez(tmp, **arrays)


def relax(mesh, *, kappa_b=1.0, H0=0.0, area=None, volume=None, reduced_volume=None, area_fraction=None,
          volume_fraction=None, method: str = "lumped", smoothing: float = DEFAULT_SMOOTHING,
          optimizer: str = "lbfgs", max_iter: int = 2000, gtol: float = 1e-4, ftol: float = 1e-9,
          normal_motion: bool = True, redistribute_every: int = 25, volume_rate: float = 0.01,
          memory: int = 10, callback=None, checkpoint=None, checkpoint_every: int = 50, resume=None,
          progress_every: int = 0, log=print, constraints: str = "exact", c_A: float = 0.0,
          c_V: float = 0.0, remesh: bool = True, max_step: float = 0.3,
          initial_step: float | None = None, _restarted: bool = False) -> RelaxResult:
    """Relax ``mesh`` to an equilibrium of W = 2 kappa_b int (H - H0)^2 at fixed area and volume.

    Parameters
    ----------
    mesh : Mesh
        Closed starting shape. The result keeps its connectivity.
    kappa_b : float
        Bending modulus (> 0).
    H0 : float
        Spontaneous mean curvature (1/length), sign of H; Seifert's c0 = 2 H0 R0.
    area, area_fraction : float, optional
        Target area A0, absolute or as a fraction of the input area (default: input area).
    volume, volume_fraction, reduced_volume : float, optional
        Target volume (at most one): absolute, fraction of the input volume, or reduced
        volume v in (0, 1] at the target area (default: input volume).
    method, smoothing
        Curvature discretization minimized (see :func:`helfrich.mean_curvature`). The
        default ``"lumped"`` (vertex dihedral formula) is *coercive*: mesh-scale wrinkles
        raise its energy. The regularized estimator smooths such wrinkles away and, when
        minimized, lets the optimizer create them (measured: e 52 % below Seifert's value for
        a v = 0.7 discocyte at 2.5k vertices), so it serves as the cross-check
        ``RelaxResult.e_check`` of the final mesh rather than as the minimized energy.
    optimizer : {"lbfgs", "gradient"}
        L-BFGS in the H^1 metric (default) or the seed's plain H^1 descent.
    max_iter : int
        Iterations (each one gradient evaluation plus a line search).
    gtol : float
        Stop when the dual norm of the constrained gradient, ``R0 |g_c|_{B^-1} / (8 pi kappa_b)``,
        falls below ``gtol`` ...
    ftol : float
        ... or the relative change of W over the last 10 iterations is below ``ftol``, with
        the constraints at their targets.
    normal_motion : bool
        Move vertices along their normals only (tangential motion is left to the
        redistribution step).
    redistribute_every : int
        Iterations between tangential redistributions (0: never).
    volume_rate : float
        Largest relative change of the volume constraint per iteration during the homotopy.
    callback : callable(iteration, mesh, record) -> bool or None, optional
        Called after every iteration; returning True stops with status ``interrupted``.
    checkpoint : path, optional
        ``.npz`` file rewritten atomically every ``checkpoint_every`` iterations and at the end;
        pass it as ``resume`` to continue.
    resume : path, optional
        Continue from a checkpoint (vertices, homotopy state, history).
    progress_every : int
        Log one line every so many iterations (0: silent).
    constraints : {"exact", "penalty"}
        "exact" (default): area and volume held at their targets by Lagrange multipliers and
        a Newton retraction. "penalty": the seed's c_A (``|S|`` - A0)^2 + c_V (``|Omega|`` - V0)^2
        added to W instead (targets met only approximately, the more so the stiffer c).
    c_A, c_V : float
        Penalty stiffnesses for ``constraints="penalty"``.
    remesh : bool
        Delaunay edge flips (vertices kept, connectivity changed): three rounds of flips and
        redistribution before starting for inputs with angles below 20 degrees (and flips with
        every later redistribution for them), and flips for other meshes whenever their smallest
        angle has fallen below 15 degrees; the smallest angle is checked every 5 iterations so
        that redistribution and flips run early when triangles collapse. With ``remesh``, a run
        that *stalls* on an input with creases sharper than 40 degrees (a box, a coarse
        polyhedron) is restarted once, with the same targets (taken from the input), from the
        input projected onto its moment ellipsoid (:func:`helfrich.remesh.onto_moment_ellipsoid`,
        star-shaped inputs) or with its creases rounded off by implicit fairing
        (:func:`helfrich.remesh.fair`), and says so in its message. Intended sharp features of
        a start (an invagination) are kept unless they stall the run.
        The returned mesh then has new faces on the same vertex numbering.
    max_step : float
        Largest vertex displacement per iteration, in mean edge lengths (> 0). Larger values
        are safe (steps that fold triangles or raise the energy are halved) but waste trials.
    initial_step : float, optional
        First trial step, in mean edge lengths (default 0.2 for L-BFGS, 0.1 for the descent),
        capped by ``max_step``.

    Returns
    -------
    RelaxResult

    Examples
    --------
    >>> import helfrich
    >>> start = helfrich.ellipsoid(1, 1, 1.6, resolution=2)
    >>> res = helfrich.relax(start, reduced_volume=0.9, max_iter=300)
    >>> res.status, round(res.reduced_volume, 4)
    ('converged', 0.9)
    """
    arguments = dict(locals())  # as given, for the one restart of a stalled creased start
    t_start = time.perf_counter()
    kappa_b, H0, *_ = check_parameters(kappa_b, H0)
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose one of {', '.join(OPTIMIZERS)}")
    if int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    for name, val in (("max_step", max_step), ("initial_step", initial_step)):
        if val is not None and not (isinstance(val, numbers.Real) and not isinstance(val, bool) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive number of mean edge lengths, got {val!r}")
    if not (0 < volume_rate <= 0.5):
        raise ValueError(f"volume_rate must be in (0, 0.5], got {volume_rate}")
    targets = resolve_targets(mesh, area=area, volume=volume, reduced_volume=reduced_volume,
                              area_fraction=area_fraction, volume_fraction=volume_fraction)
    if constraints not in ("exact", "penalty"):
        raise ValueError(f"constraints must be 'exact' or 'penalty', got {constraints!r}")
    penalty = constraints == "penalty"
    if penalty:
        check_parameters(kappa_b, H0, targets.area, targets.volume, c_A, c_V)
        if c_A <= 0 and c_V <= 0:
            raise ValueError("constraints='penalty' needs c_A > 0 and/or c_V > 0")
    history: list = []
    X = mesh
    if not penalty and not math.isclose(X.area, targets.area, rel_tol=1e-12):
        # reach the target area by a uniform scaling (exact, keeps the shape and v); a homotopy
        # in area and volume together can drive v past 1 and empty the constraint set
        c = X.vertices.mean(axis=0)
        X = X.with_vertices(c + math.sqrt(targets.area / X.area) * (X.vertices - c))
    irregular_input = remesh and resume is None and quality(X)["min_angle_deg"] < 20.0
    if irregular_input:
        # poor input triangles (slivers, caps): Delaunay flips and tangential redistribution,
        # which keep the vertices on the input surface to first order
        for _ in range(3):
            X, _ = delaunay_flips(X)
            X = redistribute_tangentially(X, sweeps=3)
        X, _ = delaunay_flips(X)
    A_t, V_t = targets.area if not penalty else X.area, X.volume  # homotopy state: current constraint values
    it0 = 0
    if resume is not None:
        ck = np.load(resume, allow_pickle=False)
        if ck["vertices"].shape != mesh.vertices.shape or ck["faces"].shape != mesh.faces.shape:
            raise MeshError(f"checkpoint '{resume}' belongs to a mesh with other connectivity "
                            f"({ck['vertices'].shape[0]} vertices, {ck['faces'].shape[0]} faces)")
        # edge flips may have changed the connectivity on the same vertices
        X = mesh.with_vertices(ck["vertices"]) if np.array_equal(ck["faces"], mesh.faces) else Mesh(ck["vertices"], ck["faces"])
        A_t, V_t = float(ck["A_t"]), float(ck["V_t"])
        it0 = int(ck["iteration"])
        history = json.loads(str(ck["history"]))
    R0 = math.sqrt(targets.area / (4 * math.pi))
    kw = dict(kappa_b=kappa_b, H0=H0, method=method, smoothing=smoothing)
    scale = 8 * math.pi * kappa_b

    def at_target():
        return penalty or (A_t == targets.area and V_t == targets.volume)

    pen = dict(area=targets.area, volume=targets.volume, c_A=c_A, c_V=c_V) if penalty else {}

    def evaluate(m):
        return energy_and_gradient(m, **kw, **pen)

    def objective(m):
        return energy(m, **kw, **pen).total

    directions = None  # smooth constraint-correction fields (H1 representers of dA, dV)

    def place(m):  # onto the constraints (exact mode); penalties need no retraction
        return (m, 0.0) if penalty else retract(m, A_t, V_t, directions=directions)

    step_scale = [1.0]  # shrinks when a homotopy step folds the mesh

    def advance_homotopy():
        nonlocal A_t, V_t
        r = volume_rate * step_scale[0]
        A_t = targets.area if abs(A_t - targets.area) <= r * A_t else A_t + math.copysign(r * A_t, targets.area - A_t)
        V_t = targets.volume if abs(V_t - targets.volume) <= r * V_t else V_t + math.copysign(r * V_t, targets.volume - V_t)

    def save_checkpoint(m, iteration):
        if checkpoint is not None:
            _atomic_save_npz(Path(checkpoint), vertices=m.vertices, faces=m.faces, A_t=A_t, V_t=V_t,
                             iteration=iteration, history=json.dumps(history),
                             targets=np.array([targets.area, targets.volume]))

    status, message = "max_iterations", f"reached max_iter = {max_iter} iterations"
    X, _ = place(X)
    cur = evaluate(X)
    s_list: list = []
    y_list: list = []
    step = None  # gradient optimizer's adaptive step / first L-BFGS scaling
    gnorm = rel_change = math.nan
    lam = (math.nan, math.nan)
    it = it0
    metric, metric_it = None, it0
    # the sparse factor costs ~n^1.5 against ~n for an iteration: refactor less often on large
    # meshes so that its share stays the same (every 10 iterations up to 40k vertices, 20 at 160k)
    metric_every = max(METRIC_EVERY, int(round(METRIC_EVERY * math.sqrt(X.n_vertices / 40_000))))
    try:
        for it in range(it0 + 1, it0 + max_iter + 1):
            if metric is None or it - metric_it >= metric_every:  # any SPD metric is valid: refactor now and then
                metric, metric_it = _Metric(X, R0, normal_motion), it
            elif normal_motion:
                metric.normals = vertex_normals(X.vertices, X.faces)
            if not at_target():
                ZC = metric.solve(np.concatenate([cur.area_gradient, cur.volume_gradient], axis=1))
                directions = (ZC[:, 0:3], ZC[:, 3:6])
                A_prev, V_prev = A_t, V_t
                for _ in range(6):  # a step that folds the mesh is halved, up to 6 times
                    advance_homotopy()
                    Xn, res = place(X)
                    if res <= RETRACTION_TOL and not _folded(X.vertices, Xn.vertices, X.faces):
                        break
                    A_t, V_t = A_prev, V_prev
                    step_scale[0] *= 0.5
                else:
                    status, message = "mesh_degenerate", "constraint homotopy step folded the mesh even when shortened 64x"
                    break
                X, cur = Xn, evaluate(Xn)
                s_list.clear(), y_list.clear()
            W, g = (cur.total, cur.gradient) if penalty else (cur.terms.bending, cur.bending_gradient)
            if not (np.isfinite(W) and np.all(np.isfinite(g))):
                status, message = "non_finite", "energy or gradient is not finite"
                break
            Z = metric.solve(np.concatenate([g, cur.area_gradient, cur.volume_gradient], axis=1))
            Zg, ZA, ZV = Z[:, 0:3], Z[:, 3:6], Z[:, 6:9]
            directions = (ZA, ZV)
            gA, gV = cur.area_gradient, cur.volume_gradient
            gram = np.array([[np.sum(gA * ZA), np.sum(gA * ZV)], [np.sum(gV * ZA), np.sum(gV * ZV)]])
            lam = (0.0, 0.0) if penalty else tuple(np.linalg.solve(gram, [np.sum(gA * Zg), np.sum(gV * Zg)]))
            gc = g - lam[0] * gA - lam[1] * gV
            zc = Zg - lam[0] * ZA - lam[1] * ZV
            gnorm = R0 * math.sqrt(max(np.sum(gc * zc), 0.0)) / scale
            rel_change = (abs(history[-10]["energy"] - W) / max(abs(W), 1e-300)
                          if len(history) >= 10 and history[-10].get("at_target") else math.nan)
            if (at_target() and gnorm >= gtol and rel_change < ftol and gnorm > STALL_GNORM
                    and np.degrees(corner_angles(X.vertices, X.faces).min()) < STALL_ANGLE_DEG):
                status = "stalled"
                message = (f"the energy changed by {rel_change:.1e} over 10 iterations but the dual gradient norm is "
                           f"{gnorm:.2e}: collapsed triangles or a crease the mesh cannot relax; start from a "
                           "smoother shape, or refine")
                break
            if at_target() and (gnorm < gtol or rel_change < ftol):
                status = "converged"
                message = (f"dual gradient norm {gnorm:.3e} < gtol {gtol:g}" if gnorm < gtol
                           else f"relative energy change {rel_change:.3e} over 10 iterations < ftol {ftol:g}")
                break
            # --- direction
            if optimizer == "lbfgs":
                p = -_two_loop(gc, zc, s_list, y_list, metric)
            else:
                p = -zc
            slope = float(np.sum(gc * p))
            if slope >= 0:  # not a descent direction any more: restart from the Riesz gradient
                s_list.clear(), y_list.clear()
                p = -zc
                slope = float(np.sum(gc * p))
            # --- step: at most a fraction of the mean edge per iteration
            h = math.sqrt(X.area / X.n_faces)
            pmax = float(np.linalg.norm(p, axis=1).max())
            t_cap = max_step * h / pmax
            if optimizer == "lbfgs":
                t = 1.0 if s_list else (initial_step or 0.2) * h / pmax
            else:
                t = step if step is not None else (initial_step or 0.1) * h / pmax
            t = min(t, t_cap)
            accepted = False
            old = face_normals_and_areas(X.vertices, X.faces)  # the same for every trial
            for _ in range(30):
                Xn, res = place(X.with_vertices(X.vertices + t * p))
                # a trial the Newton retraction cannot bring back onto the constraints (a step
                # far beyond the linearisation) is rejected like a folding one
                if res <= RETRACTION_TOL and not _folded(X.vertices, Xn.vertices, X.faces, old=old):
                    Wn = objective(Xn)
                    if np.isfinite(Wn) and Wn <= W + 1e-4 * t * slope:
                        accepted = True
                        break
                t *= 0.5
                if optimizer == "gradient":
                    step = t
            if not accepted:
                if not at_target():
                    continue
                status, message = "line_search_failed", "no step decreased the energy (30 halvings)"
                break
            new = evaluate(Xn)
            if optimizer == "lbfgs":
                # pairs in the metric of the constrained gradients; keep only curvature-positive ones
                gA2, gV2 = new.area_gradient, new.volume_gradient
                g_new = new.gradient if penalty else new.bending_gradient
                gc_new = g_new - lam[0] * gA2 - lam[1] * gV2
                s, y = Xn.vertices - X.vertices, gc_new - gc
                if np.sum(s * y) > 1e-12 * math.sqrt(np.sum(s * s) * np.sum(y * y)):
                    s_list.append(s), y_list.append(y)
                    if len(s_list) > memory:
                        s_list.pop(0), y_list.pop(0)
            else:
                step = 1.5 * t
            X, cur = Xn, new
            W_before_redistribution = None
            due = redistribute_every and (it % redistribute_every == 0 or (
                it % QUALITY_EVERY == 0 and np.degrees(corner_angles(X.vertices, X.faces).min()) < 10.0))
            if due:  # on schedule, or early when triangles are collapsing
                Xr = redistribute_tangentially(X)
                nflips = 0
                # flips change the lumped energy by up to ~1e-2 (connectivity dependence) and break
                # the symmetry of structured meshes: on good inputs only once triangles degrade
                if remesh and (irregular_input or quality(Xr)["min_angle_deg"] < 15.0):
                    Xr, nflips = delaunay_flips(Xr, max_passes=3)
                Xr, res = place(Xr)
                if res <= RETRACTION_TOL and not _inverted(X.vertices, X.faces, Xr.vertices, Xr.faces):
                    W_before_redistribution = cur.total if penalty else cur.terms.bending
                    X, cur = Xr, evaluate(Xr)
                    s_list.clear(), y_list.clear()
                    if nflips:  # new connectivity: new metric
                        metric = None
            rec = {"iteration": it, "energy": cur.total if penalty else cur.terms.bending, "e": cur.terms.e,
                   "reduced_volume": cur.terms.reduced_volume, "area": cur.terms.area, "volume": cur.terms.volume,
                   "gradient_norm": gnorm, "step": t, "at_target": at_target(),
                   "lambda_area": lam[0], "lambda_volume": lam[1], "time_s": time.perf_counter() - t_start,
                   "energy_before_redistribution": W_before_redistribution}
            if it % 10 == 0 or it == it0 + 1:
                rec.update(quality(X))
            history.append(rec)
            if progress_every and it % progress_every == 0:
                log(f"it {it:5d}  W {rec['energy']:.8g}  e {rec['e']:.6f}  v {rec['reduced_volume']:.6f}  "
                    f"|g| {gnorm:.2e}  step {t:.2e}")
            if checkpoint is not None and it % checkpoint_every == 0:
                save_checkpoint(X, it)
            if callback is not None and callback(it, X, rec):
                status, message = "interrupted", "stopped by the callback"
                break
        else:
            it = it0 + max_iter
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted (Ctrl-C); the last accepted mesh is returned"
    save_checkpoint(X, it)
    if status == "stalled" and remesh and resume is None and not _restarted and max_dihedral_deg(mesh) > CREASE_DEG:
        # a creased start that still ends in collapsed triangles: a start is only a guess and
        # the targets come from the input, so restart once from a smooth stand-in. The moment
        # ellipsoid keeps the proportions and is smooth at every resolution; fairing rounds a
        # box's edges over ~2h only (measured: not enough at 6k vertices)
        smooth, star = onto_moment_ellipsoid(mesh)
        how = "projected onto its moment ellipsoid" if star else "with its creases faired"
        again = relax(**{**arguments, "mesh": smooth if star else fair(mesh, max_dihedral=FAIRED_DEG)[0],
                         "area": targets.area, "volume": targets.volume, "reduced_volume": None,
                         "area_fraction": None, "volume_fraction": None, "_restarted": True})
        again.message += (f" (restarted from the input {how}, after the first attempt stalled "
                          f"at e = {energy(X, kappa_b, H0, method=method, smoothing=smoothing).e:.4f} in {len(history)} iterations)")
        again.wall_time_s += time.perf_counter() - t_start
        return again
    terms = energy(X, kappa_b, H0, method=method, smoothing=smoothing, **pen)
    check = energy(X, kappa_b, H0, method="regularized" if method != "regularized" else "lumped", smoothing=smoothing)
    q = quality(X)
    return RelaxResult(
        mesh=X, terms=terms, status=status, message=message, iterations=len(history),
        wall_time_s=time.perf_counter() - t_start, targets=targets, history=history, quality=q,
        gradient_norm=gnorm, relative_energy_change=rel_change, multipliers=lam, sigma=cur.sigma, H=cur.state.kappa,
        e_check=check.e, warnings=_result_warnings(terms.e, check.e, q, self_intersections(X).shape[0]),
    )


DISAGREEMENT = 0.02


def _result_warnings(e, e_check, q, n_crossing: int = 0) -> list:
    """Honest flags: estimators that disagree point at a mesh that cannot resolve the shape
    (creases left from a sharp-edged start, necks narrower than a few triangles); crossing
    faces mean the membrane passes through itself (the local fold checks cannot see that)."""
    out = []
    if n_crossing:
        out.append(f"the surface intersects itself ({n_crossing} pairs of crossing faces, see "
                   "helfrich.intersections.self_intersections): the result is not an embedded membrane")
    if math.isfinite(e_check) and abs(e_check / e - 1) > DISAGREEMENT:
        out.append(f"the two curvature estimators disagree by {100 * abs(e_check / e - 1):.1f} % on the result "
                   f"(e {e:.4f}, check {e_check:.4f}): the mesh does not resolve the shape (creases or narrow "
                   "necks); refine it or start from a smoother shape")
    if q["min_angle_deg"] < 10.0:
        out.append(f"smallest triangle angle {q['min_angle_deg']:.1f} degrees: curvature on such triangles is unreliable")
    return out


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


def relax_coarse_to_fine(mesh, *, levels: int = 2, accuracy: float | None = None, log=print, **kwargs):
    """Relax ``mesh``, then Loop-subdivide and relax again, up to ``levels`` refinements.

    The energy converges at second order in h, so the error of level L is estimated from
    two levels as ``|e_L - e_(L-1)|`` / 3 (Richardson). With ``accuracy`` (relative, e.g. 0.01
    for 1 %) refinement stops as soon as that estimate is below it: a user asking for 1 %
    gets the coarsest mesh that delivers it. Targets (area, volume, reduced volume, ...) are
    resolved once on the input so every level solves the same problem.

    Returns the last level's :class:`RelaxResult`, with ``levels`` (list of per-level dicts:
    vertices, e, iterations, seconds, error_estimate) attached.
    """
    from .remesh import loop_subdivide

    if levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    if accuracy is not None and not accuracy > 0:
        raise ValueError(f"accuracy must be > 0, got {accuracy}")
    t = resolve_targets(mesh, area=kwargs.pop("area", None), volume=kwargs.pop("volume", None),
                        reduced_volume=kwargs.pop("reduced_volume", None),
                        area_fraction=kwargs.pop("area_fraction", None), volume_fraction=kwargs.pop("volume_fraction", None))
    per_level = []
    res = None
    current = mesh
    for level in range(levels + 1):
        res = relax(current, area=t.area, volume=t.volume, **kwargs)
        est = abs(res.e - per_level[-1]["e"]) / 3.0 / res.e if per_level else math.nan
        per_level.append({"level": level, "vertices": res.mesh.n_vertices, "e": res.e, "status": res.status,
                          "iterations": res.iterations, "seconds": res.wall_time_s, "error_estimate": est})
        if log:
            log(f"level {level}: {res.mesh.n_vertices} vertices, e = {res.e:.6f}, {res.status}, "
                f"{res.iterations} iterations, {res.wall_time_s:.1f} s" + (f", error ~ {est:.1e}" if per_level[1:] else ""))
        if res.status not in ("converged", "max_iterations") or level == levels:
            break
        if accuracy is not None and est < accuracy:
            break
        current = loop_subdivide(res.mesh)
    res.levels = per_level
    return res
