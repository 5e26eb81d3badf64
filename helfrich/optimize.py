"""Relaxation to equilibrium shapes under exact area and volume constraints.

Each iteration:

1. Evaluate W and dW/dX (:func:`helfrich.energy_and_gradient`), and ``d|S|``, ``d|Omega|``.
2. With the Newton direction, the rigid motions taken out of g, dA and dV
   (:class:`helfrich.directions.RigidMotions`: each then does nothing along them); the Riesz
   map in the surface H^1 metric B = K + M / R0^2 (per component), and Lagrange
   multipliers (lambda_A, lambda_V) that make the direction tangent to the constraints:
   ``g_c = g - lambda_A dA - lambda_V dV`` with ``<dA, B^-1 g_c> = <dV, B^-1 g_c> = 0``.
   The reported gradient norm is the dual norm ``R0 sqrt(g_c . B^-1 g_c) / (8 pi kappa_b)``.
3. Direction (:mod:`helfrich.directions`, one class per optimizer): L-BFGS in the B metric
   (``optimizer="lbfgs"``, the default on a fixed mesh), truncated Newton-Krylov on the Hessian
   of the Lagrangian (``"newton"``, the default on an adaptive mesh) or the plain H^1 descent of
   the original method (``"gradient"``: accept and increase the step, or reject and reduce it).
   With ``normal_motion`` the direction keeps only its component along the vertex
   normals, so vertices do not drift tangentially and triangles do not degenerate.
4. Backtracking line search on W (Armijo), every trial point retracted onto the exact
   constraints; trial steps that fold or crush triangles are rejected.
5. Every ``redistribute_every`` iterations, tangential redistribution of the vertices.

Volume targets far from the start are reached by a homotopy: the constraint moves towards
the target by at most ``volume_rate`` (relative) per iteration; energies are compared only
at fixed constraints, so the accepted steps decrease W monotonically.

The loop is the object :class:`Relaxation`, one method per step; :func:`relax` builds it
from a :class:`~helfrich.options.RelaxOptions` and owns the one restart of a stalled creased
start; :func:`relax_coarse_to_fine` refines.
"""

from __future__ import annotations

import json
import logging
import math
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .adapt import AdaptReport, adapt, out_of_band, target_edge_lengths
from .assembly import mass_matrix, stiffness_matrix
from .branches import classify_shape, find_neck, limit_energy
from .constraints import Targets, retract
from .directions import Newton, RigidMotions, make_direction
from .energy import EnergyTerms, ade_energy, energy
from .errors import CheckpointError, MeshError, SolverError
from .geometry import (corner_angles, edge_lengths, face_normals_and_areas, reduced_area_difference, vertex_areas,
                       vertex_normals)
from .gradient import energy_and_gradient
from .interrupts import deferred_interrupts
from .intersections import self_intersections
from .io import atomic_path
from .mesh import Mesh
from .options import OPTIMIZERS, RelaxOptions
from .remesh import (
    delaunay_flips,
    fair,
    loop_subdivide,
    loop_subdivision_matrix,
    max_dihedral_deg,
    onto_moment_ellipsoid,
    quality,
    redistribute_implicitly,
    redistribute_tangentially,
)
from .solvers import SPDSolver, stiffness_solver_method
from .spectrum import StabilityResult, natural_unit, stability
from .validate import finite_number, integer

__all__ = ["RelaxResult", "Relaxation", "relax", "relax_coarse_to_fine", "cross_check_method", "STATUSES", "OPTIMIZERS"]

logger = logging.getLogger(__name__)

CYCLE_DROP = 5e-3  # relative fall of e between remeshing events that, repeated, makes a cycle
STATUSES = ("converged", "saddle", "budded", "max_iterations", "stalled", "line_search_failed", "non_finite",
            "mesh_degenerate", "self_intersecting", "solver_failed", "interrupted")
# an energy that stops changing with a dual gradient norm above STALL_GNORM on triangles that
# have collapsed below STALL_ANGLE_DEG has stalled (a fine mesh of an irregular start can keep a
# dual norm near 1 at its converged shape, with good triangles: that is not a stall)
STALL_GNORM = 0.1
STALL_ANGLE_DEG = 5.0
# converged at the redistribution's resolution: the energy just before each of the last CYCLES
# redistributions within CYCLE_FTOL (relative) of the one CYCLE_LAGS periods before, and the dual
# gradient norm below CYCLE_GTOL gtol. Lag 2 is a run whose redistributions alternate between two
# vertex distributions (measured: a rotated coarse v = 0.85 prolate whose energy before each
# redistribution alternated between two levels 1.2e-6 apart for 500 iterations, each level
# repeating to 2e-7, until max_iterations; a slow fall of d per period changes by 2 d over two)
CYCLES = 2
CYCLE_LAGS = (1, 2)
CYCLE_FTOL = 1e-6
CYCLE_GTOL = 10.0
# a run out of iterations whose energy fell across this many redistributions, each time by more than
# CYCLE_FTOL and less than DRIFT_MAX_FALL (relative), was drifting slowly rather than still descending
DRIFT_PERIODS = 4
DRIFT_MAX_FALL = 1e-3
CREASE_DEG = 40.0  # a stalled run on an input with sharper dihedral angles is restarted once ...
FAIRED_DEG = 30.0  # ... from a smooth stand-in (fairing, for non-star-shaped inputs, stops below this)
# an adaptive run remeshes when more than this fraction of its edges left the band the size
# field allows (or triangles degrade); below it, each split or collapse would cost a restart of
# the optimizer's memory for a change the energy hardly sees
ADAPT_FRACTION = 0.05
ROUND_COMPARTMENT = 0.95  # reduced volume of a compartment close enough to a sphere for the limit
# a neck narrower than this many h_min is closed: the run ends "budded". Its circumference then
# holds about 16 edges of h_min. It was 3 while find_neck's bins were at most 400 (7 mm on a shape
# 2.8 long): they read a neck 5-20 % wide, so 3 of those was 2.5-2.9 h_min of the finer measure.
# With 3 and the finer measure the issue's bud (H0 = 2, v = 0.75, h_min = 0.005) ended 2.1 %
# above its limit with two BLAS threads, against 1.7 % before; with 2.5, 1.7 % and 1.4 %
NECK_RESOLUTION = 2.5
# ... and a run that converges with its neck narrower than this many h_min ends "budded" too:
# the neck stopped where the mesh can no longer tell an open neck from a closed one (measured:
# c0 = 3, v = 0.80 from the pear start at h_min = 0.005 converged with the neck at 0.0144,
# 2.9 h_min, e 0.03 % above its two-sphere limit; the coarser reading had budded it at 0.014)
NECK_AT_CONVERGENCE = 3.0
# on a fixed mesh: a neck whose radius is below half the mean edge has a circumference of about
# three edges, one ring of triangles pinched to a point (measured: the 642-vertex dumbbell at H0 = 2,
# v = 0.75 after its escape goes from 0.5 to 0.1 mean edges in 10 iterations, then its triangles
# collapse and the line search fails)
FIXED_NECK_EDGES = 0.5
# iterations between neck checks, on fixed and adaptive meshes alike: Newton narrows a bud's neck
# from above 3 h_min to 1.2 h_min within one 25-iteration redistribution period, and the
# under-resolved neck then puts e up (measured: H0 = 2, v = 0.75 budded 16 % above its two-sphere
# limit when checked every 25 iterations, 3.4 % when checked every 5)
NECK_EVERY = 5
QUALITY_EVERY = 5  # iterations between checks of the smallest angle (redistribution on demand)
REDISTRIBUTION_RATES = (0.5, 0.25, 0.1, 0.0)  # tried in turn until one turns no face away (0: flips only)
# Drift control: once an adaptive run's energy before each redistribution has fallen slowly over
# DRIFT_CONTROL_PERIODS periods on one mesh (slow_falls), its redistributions first take one implicit
# step of the sweeps' smoothing flow (remesh.redistribute_implicitly) of this time step per unit
# rate, each vertex moved by at most IMPLICIT_MAX_MOVE of its target edge length, so that the
# vertices cannot slide away from the size field's distribution faster than the sweeps bring them
# back. Rotated starts of the coarse v = 0.85 prolate converged 34 of 36 times against 30, 35 with
# the two-period stop of CYCLE_LAGS (docs/relax.md item 6; benchmarks/rotated_starts.py). Not from
# the start: on the graded mesh of the c0 = 3 dumbbell the implicit step moves most vertices by a
# quarter of their size at every redistribution and deepens its cycle (e 19 % below the surface
# of revolution against 12 %), and the adaptive discocyte at v = 0.6 took 659 iterations instead
# of 152, ending further below its surface of revolution.
DRIFT_CONTROL_PERIODS = 3
IMPLICIT_TAU_PER_RATE = 60.0
IMPLICIT_MAX_MOVE = 0.25
# A polish (an adaptive run's descent from its lowest state without the scheduled redistributions)
# that has not converged after this many redistribution periods is sliding, not settling: it is
# abandoned as one that degrades a triangle is. Measured: a rotated v = 0.6 discocyte at
# edge_angle 0.2 polished for 860 Newton iterations (379 s) while e fell by 1e-4 and the dual
# norm grew from 5e-4 to 2e-3, its smallest angle held at 15.0 degrees, just above the forcing
# angle; its unrotated start's run took 145 iterations in all
POLISH_PERIODS = 4
# remeshing events an adaptive run may take when it meets gtol on a mesh that no longer fits its
# size field (more than ADAPT_FRACTION of the edges out of band). A shape that travels far after
# its last event (a discocyte from the oblate start: 67 % of the edges out of band when it
# converged at iteration 22, on the mesh adapted at iteration 10) would otherwise end on a mesh
# resolved for another shape; the limit keeps a size field that chases its own mesh from looping
FITS_AT_CONVERGENCE = 3
RETRACTION_TOL = 1e-8  # relative constraint residual below which a retracted trial counts as on target
METRIC_EVERY = 10  # iterations between refactorizations of the H1 metric (any SPD metric is valid)
CHECKPOINT_KEYS = ("vertices", "faces", "A_t", "V_t", "iteration", "history", "targets", "options", "input_sha256")
# the bilayer-coupling homotopy state (absent before 0.2); a neck check put off past an event
# (W level, deadline), NaN when none is waiting (absent from older checkpoints)
OPTIONAL_CHECKPOINT_KEYS = ("M_t", "neck_wait")
# may change on resume (the second-order check acts only once the run has converged)
RUN_LENGTH_OPTIONS = ("max_iter", "progress_every", "checkpoint_every", "stability", "escape_saddles")
STABILITY_MODES = 6  # eigenpairs computed after convergence: enough to see whether any is negative
MAX_ESCAPES = 5  # steps along unstable modes per run before a saddle is reported
ESCAPE_STEPS = (0.1, 0.05, 0.02, 0.01)  # largest vertex move of an escape step, in units of R0


@dataclass
class RelaxResult:
    """Outcome of :func:`relax`.

    ``mesh`` is the last accepted mesh and every figure is computed on it. ``status`` is one
    of ``converged``, ``max_iterations``, ``stalled`` (the energy stopped changing while the
    gradient is still large: a degenerate mesh or a crease), ``line_search_failed``,
    ``non_finite``, ``mesh_degenerate``, ``self_intersecting`` (it would have converged, but the
    surface passes through itself), ``solver_failed`` (a linear solve failed; the message says
    which), ``budded`` (a neck closed below what the mesh resolves: 2.5 ``h_min`` in an
    adaptive run, 3 ``h_min`` once it has converged, half the mean edge on a fixed mesh;
    ``neck`` holds its radius, position, compartments and limit-shape energy), ``interrupted``.
    ``history`` has one dict per iteration (with ``neck_radius`` on those that measured a neck,
    every 5 iterations while the shape has one). ``branch`` names the shape reached, classified from
    the shape (:func:`helfrich.branches.classify_shape`).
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
    """(lambda_A, lambda_V) with ``dW = lambda_A d|S| + lambda_V d|Omega|`` at the equilibrium: for
    ``W + Sigma |S| - dp |Omega|`` stationary, the tension is Sigma = -lambda_A and the pressure
    difference (inside minus outside) is dp = lambda_V (energy/length^2, energy/length^3). In the
    bilayer-coupling model a third, lambda_M (energy/length), with ``+ lambda_M dM``: the
    spontaneous-curvature model at H0 is stationary where a BC one (at H0 = 0) has
    lambda_M = 4 kappa_b H0, since W_SC = W_BC - 4 kappa_b H0 M + 2 kappa_b H0^2 A."""
    sigma: np.ndarray | None = None
    """Adjoint of the minimized estimator (n,): dW per unit change of the jump right-hand side
    b (None for "cotan"). A diagnostic for developers, not a physical field."""
    H: np.ndarray | None = None
    """Nodal mean curvature (n,) of the minimized estimator (``options.method``)."""
    e_check: float = math.nan
    """e of the final mesh with the other estimator ("regularized" if ``method`` is not):
    their difference estimates the discretization error."""
    warnings: list = field(default_factory=list)
    """Reasons to distrust the result although the status may be ``converged``."""
    options: RelaxOptions | None = None
    """The options of the run (``options.to_dict()`` repeats it)."""
    levels: list | None = None
    """Per-level figures of :func:`relax_coarse_to_fine` (None otherwise)."""
    restarted_from: "RelaxResult | None" = None
    """The stalled first attempt, when the run was restarted from a smooth stand-in."""
    stability: StabilityResult | None = None
    """Lowest eigenvalues of the constrained second variation at the final mesh (computed when the
    run converged and ``options.stability``; None otherwise)."""
    escapes: list = field(default_factory=list)
    """One record per step taken along an unstable mode (energy before and after, eigenvalue)."""
    returned_iteration: int | None = None
    """When the run ended ``converged`` or ``max_iterations`` on a state above an earlier one of the
    same connectivity at the targets, that earlier, lower state is returned and this is its
    iteration (the history goes on to the last one); None when the last iterate is returned."""
    polished_from: int | None = None
    """When an adaptive run went back to its lowest state at the targets after converging above
    it, and descended from there with the scheduled redistributions off (docs/relax.md item 3),
    that state's iteration; None otherwise."""
    drift_control_from: int | None = None
    """The iteration from which an adaptive run's redistributions took an implicit smoothing step
    first, because the energy before each of them kept falling slowly (docs/relax.md item 6);
    None when they did not."""
    neck: dict | None = None
    """Of a ``budded`` run: ``radius``, ``centre``, ``axis``, ``compartments`` (area, volume and
    reduced volume of each side; 1 for a sphere), ``limit_e`` (two spheres with the same area and volume, e = sum of (1 - H0 R)^2)
    and ``e_over_limit`` (e / limit_e - 1). None otherwise."""

    @property
    def branch(self) -> str:
        """The branch of the final shape: sphere, prolate, oblate, stomatocyte, pear, budded or
        triaxial (:func:`helfrich.branches.classify_shape`)."""
        return "budded" if self.status == "budded" else classify_shape(self.mesh, self.H)

    def stability_summary(self) -> dict:
        """``{checked, n_negative, lowest, reason, ...}`` for the JSON summary."""
        if self.stability is not None:
            return self.stability.to_dict()
        why = ("not requested (stability=False)" if self.options is not None and not self.options.stability
               else f"the run ended {self.status}, not at an equilibrium")
        return {"checked": False, "n_negative": None, "lowest": [], "reason": why}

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
        self.solver = SPDSolver(B, stiffness_solver_method(mesh.n_vertices, reused=True), rtol=1e-8, ordering="COLAMD")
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


@dataclass
class ConstrainedGradient:
    """The gradient of one accepted mesh, made tangent to the constraints.

    ``W`` objective; ``g`` its gradient (n, 3), with the rigid motions taken out for an
    optimizer that needs it (``Direction.rigid_free``);
    ``gc = g - lam_A dA - lam_V dV`` and ``zc = B^-1 gc`` its constrained form and Riesz
    representer; ``norm`` the dual norm ``R0 sqrt(gc . zc) / (8 pi kappa_b)``; ``motions`` the
    mesh's rigid motions, which directions are made orthogonal to (None otherwise).
    """

    W: float
    g: np.ndarray
    gc: np.ndarray
    zc: np.ndarray
    norm: float
    motions: RigidMotions | None


@dataclass
class _Best:
    """The lowest objective seen at the targets on one connectivity and its mesh (the positions
    only: its evaluation is redone if it is returned, so that a long run does not hold a second
    set of matrices and gradients)."""

    W: float
    mesh: Mesh
    iteration: int


@dataclass
class Trial:
    """An accepted line-search point: mesh, its curvature state (solved once, reused for
    the gradient) and the step length."""

    mesh: Mesh
    state: object
    t: float


class Relaxation:
    """One relaxation run, as named steps over its state.

    :meth:`iterate` is one iteration: :meth:`refresh_metric`, :meth:`homotopy_step` (while
    the constraints move towards far targets), :meth:`constrained_gradient`,
    :meth:`stop_reason`, :meth:`direction`, :meth:`line_search`, :meth:`accept`,
    :meth:`remesh` and :meth:`record`. :meth:`run` loops, checkpoints and handles Ctrl-C;
    :meth:`result` packages the outcome. :func:`relax` is the public entry point and owns
    restarts.

    State (public, for callbacks and subclasses): ``mesh`` and ``current`` (its
    :class:`~helfrich.gradient.EnergyGradient`), the constraint values ``A_t``, ``V_t`` of
    the homotopy, ``history``, the optimizer ``stepper`` (a
    :class:`helfrich.directions.Direction`: L-BFGS pairs, the descent's step), the multipliers
    ``lam`` and the last ``gradient_norm``.
    """

    def __init__(self, mesh, options: RelaxOptions, targets: Targets, *, callback=None, checkpoint=None,
                 resume=None, input_sha256: str | None = None, resume_with_new_options: bool = False):
        self.options, self.targets = options, targets
        self.input_sha256 = input_sha256 or mesh.fingerprint()
        self.resume_with_new_options = resume_with_new_options
        self.notes: list = []  # facts about the run the result must carry (a resume with new options)
        self.callback, self.checkpoint = callback, checkpoint
        self.penalty = options.penalty
        self.estimator = options.estimator
        self.started = time.perf_counter()
        self.history: list = []
        self.A_t, self.V_t = None, None  # homotopy state: the current constraint values
        self.M_t = None  # ... and the total mean curvature's, in the bilayer-coupling model (else None)
        self.bc = targets.total_mean_curvature is not None
        self.ade = dict(ade_modulus=options.ade_modulus, reduced_area_difference0=options.reduced_area_difference0)
        self.it0 = 0
        self.irregular_input = False
        self.R0 = math.sqrt(targets.area / (4 * math.pi))
        self.size_field = options.size_field(self.R0) if options.adaptive else None
        self.adapt_report: AdaptReport | None = None  # of the last remeshing event that changed the mesh
        self.adapt_reason = "size"  # why that event happened: "size", "quality" or "fit"
        self.fit_now = False  # the run met gtol on a mesh that no longer fits its size field
        self.fits = 0  # such events so far (at most FITS_AT_CONVERGENCE)
        self.budget_warned = False
        self.neck = None  # of a budded run
        self.neck_wait = None  # (W level, last iteration) of a neck check put off past an event
        self.adapt_interval = self.next_adapt = options.redistribute_every
        X = self._prepare(mesh) if resume is None else self._resume(mesh, resume)
        self.scale = 8 * math.pi * options.kappa_b
        self.penalty_terms = (dict(area=targets.area, volume=targets.volume, c_A=options.c_A, c_V=options.c_V)
                              if self.penalty else {})
        self.directions = None  # smooth constraint-correction fields (H1 representers of dA, dV, dM)
        self.step_scale = 1.0  # shrinks when a homotopy step folds the mesh
        self.stepper = make_direction(options)  # the optimizer: directions, first steps, memory
        self.gradient_norm = self.relative_change = math.nan
        self.lam = (math.nan,) * (3 if self.bc else 2)
        self.stability: StabilityResult | None = None  # of the converged mesh
        self.escapes: list = []
        self.best: _Best | None = None  # the lowest state at the targets on the current connectivity
        self.returned_iteration: int | None = None
        self.polished_from: int | None = None  # the lowest state's iteration, once the run went back to it
        self.polish_began: int | None = None  # the iteration at which the polish went back to that state
        self.run_stepper = None  # the run's own optimizer while a polish takes Newton steps
        # (polished_from, iteration, why) once a polish degraded the mesh or did not settle
        self.polish_abandoned: tuple[int, int, str] | None = None
        # the iteration from which redistributions take an implicit step (a resumed run's history says)
        self.drift_control_from: int | None = next((h["iteration"] for h in self.history if h.get("drift_control")), None)
        self._crossings = None  # (mesh, crossing face pairs) of the last mesh counted
        self.metric, self.metric_it = None, self.it0
        # the sparse factor costs ~n^1.5 against ~n for an iteration: refactor less often on large
        # meshes so that its share stays the same (every 10 iterations up to 40k vertices, 20 at 160k)
        self.metric_every = max(METRIC_EVERY, int(round(METRIC_EVERY * math.sqrt(X.n_vertices / 40_000))))
        self.mesh, _ = self.place(X)
        self.current = self.evaluate(self.mesh)

    # --- setup -----------------------------------------------------------------------------------

    def _prepare(self, mesh):
        """Scale to the target area; repair poor input triangles."""
        X, opts, targets = mesh, self.options, self.targets
        if self.size_field is not None:  # resolve the start's curvature before the first step
            X, rep = adapt(X, opts.size_field(math.sqrt(X.area / (4 * math.pi))))
            self._note_budget(rep)
        if not self.penalty and not math.isclose(X.area, targets.area, rel_tol=1e-12):
            # reach the target area by a uniform scaling (exact, keeps the shape and v); a homotopy
            # in area and volume together can drive v past 1 and empty the constraint set
            c = X.vertices.mean(axis=0)
            X = X.with_vertices(c + math.sqrt(targets.area / X.area) * (X.vertices - c))
        self.irregular_input = opts.remesh and quality(X)["min_angle_deg"] < 20.0
        if self.irregular_input:
            # poor input triangles (slivers, caps): Delaunay flips and tangential redistribution,
            # which keep the vertices on the input surface to first order
            for _ in range(3):
                X, _ = delaunay_flips(X)
                X = redistribute_tangentially(X, sweeps=3)
            X, _ = delaunay_flips(X)
        self.A_t, self.V_t = targets.area if not self.penalty else X.area, X.volume
        self.M_t = X.total_mean_curvature if self.bc else None
        return X

    def _resume(self, mesh, path):
        ck = _read_checkpoint(path)
        if str(ck["input_sha256"]) != self.input_sha256:
            raise CheckpointError(f"checkpoint '{path}' was written for another input mesh (its SHA-256 of vertices and "
                                  "faces differs): resume with the mesh that run started from, or start afresh")
        if not self.options.adaptive and (ck["vertices"].shape != mesh.vertices.shape
                                          or ck["faces"].shape != mesh.faces.shape):
            raise CheckpointError(f"checkpoint '{path}' belongs to a mesh with other connectivity "
                                  f"({ck['vertices'].shape[0]} vertices, {ck['faces'].shape[0]} faces)")
        self._check_resumed_options(path, json.loads(str(ck["options"])))
        # edge flips may have changed the connectivity on the same vertices
        same = ck["faces"].shape == mesh.faces.shape and np.array_equal(ck["faces"], mesh.faces)
        X = mesh.with_vertices(ck["vertices"]) if same else Mesh(ck["vertices"], ck["faces"])
        self.A_t, self.V_t = float(ck["A_t"]), float(ck["V_t"])
        self.M_t = float(ck["M_t"]) if self.bc and "M_t" in ck else None
        if self.bc and (self.M_t is None or not math.isfinite(self.M_t)):
            raise CheckpointError(f"checkpoint '{path}' has no bilayer-coupling state (it was written without "
                                  "reduced_area_difference): resume with the options of that run")
        self.it0 = int(ck["iteration"])
        self.history = json.loads(str(ck["history"]))
        wait = ck.get("neck_wait")
        if wait is not None and wait.shape == (2,) and np.all(np.isfinite(wait)):
            self.neck_wait = (float(wait[0]), int(wait[1]))
        return X

    def _check_resumed_options(self, path, stored: dict) -> None:
        now = self.options.to_dict()
        # the optimizer as run: a checkpoint from before the adaptive default (or with it
        # spelled out) names the same optimizer as None does
        stored = {**stored, "optimizer": stored.get("optimizer") or RelaxOptions.default_optimizer(
            bool(stored.get("adaptive", False)))}
        now["optimizer"] = self.options.resolved_optimizer
        changed = sorted(k for k in now if k not in RUN_LENGTH_OPTIONS and stored.get(k) != now[k])
        if not changed:
            return
        diff = ", ".join(f"{k} {stored.get(k)!r} -> {now[k]!r}" for k in changed)
        if not self.resume_with_new_options:
            raise CheckpointError(f"checkpoint '{path}' was written with other options ({diff}); resume with the same "
                                  "options, or allow the change explicitly (resume_with_new_options=True, "
                                  "--resume-with-new-options)")
        self.notes.append(f"resumed from '{path}' with changed options: {diff}")

    # --- evaluations -----------------------------------------------------------------------------

    def evaluate(self, m, state=None):
        """Energy and gradient of ``m``, reusing its curvature ``state`` when given."""
        o = self.options
        return energy_and_gradient(m, kappa_b=o.kappa_b, H0=o.H0, method=self.estimator, state=state,
                                   mean_curvature_gradient=self.bc, **self.ade, **self.penalty_terms)

    def trial_energy(self, m):
        """(objective, curvature state) of a trial mesh: one state solve."""
        o = self.options
        st = self.estimator.state(m)
        if self.penalty:
            return energy(m, o.kappa_b, o.H0, state=st, **self.ade, **self.penalty_terms).total, st
        W = self.estimator.bending(st, o.kappa_b, o.H0)
        if o.ade_modulus > 0:
            W += ade_energy(st.total_area, st.total_mean_curvature, o.ade_modulus, o.reduced_area_difference0)
        return W, st

    def objective(self, ev) -> float:
        """The minimized energy: W (+ W_ADE), plus the penalties in penalty mode (with exact
        constraints ``penalty_terms`` is empty, so the total has no penalty terms)."""
        return ev.total

    def objective_gradient(self, ev) -> np.ndarray:
        return ev.gradient

    def constraint_gradients(self, ev) -> list:
        """[d|S|, d|Omega|] (, dM in the bilayer-coupling model), each (n, 3)."""
        return [ev.area_gradient, ev.volume_gradient] + ([ev.mean_curvature_gradient] if self.bc else [])

    def place(self, m):
        """Onto the current constraints (exact mode); penalties need no retraction."""
        return (m, 0.0) if self.penalty else retract(m, self.A_t, self.V_t, total_mean_curvature=self.M_t,
                                                     directions=self.directions)

    def at_target(self) -> bool:
        return self.penalty or (self.A_t == self.targets.area and self.V_t == self.targets.volume
                                and self.M_t == self.targets.total_mean_curvature)

    # --- the steps of one iteration --------------------------------------------------------------

    def refresh_metric(self, it: int) -> None:
        """Refactor the H1 metric now and then (any SPD metric is valid); new normals otherwise."""
        if self.metric is None or it - self.metric_it >= self.metric_every:
            self.metric, self.metric_it = _Metric(self.mesh, self.R0, self.options.normal_motion), it
        elif self.options.normal_motion:
            self.metric.normals = vertex_normals(self.mesh.vertices, self.mesh.faces)

    def _advance_constraints(self) -> None:
        r = self.options.volume_rate * self.step_scale
        A, V, T = self.A_t, self.V_t, self.targets
        self.A_t = T.area if abs(A - T.area) <= r * A else A + math.copysign(r * A, T.area - A)
        self.V_t = T.volume if abs(V - T.volume) <= r * V else V + math.copysign(r * V, T.volume - V)
        if self.bc:  # M by at most the same fraction of the sphere's 4 pi R0 (M itself may be near 0)
            M, dM = self.M_t, r * 2.0 * math.sqrt(math.pi * self.A_t)
            self.M_t = T.total_mean_curvature if abs(M - T.total_mean_curvature) <= dM else (
                M + math.copysign(dM, T.total_mean_curvature - M))

    def homotopy_step(self):
        """Move the constraints towards the targets by at most ``volume_rate`` and retract;
        a step that folds the mesh is halved, up to 6 times. Returns a stop reason or None."""
        cur, X = self.current, self.mesh
        cons = self.constraint_gradients(cur)
        ZC = self.metric.solve(np.concatenate(cons, axis=1))
        self.directions = tuple(ZC[:, 3 * i:3 * i + 3] for i in range(len(cons)))
        prev = self.A_t, self.V_t, self.M_t
        for _ in range(6):
            self._advance_constraints()
            Xn, res = self.place(X)
            if res <= RETRACTION_TOL and not _folded(X.vertices, Xn.vertices, X.faces):
                break
            self.A_t, self.V_t, self.M_t = prev
            self.step_scale *= 0.5
        else:
            where = ""
            if self.bc:  # the usual cause: a Delta a this shape cannot take at this volume
                da_now = reduced_area_difference(self.A_t, self.M_t)
                where = (f" (reduced area difference {da_now:.4f} on the way to {self.targets.reduced_area_difference:.4f};"
                         " a target far from the start's may be out of reach at this volume, or need a start of its"
                         " family: a pear above the prolate band, a cup far below it)")
            return "mesh_degenerate", "constraint homotopy step folded the mesh even when shortened 64x" + where
        self.mesh, self.current = Xn, self.evaluate(Xn)
        self._forget()
        return None

    def constrained_gradient(self):
        """Riesz map, multipliers and dual norm of the current gradient (None if not finite)."""
        cur = self.current
        W, g = self.objective(cur), self.objective_gradient(cur)
        if not (np.isfinite(W) and np.all(np.isfinite(g))):
            return None
        cons = self.constraint_gradients(cur)
        motions = None
        if self.stepper.rigid_free:
            # the rigid motions cost no energy, so what a gradient does along them is the normal
            # projection of its tangential part (a vertex that moves along its normal translates
            # the surface only by sliding over it), not a change of shape: taken out of g and of
            # the constraints' gradients before the Riesz map (exactly 0 without normal motion)
            motions = RigidMotions(self.mesh.vertices, vertex_areas(self.mesh.vertices, self.mesh.faces),
                                   self.metric.project)
            g = motions.annihilating(g)
            cons = [motions.annihilating(c) for c in cons]
        Z = self.metric.solve(np.concatenate([g] + cons, axis=1))
        Zg, Zc = Z[:, 0:3], [Z[:, 3 * i + 3:3 * i + 6] for i in range(len(cons))]
        self.directions = tuple(Zc)
        gram = np.array([[np.sum(a * z) for z in Zc] for a in cons])
        lam = ((0.0,) * len(cons) if self.penalty
               else tuple(np.linalg.solve(gram, [np.sum(a * Zg) for a in cons])))
        self.lam = lam
        gc, zc = g, Zg
        for li, a, z in zip(lam, cons, Zc):
            gc, zc = gc - li * a, zc - li * z
        self.gradient_norm = self.R0 * math.sqrt(max(np.sum(gc * zc), 0.0)) / self.scale
        h = self.history
        self.relative_change = (abs(h[-10]["energy"] - W) / max(abs(W), 1e-300)
                                if len(h) >= 10 and h[-10].get("at_target") else math.nan)
        return ConstrainedGradient(W, g, gc, zc, self.gradient_norm, motions)

    def stop_reason(self, cg: ConstrainedGradient):
        """("converged" | "stalled", message) once at the targets, else None."""
        o, gnorm, rel = self.options, cg.norm, self.relative_change
        if not self.at_target():
            return None
        if (gnorm >= o.gtol and rel < o.ftol and gnorm > STALL_GNORM
                and np.degrees(corner_angles(self.mesh.vertices, self.mesh.faces).min()) < STALL_ANGLE_DEG):
            return "stalled", (f"the energy changed by {rel:.1e} over 10 iterations but the dual gradient norm is "
                               f"{gnorm:.2e}: collapsed triangles or a crease the mesh cannot relax; start from a "
                               "smoother shape, or refine")
        if gnorm < o.gtol:
            return "converged", f"dual gradient norm {gnorm:.3e} < gtol {o.gtol:g}"
        if rel < o.ftol:
            return "converged", f"relative energy change {rel:.3e} over 10 iterations < ftol {o.ftol:g}"
        last = self.history[-1] if self.history else None
        # just after a redistribution, with the gradient from before it (the redistribution perturbs it)
        if (last is not None and last["energy_before_redistribution"] is not None
                and last["gradient_norm"] < CYCLE_GTOL * o.gtol):
            change, lag = self.change_across_redistributions()
            if change < CYCLE_FTOL:
                within = (f"changed by at most {change:.1e} relative (< {CYCLE_FTOL:g})" if lag == 1 else
                          f"was within {change:.1e} relative (< {CYCLE_FTOL:g}) of the one {lag} periods before "
                          "(the redistributions alternate between two vertex distributions)")
                return "converged", (f"the energy before each of the last {CYCLES} redistributions {within}, "
                                     "with the dual gradient norm at "
                                     f"{last['gradient_norm']:.2e}: stationary at the redistribution's resolution "
                                     "(each redistribution moves the discrete problem, which keeps the gradient above "
                                     f"gtol {o.gtol:g})")
        return None

    def change_across_redistributions(self) -> tuple[float, int]:
        """(change, lag): the largest relative change of the energy just before each of the last
        CYCLES redistributions against the one ``lag`` periods before, on one connectivity and at
        the targets, for the lag in CYCLE_LAGS that gives the smallest (inf, 1 when there are
        too few periods for any).

        Descent between redistributions lowers the discrete energy partly by degrading the
        triangles (measured: without redistribution a converged adaptive prolate's lumped energy
        falls 0.08 % as its smallest angle goes to 0); each redistribution undoes that, so the
        gradient norm settles at 2-5 gtol while the shape no longer changes. The energies at the
        same phase of each period show that; where the redistributions alternate between two
        vertex distributions, the same phase recurs every second period."""
        ends = energies_before_redistributions(self.history, CYCLES + max(CYCLE_LAGS))
        best = (math.inf, 1)
        for lag in CYCLE_LAGS:
            if ends.size < CYCLES + lag:
                break
            tail = ends[-(CYCLES + lag):]
            change = float(np.max(np.abs(tail[lag:] - tail[:-lag])) / max(abs(ends[-1]), 1e-300))
            best = min(best, (change, lag))
        return best

    def direction(self, cg: ConstrainedGradient):
        """Descent direction p (n, 3) and its slope <gc, p> < 0."""
        # without its rigid part, so that the slope of an annihilated gc is the energy's own (the
        # Newton step has none already, the Riesz gradient of the fallback a little)
        def rigid_free(p):
            return p if cg.motions is None else cg.motions.orthogonal(p)

        p = rigid_free(self.stepper.direction(self, cg))
        slope = float(np.sum(cg.gc * p))
        if slope >= 0:  # not a descent direction any more: restart from the Riesz gradient
            self._forget()
            p = rigid_free(-cg.zc)
            slope = float(np.sum(cg.gc * p))
        return p, slope

    def line_search(self, cg: ConstrainedGradient, p, slope):
        """Backtracking (Armijo) from a step of at most ``max_step`` mean edges; every trial is
        retracted onto the constraints. Returns the accepted :class:`Trial` or None."""
        o, X = self.options, self.mesh
        h = math.sqrt(X.area / X.n_faces)
        pmax = float(np.linalg.norm(p, axis=1).max())
        t_cap = o.max_step * h / pmax
        t = min(self.stepper.first_step(h, pmax, o.initial_step), t_cap)
        old = face_normals_and_areas(X.vertices, X.faces)  # the same for every trial
        for _ in range(30):
            Xn, res = self.place(X.with_vertices(X.vertices + t * p))
            # a trial the Newton retraction cannot bring back onto the constraints (a step
            # far beyond the linearisation) is rejected like a folding one
            if res <= RETRACTION_TOL and not _folded(X.vertices, Xn.vertices, X.faces, old=old):
                Wn, st = self.trial_energy(Xn)
                if np.isfinite(Wn) and Wn <= cg.W + 1e-4 * t * slope:
                    return Trial(Xn, st, t)
            t *= 0.5
            self.stepper.rejected(t)
        return None

    def accept(self, trial: Trial, cg: ConstrainedGradient) -> None:
        """Move to the trial point (its state reused for the gradient) and update the memory."""
        new = self.evaluate(trial.mesh, trial.state)
        self.stepper.accepted(self, trial, cg, new)
        self.mesh, self.current = trial.mesh, new

    def unfitted(self, it: int) -> bool:
        """Whether an adaptive run that has just met its tolerance must first remesh: its mesh no
        longer fits its size field, there is budget left for the new mesh to relax (not in the last
        ``redistribute_every`` iterations) and it has taken fewer than FITS_AT_CONVERGENCE such events."""
        o = self.options
        # a polish starts only from a converged state that passed this test, on the same mesh
        if (self.size_field is None or not o.redistribute_every or self.fits >= FITS_AT_CONVERGENCE
                or self.polished_from is not None or self.it0 + o.max_iter - it < o.redistribute_every):
            return False
        return out_of_band(self.mesh, target_edge_lengths(self.mesh, self.size_field)[0]) > ADAPT_FRACTION

    def remesh(self, it: int):
        """Tangential redistribution (and Delaunay flips where triangles degrade), on schedule or
        early when triangles collapse; or the remeshing event of a run that met its tolerance on
        a mesh that no longer fits its size field. Returns the energy before it, or None if it did
        not run."""
        o, X = self.options, self.mesh
        if self.fit_now:
            self.fit_now = False
            return self.adapt(it, target_edge_lengths(X, self.size_field), reason="fit")
        # none on schedule while polishing, nor in the budget's last interval: a redistribution or
        # a remeshing event puts e up (on the c0 = 3 dumbbell's degraded neck: 2x, and 5-40x for an
        # event) and the recovery takes 10-25 iterations, so a run that ended max_iterations just
        # after one returned an unrelaxed mesh (e = 0.026 and 0.46 against 0.012 before; the second
        # was an event forced at the last iteration by a triangle below 10 degrees). There only a
        # triangle below 5 degrees forces one. redistribute_every = 0 turns both off
        closing = self.it0 + o.max_iter - it < o.redistribute_every
        # with redistribute_every = 0 there is no schedule for a polish to hold back, so no limit
        if (self.polished_from is not None and o.redistribute_every
                and it - self.polish_began >= POLISH_PERIODS * o.redistribute_every):
            self.abandon_polish(it, f"had not settled after {it - self.polish_began} iterations")
        scheduled = (bool(o.redistribute_every) and self.polished_from is None and not closing
                     and it % o.redistribute_every == 0)
        if not o.redistribute_every or not (scheduled or it % QUALITY_EVERY == 0):
            return None
        smallest = np.degrees(corner_angles(X.vertices, X.faces).min())  # one angle check for both tests
        if not (scheduled or smallest < (5.0 if closing else 10.0)):  # a collapsing triangle forces one
            return None
        if self.polished_from is not None:
            # polishing runs without the scheduled redistributions, and here its descent has
            # degraded a triangle: it is drifting, not settling (measured on an adaptive v = 0.85
            # prolate at edge_angle 0.2: 1100 iterations of quality remeshings, ending
            # max_iterations 1.2e-4 below the other starts' e). Back to the schedule, and not again
            self.abandon_polish(it, "degraded a triangle")
        size = None
        if self.size_field is not None:
            targets = target_edge_lengths(X, self.size_field)
            poor = smallest < (5.0 if closing else 15.0)
            if poor or (not closing and it >= self.next_adapt and out_of_band(X, targets[0]) > ADAPT_FRACTION):
                return self.adapt(it, targets, reason="quality" if poor else "size")
            size = targets[0]  # the mesh fits its size field: only redistribute, keeping the grading
            if self.drift_control_from is None and slow_falls(self.history, DRIFT_CONTROL_PERIODS) is not None:
                self.drift_control_from = it
                logger.info("iteration %d: the energy before each redistribution keeps falling slowly; "
                            "redistributions take an implicit smoothing step from now on", it)
        # gentler moves when the full one turns a face away from the surface: around a neck a few
        # edges wide, three sweeps at rate 0.5 rotate faces by more than 60 degrees (measured on a
        # 642-vertex stomatocyte: every full redistribution refused from iteration 245 on while its
        # triangles collapsed; a quarter of the rate, or the flips alone, passed)
        for rate in REDISTRIBUTION_RATES:
            Xr, nflips = self._redistributed(X, size, rate, it)
            if Xr is None:
                continue
            Xr, res = self.place(Xr)
            if res <= RETRACTION_TOL and not _inverted(X.vertices, X.faces, Xr.vertices, Xr.faces):
                break
        else:
            return None
        before = self.objective(self.current)
        self.mesh, self.current = Xr, self.evaluate(Xr)
        self._forget()
        if nflips:  # new connectivity: new metric
            self.metric = None
        return before

    def _redistributed(self, X, size, rate: float, it: int):
        """The mesh X redistributed at ``rate`` (0: not moved) and, where allowed, Delaunay-flipped,
        with its number of flips; (None, 0) when that changes nothing."""
        if rate > 0 and size is not None and self.drift_control_from is not None:
            X = redistribute_implicitly(X, IMPLICIT_TAU_PER_RATE * rate, size=size, max_move=IMPLICIT_MAX_MOVE)
        Xr = redistribute_tangentially(X, size=size, rate=rate) if rate > 0 else X
        nflips = 0
        # flips change the lumped energy by up to ~1e-2 (connectivity dependence) and break
        # the symmetry of structured meshes: on good inputs only once triangles degrade
        if self.options.remesh and (self.irregular_input or quality(Xr)["min_angle_deg"] < 15.0):
            try:
                Xr, nflips = delaunay_flips(Xr, max_passes=3)
            except MeshError as exc:  # a repair must never end a run: keep the redistributed mesh
                logger.debug("edge flips skipped at iteration %d: %s", it, exc)
        if rate == 0 and nflips == 0:
            return None, 0
        return Xr, nflips

    def adapt(self, it: int, targets=None, reason: str = "size"):
        """Remesh to the size field (splits, collapses, flips, weighted redistribution) and
        retract; the run restarts its memory and metric on the new connectivity. Returns the
        energy before, or None if the mesh was kept. ``reason`` goes to the history: "size"
        (the mesh left its size field, on schedule), "quality" (triangles below 15 degrees,
        whenever that happens) or "fit" (the run met its tolerance on a mesh that no longer fits
        its size field)."""
        X = self.mesh
        Xr, rep = adapt(X, self.size_field, targets=targets)
        self._note_budget(rep)
        old_directions, self.directions = self.directions, None  # per vertex: not for a new numbering
        Xr, res = self.place(Xr)
        if res > RETRACTION_TOL:
            logger.debug("remeshing at iteration %d skipped: the retraction did not converge (%.1e)", it, res)
            self.directions = old_directions
            return None
        before = self.objective(self.current)
        self.mesh, self.current = Xr, self.evaluate(Xr)
        self._forget()
        self.metric = None
        self.adapt_report = rep
        self.adapt_reason = reason
        # each event restarts the optimizer's memory: the next waits twice as long (unless
        # triangles degrade), so that a run that follows its shape early still converges
        self.adapt_interval *= 2
        self.next_adapt = it + self.adapt_interval
        return before

    def neck_check_due(self, it: int, rec: dict, energy_before_event) -> bool:
        """Whether iteration ``it`` (its history record ``rec``) checks the neck: every NECK_EVERY
        iterations, but put off past a remeshing event or redistribution (``energy_before_event``
        not None) until the descent has taken W back below its value before the event, for at most
        NECK_EVERY iterations. An event puts e up, a remeshing around a closing neck by a factor
        (measured: H0 = 1.5, v = 0.71 at h_min = 0.0025, from 0.0147 to 0.0280 at the event of
        the iteration that budded), and a run that buds just then returned that e."""
        wait = self.neck_wait
        if energy_before_event is not None:
            if wait is None and it % NECK_EVERY == 0:
                self.neck_wait = (energy_before_event, it + NECK_EVERY)
            elif wait is not None and it < wait[1]:
                self.neck_wait = (min(wait[0], energy_before_event), wait[1])
            elif wait is not None:  # events on end: check after all
                self.neck_wait = None
                return True
            return False
        if wait is not None:
            if rec["energy"] > wait[0] and it < wait[1]:
                return False
            self.neck_wait = None
            return True
        return it % NECK_EVERY == 0

    def check_neck(self, rec: dict | None = None, converged: bool = False):
        """("budded", message) when the neck along the long axis is narrower than the mesh can
        follow: NECK_RESOLUTION shortest target edges of an adaptive run while it descends
        (NECK_AT_CONVERGENCE once it has ``converged``), FIXED_NECK_EDGES mean edges of a fixed
        mesh. The shape is then at its limit of two compartments joined at a point. Records the
        neck and the limit energy. ``rec``, this iteration's history record, gets the neck radius
        (``neck_radius``), so that the history shows a neck closing."""
        neck = find_neck(self.mesh)  # None on a torus: its pinching tube splits nothing
        if neck is None:
            return None
        if rec is not None:
            rec["neck_radius"] = neck.radius
        where = ", where the run converged" if converged else ""
        if self.size_field is not None:
            resolution = NECK_AT_CONVERGENCE if converged else NECK_RESOLUTION
            limit = resolution * self.size_field.h_min
            below = f"below {resolution:g} x h_min = {limit:.3g}{where}"
        else:
            X = self.mesh
            limit = FIXED_NECK_EDGES * float(edge_lengths(X.vertices, X.topology.edges).mean())
            below = (f"below {FIXED_NECK_EDGES:g} mean edge = {limit:.3g}{where}: this fixed mesh cannot resolve it, "
                     "adaptive=True (--adaptive) follows the neck further")
        if neck.radius >= limit:
            return None
        o, terms = self.options, self.current.terms
        d = neck.to_dict()
        try:
            d["limit_e"] = limit_energy(terms.area, terms.volume, o.H0)
            d["e_over_limit"] = terms.e / d["limit_e"] - 1
        except ValueError:  # v below 1/sqrt(2): more than two spheres
            d["limit_e"] = d["e_over_limit"] = math.nan
        self.neck = d
        parts = ", ".join(f"area {c['area']:.4g}, volume {c['volume']:.4g}" for c in neck.compartments)
        lumpy = [c["reduced_volume"] for c in neck.compartments if not c["reduced_volume"] >= ROUND_COMPARTMENT]
        # a neck can close before the compartments are round (measured: H0 = 1.5, v = 0.72,
        # e 2.2x the limit); the limit energy then does not describe the shape
        caveat = ("" if not lumpy else "; the compartments are not yet round (reduced volume "
                  + ", ".join(f"{x:.3f}" for x in lumpy) + "), so the shape is not at its two-sphere limit")
        if math.isnan(d["limit_e"]):
            against = (f"no two spheres have this area and volume (reduced volume {terms.reduced_volume:.3f} < 1/sqrt(2)), "
                       f"so the limit has more than two compartments{caveat}")
        else:
            against = f"against the two-sphere limit {d['limit_e']:.5f}{caveat}"
        return "budded", (f"the neck closed to radius {neck.radius:.3g} ({below}); compartments: {parts}; e {terms.e:.5f} "
                          f"{against}")

    def _note_budget(self, rep: AdaptReport) -> None:
        """Say once when the vertex budget, not the curvature, set the finest edges."""
        if not rep.budget_limited or self.budget_warned:
            return
        self.budget_warned = True
        o = self.options
        msg = (f"the vertex budget max_vertices = {o.max_vertices} limited the mesh: the curvature asked for about "
               f"{rep.needed_vertices} vertices, and the most curved region is resolved at "
               f"{rep.resolution_angle:.2f} rad per edge instead of edge_angle = {o.edge_angle:g}; raise max_vertices "
               f"(--max-vertices {int(1.2 * rep.needed_vertices)}) or edge_angle for a coarser target")
        logger.warning(msg)
        self.notes.append(msg)

    def record(self, it: int, t: float, energy_before_remesh) -> dict:
        """Append this iteration's figures to the history and return them."""
        cur = self.current
        rec = {"iteration": it, "energy": self.objective(cur), "e": cur.terms.e,
               "reduced_volume": cur.terms.reduced_volume, "area": cur.terms.area, "volume": cur.terms.volume,
               "gradient_norm": self.gradient_norm, "step": t, "at_target": self.at_target(),
               "lambda_area": self.lam[0], "lambda_volume": self.lam[1], "time_s": time.perf_counter() - self.started,
               "energy_before_redistribution": energy_before_remesh,
               "reduced_area_difference": cur.terms.reduced_area_difference}
        if self.bc:
            rec["lambda_mean_curvature"] = self.lam[2]
        if self.options.ade_modulus > 0:
            rec["ade"] = cur.terms.ade
        if energy_before_remesh is not None and self.adapt_report is not None:
            rec["remesh"] = {**self.adapt_report.to_dict(), "reason": self.adapt_reason}
            self.adapt_report = None
        if it % 10 == 0 or it == self.it0 + 1 or "remesh" in rec:
            rec.update(quality(self.mesh))
        if it == self.drift_control_from:  # in the history, so that a resumed run keeps it on
            rec["drift_control"] = True
        self.history.append(rec)
        return rec

    # --- second order ----------------------------------------------------------------------------

    def crossing_pairs(self) -> int:
        """Pairs of crossing faces of the current mesh, counted once per mesh (the second-order
        check and the result both ask for the converged one)."""
        if self._crossings is None or self._crossings[0] is not self.mesh:
            self._crossings = (self.mesh, int(self_intersections(self.mesh).shape[0]))
        return self._crossings[1]

    def check_stability(self) -> StabilityResult:
        """Lowest eigenpairs of the constrained second variation at the current mesh, with the
        run's multipliers; a solver failure becomes an unchecked result, never an exception."""
        # on fine meshes the check can take longer than the relaxation (45 s at 164k vertices,
        # four times that level's relaxation): say what the wait is for and how to skip it
        logger.info("converged; checking stability: the %d lowest eigenpairs of the second variation at %d vertices "
                    "(stability=False, --no-stability, skips it)", STABILITY_MODES, self.mesh.n_vertices)
        try:
            return stability(self.mesh, self.options, k=STABILITY_MODES, multipliers=self.lam)
        except (SolverError, np.linalg.LinAlgError, ValueError) as exc:  # e.g. a mesh too small for the modes
            return StabilityResult.unchecked(self.mesh.n_vertices, f"the stability computation failed: {exc}",
                                             self.lam, natural_unit(self.mesh, self.options.kappa_b))

    def second_order(self, it: int, message: str):
        """At a converged mesh: check stability; at a saddle, step along the unstable mode and
        go on (returns None) or stop with ``saddle``. Returns the stop (status, message) or None."""
        if not self.options.stability:
            return "converged", message
        if self.crossing_pairs():  # not a membrane: result() reports it, no escape from it
            return "converged", message
        st = self.stability = self.check_stability()
        if not st.checked or st.n_negative == 0:
            return "converged", message
        lowest = st.eigenvalues[0] / st.unit
        if self.options.escape_saddles and len(self.escapes) < MAX_ESCAPES and self.escape(it, st):
            logger.info("it %5d  saddle (lowest eigenvalue %.3g kappa_b/R0^4): stepped along its mode", it, lowest)
            self.stability = None
            return None
        why = ("" if not self.options.escape_saddles else
               "; no step along the unstable mode lowered the energy" if len(self.escapes) < MAX_ESCAPES else
               f"; still unstable after {MAX_ESCAPES} steps along unstable modes")
        return "saddle", (f"{message}, but the second variation has {st.n_negative} negative eigenvalue(s) (lowest "
                          f"{lowest:.4g} kappa_b/R0^4): an unstable equilibrium, not a minimum{why}")

    def escape(self, it: int, st: StabilityResult) -> bool:
        """Move along the lowest mode, both signs, by at most ESCAPE_STEPS x R0 (largest first),
        to the retracted point of lowest energy below the current one. True if it moved."""
        X, W0 = self.mesh, self.objective(self.current)
        mode = st.modes[0]
        size = float(np.linalg.norm(mode, axis=1).max())
        old = face_normals_and_areas(X.vertices, X.faces)
        for frac in ESCAPE_STEPS:
            best = None
            for sign in (1.0, -1.0):
                Xn, res = self.place(X.with_vertices(X.vertices + sign * frac * self.R0 / size * mode))
                if res > RETRACTION_TOL or _folded(X.vertices, Xn.vertices, X.faces, old=old):
                    continue
                Wn, state = self.trial_energy(Xn)
                if np.isfinite(Wn) and Wn < W0 and (best is None or Wn < best[0]):
                    best = (Wn, Xn, state)
            if best is not None:
                self.mesh, self.current = best[1], self.evaluate(best[1], best[2])
                self._forget()
                self.escapes.append({"iteration": it, "energy_before": W0, "energy_after": best[0],
                                     "eigenvalue": float(st.eigenvalues[0]), "n_negative": st.n_negative,
                                     "step_R0": frac})
                self.record(it, 0.0, None)["escape"] = True
                return True
        return False

    def _forget(self) -> None:
        self.stepper.forget()

    def keep_best(self, it: int) -> None:
        """Remember the current state if it is the lowest at the targets on this connectivity.

        Descent between tangential redistributions lowers the energy partly by degrading the
        triangles, and each redistribution gives some of that back (1e-6-3e-6 relative on a
        converged adaptive prolate), so the last iterate can sit above an earlier one of the
        same discrete problem; :meth:`restore_best` returns that one instead."""
        if not self.at_target():
            return
        W = self.objective(self.current)
        b = self.best
        if b is None or b.mesh.topology is not self.mesh.topology or W < b.W:
            # a bare copy of the positions: the mesh itself may hold its solved curvature state
            self.best = _Best(W, self.mesh.with_vertices(self.mesh.vertices), it)

    def restore_best(self) -> str:
        """Go back to the lowest state at the targets on the current connectivity when it is below
        the current one and its dual gradient norm is no larger than the current one's (or below
        gtol): a better point of the same discrete problem, never a less stationary one. Its own
        multipliers and dual norm then replace the current ones. Returns the sentence for the
        result's message ("" when the current state is kept)."""
        b, W = self.best, self.objective(self.current)
        if b is None or b.mesh.topology is not self.mesh.topology or not self.at_target() or not b.W < W:
            return ""
        kept = (self.mesh, self.current, self.directions, self.lam, self.gradient_norm, self.relative_change)
        self.mesh, self.current = b.mesh, self.evaluate(b.mesh)
        cg = self.constrained_gradient()
        if cg is None or cg.norm > max(kept[4], self.options.gtol):
            self.mesh, self.current, self.directions, self.lam, self.gradient_norm, self.relative_change = kept
            return ""
        self._forget()
        self.returned_iteration = b.iteration
        return (f"; the lowest state at the targets on this mesh is returned, from iteration {b.iteration} "
                f"({(W - b.W) / abs(W):.1e} relative below the last iterate, dual gradient norm {cg.norm:.2e})")

    def cycle_note(self) -> str:
        """The sentence for a ``max_iterations`` message when an adaptive run cycles, "" otherwise.

        It cycles when, in the last two thirds of the run, the last two intervals that follow a
        remeshing event (to the next one, or to the end) each see e fall more than ``CYCLE_DROP``
        below its level (the interval's median e at the targets), the second level lies above
        the first interval's low, and the second low is not much below the first (by less than
        half the first fall): each remeshing undid the fall. Measured on the c0 = 3 dumbbell at
        v = 0.70, whose neck is a soft mode: between events the neck narrows and e falls 16 % at
        edge_angle 0.2 and 2.3 % at 0.1, and each remeshing puts it back (benchmarks/RESULTS.md).
        The bulbs' coarseness matters as much as the neck's: at edge_angle 0.1, h_max 0.04 brought
        the cycle from 2.3-2.7 % down to 0.75 %, which edge_angle 0.07 alone did not.
        """
        if self.size_field is None:
            return ""
        late = self.history[len(self.history) // 3:]
        events = [k for k, r in enumerate(late) if "remesh" in r] + [len(late)]  # the run's end closes the last
        spans = [np.array([r["e"] for r in late[a + 1:b] if r["at_target"]]) for a, b in zip(events, events[1:])]
        spans = [e for e in spans if e.size >= 4][-2:]  # an event at the last iteration closes no span
        if len(spans) < 2:
            return ""
        levels = [float(np.median(e)) for e in spans]  # the median: the spike after an event is short
        lows = [float(e.min()) for e in spans]
        drops = [(level - low) / abs(level) for level, low in zip(levels, lows)]
        # a descent that goes on is no cycle: there each interval starts and ends below the last one
        if min(drops) <= CYCLE_DROP or not levels[1] > lows[0] or lows[1] < lows[0] - 0.5 * (levels[0] - lows[0]):
            return ""
        first = late[events[0]]["iteration"]
        lo, hi = f"{100 * min(drops):.1f}", f"{100 * max(drops):.1f}"
        return (f"; the energy cycles between remeshing events ({len(events) - 1} since iteration {first}): between "
                f"them e falls by {lo if lo == hi else lo + '-' + hi} %, to {min(lows):.6g}, and each remeshing "
                f"undoes the fall. On this size field the mesh keeps gaining energy by a change it cannot resolve "
                f"(at a soft neck: narrowing it), so the run cannot settle; a smaller edge_angle "
                f"(--edge-angle, now {self.options.edge_angle:g}) or h_max (--h-max, now {self.options.h_max:g}) "
                f"shrinks the cycle")

    def abandon_polish(self, it: int, why: str) -> None:
        """End the polish at iteration ``it``: the scheduled redistributions come back, and the run
        does not polish again (:meth:`redistribution_notes` gives ``why``)."""
        self.polish_abandoned = (self.polished_from, it, why)
        self.end_polish()

    def end_polish(self) -> None:
        """The run is no longer polishing: scheduled redistributions, and its own optimizer, again."""
        self.polished_from = self.polish_began = None
        if self.run_stepper is not None:
            self.stepper, self.run_stepper = self.run_stepper, None
            self._forget()

    def polish_from_best(self, it: int) -> bool:
        """Once per adaptive run: go back to the lowest state at the targets on this connectivity
        when it is below the converged one, and descend from there without scheduled
        redistributions, so that the run ends no higher than it. A triangle below 10 degrees still
        forces a redistribution (below 15 a remesh), and that ends the polish: the descent is then
        degrading the mesh, and the schedule comes back (:meth:`redistribution_notes`); so does a
        polish still descending after POLISH_PERIODS redistribution periods. Measured on an adaptive prolate at
        v = 0.85 (1522 vertices): the run had converged 2.4e-5 above its lowest state, which lay
        just before a redistribution (dual norm 1.4e-2); from there it converged 145 iterations
        later, 1.6e-6 below that state, smallest angle 32 degrees. The polish takes Newton steps
        whatever the run's optimizer (:meth:`end_polish` gives the run its own back): from a state
        that close to stationary they settle, where L-BFGS's descent could degrade the mesh again
        and be abandoned above the lowest state (measured on 36 rotated L-BFGS prolates: two ended
        6.3e-5 and 3.6e-6 above it; with Newton polishes none did, in 3 % fewer iterations in all,
        benchmarks/RESULTS.md). Not on fixed meshes: there the lowest states are degraded vertex
        distributions, and descending from them degrades the mesh further (a 642-vertex
        discocyte at v = 0.6 went on to e = 1.928, 1.5 % below Seifert's, at 13 degrees;
        docs/relax.md item 6)."""
        b = self.best
        if (self.size_field is None or self.polished_from is not None or self.polish_abandoned is not None or b is None
                or b.mesh.topology is not self.mesh.topology
                or not self.at_target() or not b.W < self.objective(self.current)):
            return False
        self.mesh, self.current = b.mesh, self.evaluate(b.mesh)
        if not isinstance(self.stepper, Newton):
            self.run_stepper, self.stepper = self.stepper, Newton()
        self._forget()
        self.polished_from, self.polish_began = b.iteration, it
        return True

    def redistribution_notes(self) -> str:
        """The message's account of drift control and of a polish that degraded the mesh, or ""."""
        out = ""
        if self.drift_control_from is not None:
            out += (f"; from iteration {self.drift_control_from} the energy before each redistribution kept falling "
                    "slowly (the vertices sliding along the surface), so each redistribution took an implicit "
                    "smoothing step first")
        if self.polish_abandoned is not None:
            start, stop, why = self.polish_abandoned
            out += (f"; polishing from the lowest state at the targets (iteration {start}) {why} and "
                    f"was abandoned at iteration {stop}")
        return out

    # --- driving ---------------------------------------------------------------------------------

    def iterate(self, it: int):
        """One iteration; returns (status, message) to stop, else None."""
        self.refresh_metric(it)
        if not self.at_target():
            stop = self.homotopy_step()
            if stop:
                return stop
        cg = self.constrained_gradient()
        if cg is None:
            return "non_finite", "energy or gradient is not finite"
        stop = self.stop_reason(cg)
        if stop and stop[0] == "converged" and self.unfitted(it):
            stop, self.fit_now = None, True  # this iteration's step, then the event (in remesh)
            self.fits += 1
        if stop and stop[0] == "converged":
            restored = self.restore_best()
            if not restored and self.polish_from_best(it):
                # this iteration's step is the polish's first, from the lowest state: the history
                # keeps one record per iteration
                return self.iterate(it)
            if self.polished_from is not None:
                restored += f"; polished from the lowest state at the targets, iteration {self.polished_from}"
            budded = self.check_neck(converged=True)
            if budded:
                return budded
            restored += self.redistribution_notes()
            done = self.second_order(it, stop[1] + restored)
            if done is None:  # stepped off a saddle: the run goes on, its end decides what is returned
                self.returned_iteration = None
                self.end_polish()  # and redistributes on schedule again: it may travel far
            return done
        if stop:  # stalled: a closing neck is the likelier reason
            return self.check_neck() or stop
        p, slope = self.direction(cg)
        trial = self.line_search(cg, p, slope)
        if trial is None:
            if not self.at_target():  # the homotopy's next, smaller constraint step may go through
                return None
            return self.check_neck() or ("line_search_failed", "no step decreased the energy (30 halvings)")
        self.accept(trial, cg)
        self.keep_best(it)
        before_remesh = self.remesh(it)
        rec = self.record(it, trial.t, before_remesh)
        if before_remesh is not None:  # the redistributed (or remeshed) state is a candidate too
            self.keep_best(it)
        o = self.options
        if self.neck_check_due(it, rec, before_remesh):
            stop = self.check_neck(rec)
            if stop:
                return stop
        if o.progress_every and it % o.progress_every == 0:
            logger.info("it %5d  W %.8g  e %.6f  v %.6f  |g| %.2e  step %.2e", it, rec["energy"], rec["e"],
                        rec["reduced_volume"], self.gradient_norm, trial.t)
        if self.checkpoint is not None and it % o.checkpoint_every == 0:
            self.save_checkpoint(it)
        if self.callback is not None and self.callback(it, self.mesh, rec):
            return "interrupted", "stopped by the callback"
        return None

    def run(self) -> "RelaxResult":
        """Iterate up to ``max_iter`` times; Ctrl-C (KeyboardInterrupt) stops with the last
        accepted mesh. The checkpoint is written at the end in every case."""
        n = self.options.max_iter
        status, message = "max_iterations", f"reached max_iter = {n} iterations"
        it = self.it0
        try:
            for it in range(self.it0 + 1, self.it0 + n + 1):
                stop = self.iterate(it)
                if stop:
                    status, message = stop
                    break
        except (SolverError, np.linalg.LinAlgError) as exc:  # the last accepted mesh is still good
            status, message = "solver_failed", f"a linear solve failed at iteration {it}: {exc}"
        except KeyboardInterrupt as exc:
            how = getattr(exc, "signal_name", "Ctrl-C")
            status, message = "interrupted", f"interrupted ({how}); the last accepted mesh is returned"
        # a second signal must not lose the report of the first (or of a finished run)
        with deferred_interrupts() as late:
            if status == "max_iterations":
                message += self.cycle_note() + self.restore_best()
                if self.polished_from is not None:
                    message += f"; polishing from the lowest state at the targets, iteration {self.polished_from}"
                message += self.redistribution_notes()
            self.save_checkpoint(it)
            result = self.result(status, message)
        if late and result.status != "interrupted":
            result.status, result.message = "interrupted", f"interrupted ({late.name}) while finishing; {result.message}"
        return result

    def save_checkpoint(self, iteration: int) -> None:
        if self.checkpoint is not None:
            _atomic_save_npz(Path(self.checkpoint), vertices=self.mesh.vertices, faces=self.mesh.faces,
                             A_t=self.A_t, V_t=self.V_t, M_t=math.nan if self.M_t is None else self.M_t,
                             neck_wait=np.array(self.neck_wait if self.neck_wait is not None else (math.nan, math.nan)),
                             iteration=iteration, history=json.dumps(self.history),
                             targets=np.array([self.targets.area, self.targets.volume]),
                             options=json.dumps(self.options.to_dict()), input_sha256=self.input_sha256)

    def result(self, status: str, message: str) -> "RelaxResult":
        o, X = self.options, self.mesh
        # the loop's last evaluation is of this mesh: its state gives the reported terms
        terms = energy(X, o.kappa_b, o.H0, state=self.current.state, **self.ade, **self.penalty_terms)
        try:
            e_check = energy(X, o.kappa_b, o.H0, method=cross_check_method(o.method), smoothing=o.smoothing).e
        except SolverError:  # the cross-check is a diagnostic: its failure must not hide the result
            e_check = math.nan
        q = quality(X)
        crossings = self.crossing_pairs()
        if crossings and status == "converged":  # an equilibrium of a surface that passes through itself
            status, message = "self_intersecting", (f"{message}, but the surface intersects itself ({crossings} pairs of "
                                                    "crossing faces): not an embedded membrane")
        return RelaxResult(
            mesh=X, terms=terms, status=status, message=message, iterations=len(self.history),
            wall_time_s=time.perf_counter() - self.started, targets=self.targets, history=self.history, quality=q,
            gradient_norm=self.gradient_norm, relative_energy_change=self.relative_change, multipliers=self.lam,
            sigma=self.current.sigma, H=self.current.state.kappa, e_check=e_check,
            stability=self.stability, escapes=list(self.escapes), neck=self.neck,
            returned_iteration=self.returned_iteration,
            polished_from=self.polished_from,
            drift_control_from=self.drift_control_from,
            # an interrupted run is not at an equilibrium: the estimators' disagreement says nothing there
            warnings=self.notes + _result_warnings(terms.e, e_check if status != "interrupted" else math.nan, q,
                                                   crossings, adaptive=o.adaptive, history=self.history,
                                                   status=status) + _genus_warning(X, o, status), options=o)


def relax(mesh, options: RelaxOptions | dict | None = None, *, callback=None, checkpoint=None, resume=None,
          resume_with_new_options: bool = False, **changes) -> RelaxResult:
    """Relax ``mesh`` to an equilibrium of W = 2 kappa_b int (H - H0)^2 at fixed area and volume.

    Parameters
    ----------
    mesh : Mesh
        Closed starting shape. The result keeps its vertex numbering (Delaunay flips may
        change the faces), except with ``adaptive=True``, whose splits and collapses renumber.
    options : RelaxOptions or dict, optional
        Every setting of the run (see :class:`helfrich.RelaxOptions`); defaults if omitted.
    **changes
        Options given directly (``reduced_volume=0.8, max_iter=500``), applied on top of
        ``options``; unknown names raise ``ValueError``.
    callback : callable(iteration, mesh, record) -> bool or None, optional
        Called after every iteration; returning True stops with status ``interrupted``.
    checkpoint : path, optional
        ``.npz`` file rewritten atomically every ``checkpoint_every`` iterations and at the end
        (vertices, faces, homotopy state, history, options); pass it as ``resume`` to continue.
    resume : path, optional
        Continue from a checkpoint of a run on the same start mesh (checked by the SHA-256 of its
        vertices and faces) with the same options (``max_iter``, ``progress_every`` and
        ``checkpoint_every`` may change). An unreadable, incomplete or foreign checkpoint raises
        :class:`helfrich.errors.CheckpointError`.
    resume_with_new_options : bool
        Allow resuming with other options; the result's ``warnings`` then name the changes.

    Returns
    -------
    RelaxResult

    Notes
    -----
    Each iteration (:class:`Relaxation`): the gradient dW/dX is Riesz-mapped in the surface H1
    metric B = K + M / R0^2, made tangent to the constraints by the multipliers (lambda_A,
    lambda_V), turned into an L-BFGS (or plain descent) direction, optionally restricted to
    the vertex normals, and searched along (Armijo backtracking, every trial retracted onto
    the exact constraints, folding trials rejected). Volume targets far from the start are
    reached by a homotopy of at most ``volume_rate`` per iteration.

    The default estimator ``"lumped"`` is *coercive*: mesh-scale wrinkles raise its energy.
    The regularized estimator smooths such wrinkles away and, when minimized, lets the
    optimizer create them (measured: e 52 % below Seifert's value for a v = 0.7 discocyte at
    2.5k vertices), so it serves as the cross-check ``RelaxResult.e_check`` of the final mesh.

    With ``remesh``, a run that *stalls* on an input with creases sharper than 40 degrees (a
    box, a coarse polyhedron) is restarted once, with the same targets, from the input
    projected onto its moment ellipsoid (star-shaped inputs) or with its creases faired, and
    says so in its message.

    Examples
    --------
    >>> import helfrich
    >>> start = helfrich.ellipsoid(1, 1, 1.6, resolution=2)
    >>> res = helfrich.relax(start, reduced_volume=0.9, max_iter=300)
    >>> res.status, round(res.reduced_volume, 4)
    ('converged', 0.9)
    """
    opts = RelaxOptions.coerce(options, **changes).for_mesh(mesh)
    _check_start(mesh)
    L = _extreme_scale(mesh)
    if L is not None:
        return _relax_rescaled(mesh, opts, L, callback=callback, checkpoint=checkpoint, resume=resume,
                               resume_with_new_options=resume_with_new_options)
    targets = opts.targets(mesh)
    if targets.reduced_volume >= 1.0 - 1e-12:
        raise ValueError("reduced volume 1 is the round sphere, which no polyhedron reaches exactly (an icosphere of "
                         "162 vertices has v = 0.994): ask for v < 1, or evaluate a sphere without relaxing (max_iter=0)")
    fingerprint = mesh.fingerprint()  # of the user's start: a restart's checkpoint still matches it
    first = Relaxation(mesh, opts, targets, callback=callback, checkpoint=checkpoint, resume=resume,
                       input_sha256=fingerprint, resume_with_new_options=resume_with_new_options).run()
    if not (first.status == "stalled" and opts.remesh and resume is None and max_dihedral_deg(mesh) > CREASE_DEG):
        return first
    return _restart_from_stand_in(mesh, first, opts, targets, fingerprint, callback=callback, checkpoint=checkpoint)


def _check_start(mesh) -> None:
    n_components = mesh.topology.components[0]
    if n_components > 1:
        raise MeshError(f"the mesh has {n_components} connected components; relax() holds one area and one volume, so "
                        "they would trade area and volume with each other: relax each component on its own")


def _restart_from_stand_in(mesh, first: RelaxResult, opts, targets, fingerprint, **run) -> RelaxResult:
    """The one restart of a creased start that still ends in collapsed triangles: a start is only a
    guess and the targets come from the input, so restart from a smooth stand-in. The moment
    ellipsoid keeps the proportions and is smooth at every resolution; fairing rounds a box's
    edges over ~2h only (measured: not enough at 6k vertices)."""
    try:
        smooth, star = onto_moment_ellipsoid(mesh)
        how = "projected onto its moment ellipsoid" if star else "with its creases faired"
        start = smooth if star else fair(mesh, max_dihedral=FAIRED_DEG)[0]
    except (MeshError, SolverError) as exc:  # e.g. a self-intersecting start whose stand-in folds
        first.message += f" (no restart: a smooth stand-in of the input could not be built: {exc})"
        return first
    again = Relaxation(start, opts, targets, input_sha256=fingerprint, **run).run()
    again.message += (f" (restarted from the input {how}, after the first attempt stalled "
                      f"at e = {first.e:.4f} in {first.iterations} iterations)")
    again.wall_time_s += first.wall_time_s
    again.restarted_from = first
    return again


SAFE_SCALE = (1e-30, 1e30)  # radii outside this range are relaxed in rescaled coordinates


def _extreme_scale(mesh):
    """The radius ``R0 = sqrt(|S| / 4 pi)`` of a mesh whose coordinates are so large or small that
    products in the energy would over- or underflow (computed in normalized coordinates), else None."""
    V = mesh.vertices
    s = float(np.ptp(V, axis=0).max())
    u = (V - V.min(axis=0)) / s
    R = s * math.sqrt(float(face_normals_and_areas(u, mesh.faces)[1].sum()) / (4 * math.pi))
    return R if not (SAFE_SCALE[0] <= R <= SAFE_SCALE[1]) else None


def _relax_rescaled(mesh, opts: RelaxOptions, L: float, **kwargs) -> RelaxResult:
    """relax() of ``mesh`` / L (radius ~1) with the options in those units, the result back in
    the mesh's units: W is scale invariant when H0 scales like 1/length, c_A like 1/length^4 and
    c_V like 1/length^6. Quantities beyond float64 (a volume of 1e450) come back as inf."""
    def up(p):  # L**p, inf when float64 cannot hold it (a volume of 1e450)
        try:
            return L**p
        except OverflowError:
            return math.inf

    def per(x, p):  # x / L**p in Python floats: beyond float64 it is +-inf (or 0), never a warning
        d = up(p)
        x = float(x)
        if d == 0.0:
            return math.copysign(math.inf, x) if x else 0.0
        return x / d

    def scaled(x, power):
        if x is None or x == 0:
            return x
        y = x / up(power) if power > 0 else x * up(-power)
        if not math.isfinite(y) or (x != 0 and y == 0):
            raise ValueError(f"option value {x!r} cannot be expressed at this mesh's scale (radius {L:.3g}); "
                             "rescale the mesh to ordinary units")
        return y

    c = mesh.vertices.mean(axis=0)
    unit = mesh.with_vertices((mesh.vertices - c) / L)
    o = opts.replace(area=scaled(opts.area, 2), volume=scaled(opts.volume, 3), H0=opts.H0 * L,
                     c_A=scaled(opts.c_A, -4), c_V=scaled(opts.c_V, -6))
    r = relax(unit, o, **kwargs)
    r.mesh = r.mesh.with_vertices(c + L * r.mesh.vertices)
    t = r.terms
    r.terms = EnergyTerms(**{**t.as_dict(), "area": float(t.area) * up(2), "volume": float(t.volume) * up(3), "H0": opts.H0,
                             "total_mean_curvature": float(t.total_mean_curvature) * L})
    M0 = r.targets.total_mean_curvature
    r.targets = Targets(r.targets.area * up(2), r.targets.volume * up(3), None if M0 is None else M0 * L)
    r.H = None if r.H is None else r.H * (1.0 / L)
    r.sigma = None if r.sigma is None else r.sigma * (1.0 / L)
    # lambda_M has units energy / length (M is a length)
    r.multipliers = (per(r.multipliers[0], 2), per(r.multipliers[1], 3)) + tuple(per(x, 1) for x in r.multipliers[2:])
    for rec in r.history:
        rec.update(area=float(rec["area"]) * up(2), volume=float(rec["volume"]) * up(3), lambda_area=per(rec["lambda_area"], 2),
                   lambda_volume=per(rec["lambda_volume"], 3))
        if "lambda_mean_curvature" in rec:
            rec["lambda_mean_curvature"] = per(rec["lambda_mean_curvature"], 1)
    if r.stability is not None:  # eigenvalues energy / length^4; modes normalized by int u^2 dA = 1
        st = r.stability
        st.eigenvalues, st.unit = st.eigenvalues * per(1.0, 4), st.unit * per(1.0, 4)
        st.modes, st.normal_modes = st.modes * per(1.0, 1), st.normal_modes * per(1.0, 1)
        for rec in r.escapes:
            rec["eigenvalue"] *= per(1.0, 4)
    r.options = opts
    r.warnings.append(f"the mesh's radius {L:.3g} is outside [{SAFE_SCALE[0]:g}, {SAFE_SCALE[1]:g}]: relaxed in "
                      "coordinates scaled to radius 1 and scaled back")
    return r


def _read_checkpoint(path) -> dict:
    """The arrays of a checkpoint, or :class:`CheckpointError` saying why it cannot be one."""
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in CHECKPOINT_KEYS if k not in data.files]
            if missing:
                raise CheckpointError(f"'{path}' is not a complete helfrich checkpoint (missing {', '.join(missing)}); "
                                      "it may come from an older version or another program: start afresh")
            return {k: data[k] for k in CHECKPOINT_KEYS + OPTIONAL_CHECKPOINT_KEYS if k in data.files}
    except CheckpointError:
        raise
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint '{path}' does not exist") from None
    except Exception as exc:  # truncated, bad CRC, not a zip, an object array: all mean unusable
        if not zipfile.is_zipfile(path):
            why = "not a .npz file"
        elif "pickle" in str(exc):
            why = "it holds Python objects, which are never loaded"
        else:
            why = f"damaged: {type(exc).__name__}"
        raise CheckpointError(f"'{path}' is not a readable helfrich checkpoint ({why}); delete it and "
                              "start afresh") from None


DISAGREEMENT = 0.02
# A crease or cone the mesh does not resolve: one edge's dihedral angle far above the mesh's
# typical one. Measured on converged results: 1.2-2.3 times the 90th percentile on prolates,
# discocytes (regular and irregular, 642 vertices), a dumbbell (10.8k) and a relaxed cube start;
# 10.4 on the faceted artefacts a coarse bilayer-coupling run reached (fixed mesh and adaptive),
# whose P1 energies all agreed (the cross-check cannot see them). Below SHARP_MIN_DEG an edge is
# resolved whatever its neighbours (the adaptive size field aims at about 6 degrees).
SHARP_RATIO = 4.0
SHARP_MIN_DEG = 15.0


def unresolved_edge(quality: dict) -> bool:
    """True when one edge's dihedral angle is above SHARP_MIN_DEG and SHARP_RATIO times the
    mesh's 90th percentile (``quality`` as from :func:`helfrich.remesh.quality`): a crease or
    cone the mesh does not resolve, on which the P1 estimators can agree."""
    return quality["max_dihedral_deg"] > max(SHARP_MIN_DEG, SHARP_RATIO * quality["dihedral_p90_deg"])


def cross_check_method(method: str) -> str:
    """The estimator whose e cross-checks a run that minimized ``method`` (``RelaxResult.e_check``)."""
    return "regularized" if method != "regularized" else "lumped"


def energies_before_redistributions(history: list, k: int) -> np.ndarray:
    """The energies just before the last (up to) ``k`` redistributions, oldest first, counted back
    from the end of ``history`` while the run stays at the targets on one connectivity (an
    adaptive remesh or a point off the targets ends the count)."""
    ends = []
    for rec in reversed(history):
        if not rec.get("at_target"):
            break
        if "remesh" in rec:  # an adaptive remesh: the energy before it belongs to the old mesh
            break
        if rec["energy_before_redistribution"] is not None:
            ends.append(rec["energy_before_redistribution"])
            if len(ends) == k:
                break
    return np.array(ends[::-1], dtype=float)


def slow_falls(history: list, periods: int = DRIFT_PERIODS) -> np.ndarray | None:
    """The relative falls (periods,) of the energy before each of the last ``periods`` + 1
    redistributions on one mesh when every one is above CYCLE_FTOL and below DRIFT_MAX_FALL (the
    run is drifting slowly rather than converging or still descending); None otherwise."""
    ends = energies_before_redistributions(history, periods + 1)
    if ends.size < periods + 1:
        return None
    falls = -np.diff(ends) / np.abs(ends[1:])
    return falls if np.all(falls > CYCLE_FTOL) and np.all(falls < DRIFT_MAX_FALL) else None


def drift_warning(history: list, status: str, adaptive: bool) -> str | None:
    """The warning for a run that ran out of iterations while its energy was still falling slowly
    across redistributions on one mesh: the energy before each of the last DRIFT_PERIODS + 1 lower
    than the one before by more than CYCLE_FTOL and less than DRIFT_MAX_FALL (relative). On a
    coarse mesh that can be the mesh lowering its discrete energy by degrading (docs/relax.md
    item 6) rather than the shape converging. None otherwise."""
    falls = slow_falls(history) if status == "max_iterations" else None
    if falls is None:
        return None
    remedy = ("a finer size field (a smaller edge_angle or h_max) converges where a coarse one drifts"
              if adaptive else "more iterations (max_iter), or a finer mesh")
    return (f"the energy was still falling slowly when the iterations ran out: by {falls.min():.1e} to "
            f"{falls.max():.1e} (relative) per redistribution period over the last {DRIFT_PERIODS} on this mesh, at "
            f"a dual gradient norm of {history[-1]['gradient_norm']:.1e}; on a coarse mesh that can be the mesh "
            "lowering its discrete energy by degrading its triangles rather than the shape converging (the "
            f"relaxation docs, item 6): {remedy}")


def _genus_warning(mesh, options: RelaxOptions, status: str) -> list:
    """The remedy for a fixed-mesh L-BFGS run on a surface that is not a sphere topologically
    (a torus, say) that ran out of iterations. Measured on tori at v = 0.75 and at the Clifford
    torus's v = 0.7116 (docs/relax.md, "Tori"): L-BFGS did not converge in 2000-3000 iterations
    on the fixed mesh, where Newton converged in 13-43 iterations and an adaptive run in 78."""
    if (status != "max_iterations" or options.adaptive or options.resolved_optimizer != "lbfgs"
            or mesh.topology.euler_characteristic == 2):
        return []
    return [f"this surface is not a sphere topologically (Euler characteristic {mesh.topology.euler_characteristic}): "
            "on tori L-BFGS on a fixed mesh was measured not to converge where Newton does; relax with "
            "optimizer='newton' (--optimizer newton) or adaptive=True (--adaptive)"]


def _result_warnings(e, e_check, q, n_crossing: int = 0, adaptive: bool = False, history: list | None = None,
                     status: str | None = None) -> list:
    """Honest flags: estimators that disagree point at a mesh that cannot resolve the shape
    (creases left from a sharp-edged start, necks narrower than a few triangles); crossing
    faces mean the membrane passes through itself (the local fold checks cannot see that); one
    edge far sharper than the rest is a crease or cone on which the estimators can agree; with
    the run's ``history`` and ``status``, an energy still drifting down when the iterations ran
    out (:func:`drift_warning`)."""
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
    if unresolved_edge(q):
        out.append(f"the normal turns by {q['max_dihedral_deg']:.0f} degrees across one edge, where 90 % of the edges "
                   f"turn it by less than {q['dihedral_p90_deg']:.1f}: the mesh does not resolve the shape there (a "
                   "crease, cone or collapsed neck); the discrete energies undercount such features, so the result "
                   "may be a mesh artefact; "
                   + ("refine the size field (a smaller edge_angle, h_max or h_min)" if adaptive
                      else "refine the start, or relax with adaptive=True (--adaptive)"))
    drift = drift_warning(history, status, adaptive) if history is not None else None
    if drift:
        out.append(drift)
    return out


# the lowest eigenvalue, in kappa_b / R0^4, above which a coarse level's minimum is one on its
# refinements too. Measured on the v = 0.8 prolate: 19.353, 19.361, 19.363 at 2562, 10242 and
# 40962 vertices; the check itself takes 0.3, 1.0 and 8 s there, and 45 s at 163842 vertices
# (docs/stability.md, "Coarse to fine")
CARRY_MARGIN = 1.0


def _clear_minimum(res: RelaxResult) -> bool:
    """A converged run whose check found a minimum with room to spare: a verdict that a refinement
    of its mesh, a nearby equilibrium of the same energy, keeps."""
    st = res.stability
    return (res.status == "converged" and st is not None and st.stable
            and bool(st.reduced.size) and float(st.reduced[0]) >= CARRY_MARGIN)


def relax_coarse_to_fine(mesh, options: RelaxOptions | dict | None = None, *, levels: int = 2,
                         accuracy: float | None = None, callback=None, checkpoint=None, **changes) -> RelaxResult:
    """Relax ``mesh``, then Loop-subdivide and relax again, up to ``levels`` refinements.

    The energy converges at second order in h, so the error of level L is estimated from
    two levels as ``|e_L - e_(L-1)|`` / 3 (Richardson). With ``accuracy`` (relative, e.g. 0.01
    for 1 %) refinement stops as soon as that estimate is below it: a user asking for 1 %
    gets the coarsest mesh that delivers it. Targets are resolved once on the input so every
    level solves the same problem. ``options``, ``changes``, ``callback`` and ``checkpoint``
    as in :func:`relax` (every level rewrites the checkpoint). A level that starts from a
    converged coarser one uses ``refine_optimizer`` (default Newton), the others ``optimizer``.

    With ``stability`` (the default) the check runs on the first level, and again on each later
    level unless the level it refines was found a minimum with its lowest eigenvalue at least
    ``CARRY_MARGIN`` kappa_b / R0^4 above zero. Such a level carries that verdict: its
    ``stability`` holds the coarser level's eigenvalues, its modes mapped onto the finer mesh
    by the Loop subdivision (:meth:`helfrich.StabilityResult.on_refinement`), and ``vertices``
    says where they were computed. The check costs about a second at 10k vertices and 45 s at
    164k (one BLAS thread); :func:`helfrich.stability` runs it on the final mesh on request.

    Returns the last level's :class:`RelaxResult`, with ``levels`` (list of per-level dicts:
    vertices, e, status, iterations, seconds, error_estimate, optimizer, stability_from_level)
    attached.
    """
    integer("levels", levels)
    if accuracy is not None:
        finite_number("accuracy", accuracy, positive=True)
    opts = RelaxOptions.coerce(options, **changes)
    opts = opts.with_targets(opts.targets(mesh))
    per_level = []
    res = None
    current = mesh
    verdict = None  # (level, StabilityResult) of a clear minimum, carried to the refinements of it
    carry = None  # the Loop maps from that level's mesh to the current one, multiplied
    for level in range(levels + 1):
        # from a subdivided equilibrium Newton's quadratic convergence pays at once (measured:
        # 2 iterations against 94-170 of L-BFGS at 2562 and 10242 vertices, benchmarks/refine.py)
        refining = bool(per_level) and per_level[-1]["status"] == "converged"
        level_opts = RelaxOptions.coerce(opts, optimizer=opts.refine_optimizer) if refining else opts
        inherit = refining and verdict is not None
        if inherit:
            level_opts = level_opts.replace(stability=False)
        res = relax(current, level_opts, callback=callback, checkpoint=checkpoint)
        if inherit:  # the check was asked for: carried below, or not due on a run that did not converge
            res.options = res.options.replace(stability=opts.stability)
        carried = inherit and res.status == "converged"
        if carried:
            res.stability = verdict[1].on_refinement(carry, res.mesh)
            res.message += (f"; stability carried from level {verdict[0]} ({verdict[1].vertices} vertices, a minimum "
                            f"with lowest eigenvalue {verdict[1].reduced[0]:.4g} kappa_b/R0^4), not recomputed on "
                            "its refinement (docs/stability.md, 'Coarse to fine')")
        elif not inherit:
            verdict = (level, res.stability) if _clear_minimum(res) else None
            carry = None
        est = abs(res.e - per_level[-1]["e"]) / 3.0 / res.e if per_level else math.nan
        per_level.append({"level": level, "vertices": res.mesh.n_vertices, "e": res.e, "status": res.status,
                          "iterations": res.iterations, "seconds": res.wall_time_s, "error_estimate": est,
                          "optimizer": res.options.resolved_optimizer,
                          "stability_from_level": verdict[0] if carried else None})
        logger.info("level %d: %d vertices, e = %.6f, %s, %d iterations (%s), %.1f s%s", level, res.mesh.n_vertices,
                    res.e, res.status, res.iterations, res.options.resolved_optimizer, res.wall_time_s,
                    f", error ~ {est:.1e}" if per_level[1:] else "")
        if res.status not in ("converged", "max_iterations") or level == levels:
            break
        if accuracy is not None and est < accuracy:
            break
        step = loop_subdivision_matrix(res.mesh)
        if verdict is not None:
            carry = step if carry is None else step @ carry
        current = loop_subdivide(res.mesh, step)
    res.levels = per_level
    return res
