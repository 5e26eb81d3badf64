"""Mean curvature of closed triangle meshes: the lifted distributional curvature and
classical baselines, by name.

Sign convention: H = (k1 + k2)/2 with outward normals, so H = 1/R > 0 on a sphere.
The estimators themselves ("regularized", "consistent", "lumped", "cotan") are classes in
:mod:`helfrich.estimators`; every ``method`` argument accepts their names or an instance.
"""

from __future__ import annotations

from .estimators import (
    DEFAULT_SMOOTHING,
    ESTIMATORS,
    METHODS,
    CurvatureState,
    Estimator,
    get_estimator,
    jump_rhs,
    smoothing_length2,
)

__all__ = ["METHODS", "DEFAULT_SMOOTHING", "CurvatureState", "curvature_state", "mean_curvature", "jump_rhs",
           "smoothing_length2"]


def curvature_state(mesh, method: str | Estimator = "regularized", smoothing: float = DEFAULT_SMOOTHING,
                    solver: str = "auto", *, cache: bool = True) -> CurvatureState:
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

    Examples
    --------
    >>> import helfrich
    >>> st = helfrich.curvature_state(helfrich.icosphere(3), "lumped")
    >>> st.method, st.kappa.shape
    ('lumped', (642,))
    """
    est = get_estimator(method, smoothing)
    if not cache:
        return est.state(mesh, solver)
    # built-in estimators are equal when class and smoothing are; a user's instance is its own key
    key = ((type(est), getattr(est, "smoothing", None)) if type(est) in ESTIMATORS.values() else (id(est),)) + (solver,)
    st = mesh._states.get(key)
    if st is None:
        st = mesh._states[key] = est.state(mesh, solver)
    return st


def mean_curvature(mesh, method: str | Estimator = "regularized", smoothing: float = DEFAULT_SMOOTHING):
    """Nodal mean curvature H = (k1 + k2)/2 (n,), positive on an outward sphere (H = 1/R).

    The state behind it is cached on the mesh: a following :func:`helfrich.bending_energy` or
    :func:`helfrich.energy` with the same method does not solve again.

    Parameters
    ----------
    mesh : Mesh
        Closed, outward-oriented.
    method : {"regularized", "consistent", "lumped", "cotan"} or Estimator
        See :mod:`helfrich.estimators`. The default stays accurate on irregular meshes.
    smoothing : float
        Dimensionless smoothing of the regularized lifting.

    Examples
    --------
    >>> import helfrich
    >>> H = helfrich.mean_curvature(helfrich.icosphere(4, radius=2.0))
    >>> bool(abs(H.mean() - 0.5) < 1e-3)
    True
    """
    return curvature_state(mesh, method, smoothing).kappa.copy()  # the caller's to modify
