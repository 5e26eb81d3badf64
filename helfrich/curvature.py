"""Mean curvature of closed triangle meshes: the lifted distributional curvature and
classical baselines, by name.

Sign convention: H = (k1 + k2)/2 with outward normals, so H = 1/R > 0 on a sphere.
The estimators themselves ("regularized", "consistent", "lumped", "cotan") are classes in
:mod:`helfrich.estimators`; every ``method`` argument accepts their names or an instance.
"""

from __future__ import annotations

from .estimators import (
    ANALYSIS_RTOL,
    DEFAULT_SMOOTHING,
    ESTIMATORS,
    METHODS,
    STATE_RTOL,
    CurvatureState,
    Estimator,
    get_estimator,
    jump_rhs,
    smoothing_length2,
)
from .validate import finite_number

__all__ = ["METHODS", "DEFAULT_SMOOTHING", "STATE_RTOL", "ANALYSIS_RTOL", "CurvatureState", "curvature_state",
           "mean_curvature", "jump_rhs", "smoothing_length2"]


def curvature_state(mesh, method: str | Estimator = "regularized", smoothing: float = DEFAULT_SMOOTHING,
                    solver: str = "auto", *, cache: bool = True, rtol: float | None = None) -> CurvatureState:
    """Solve the state problem of ``method`` on ``mesh``, once per mesh.

    The state is cached on the mesh (meshes are immutable) per estimator, smoothing and solver:
    :func:`mean_curvature`, :func:`helfrich.bending_energy`, :func:`helfrich.energy` and
    :func:`helfrich.energy_and_gradient` on the same mesh and method share one solve. The
    returned state is that shared object: read it, do not modify it. ``cache=False`` solves
    afresh without storing; ``mesh.clear_cache()`` frees the stored states.

    Parameters
    ----------
    mesh : Mesh
    method : {"regularized", "consistent", "lumped", "cotan"} or Estimator
    smoothing : float
        Dimensionless c of ``alpha = c h R0`` ("regularized" only), > 0.
    solver : {"auto", "direct", "cg", "amg"}
        Linear solver for the state (and adjoint) problems.
    rtol : float, optional
        Relative residual the state's iterative solves must meet. A cached state solved to a
        looser tolerance is refined, warm-started from its own fields (the gradient asks for
        :data:`STATE_RTOL` this way after :func:`mean_curvature` solved to
        :data:`ANALYSIS_RTOL`). None, the default, takes a cached state as it is and solves a
        new one to :data:`STATE_RTOL`.

    Examples
    --------
    >>> import helfrich
    >>> st = helfrich.curvature_state(helfrich.icosphere(3), "lumped")
    >>> st.method, st.kappa.shape
    ('lumped', (642,))
    """
    est = get_estimator(method, smoothing)
    if rtol is not None and not finite_number("rtol", rtol, positive=True) < 1.0:
        raise ValueError(f"rtol must be below 1 (a relative residual, e.g. 1e-8), got {rtol!r}")
    fresh_rtol = STATE_RTOL if rtol is None else rtol
    if not cache:
        return est.state(mesh, solver, rtol=fresh_rtol)
    # built-in estimators are equal when class and smoothing are; a user's instance is its own key
    key = ((type(est), getattr(est, "smoothing", None)) if type(est) in ESTIMATORS.values() else (id(est),)) + (solver,)
    st = mesh._states.get(key)
    if st is None:
        st = mesh._states[key] = est.state(mesh, solver, rtol=fresh_rtol)
    elif rtol is not None:
        st = mesh._states[key] = refined(mesh, st, rtol, solver)
    return st


def refined(mesh, st: CurvatureState, rtol: float, solver: str = "auto") -> CurvatureState:
    """``st`` itself if its solves met ``rtol``, else a new state of the same mesh refined to
    ``rtol`` from ``st``'s fields (geometry and matrices shared; ``st`` is left as it was)."""
    return st if st.rtol <= rtol else st.estimator.state(mesh, solver, rtol=rtol, start=st)


def mean_curvature(mesh, method: str | Estimator = "regularized", smoothing: float = DEFAULT_SMOOTHING, *,
                   rtol: float = ANALYSIS_RTOL):
    """Nodal mean curvature H = (k1 + k2)/2 (n,), positive on an outward sphere (H = 1/R).

    The state behind it is cached on the mesh: a following :func:`helfrich.bending_energy` or
    :func:`helfrich.energy` with the same method does not solve again, and
    :func:`helfrich.energy_and_gradient` only refines it to :data:`STATE_RTOL`.

    Parameters
    ----------
    mesh : Mesh
        Closed, outward-oriented.
    method : {"regularized", "consistent", "lumped", "cotan"} or Estimator
        See :mod:`helfrich.estimators`. The default stays accurate on irregular meshes.
    smoothing : float
        Dimensionless smoothing of the regularized lifting.
    rtol : float
        Relative residual of the state's iterative solves ("regularized" and "consistent" on
        meshes where they iterate). The default :data:`ANALYSIS_RTOL` (1e-8) moves H by about
        that much relative, far below any mesh's discretization error, and takes a third less
        time than :data:`STATE_RTOL` (1e-10). An energy taken from this state afterwards
        carries that noise too (1e-10 to a few 1e-9 relative): for finite differences of the
        energy, evaluate it on meshes of its own, or pass ``rtol=helfrich.curvature.STATE_RTOL``.

    Examples
    --------
    >>> import helfrich
    >>> H = helfrich.mean_curvature(helfrich.icosphere(4, radius=2.0))
    >>> bool(abs(H.mean() - 0.5) < 1e-3)
    True
    """
    return curvature_state(mesh, method, smoothing, rtol=rtol).kappa.copy()  # the caller's to modify
