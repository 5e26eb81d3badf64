"""Mean curvature of closed triangle meshes: the lifted distributional curvature and
classical baselines, by name.

Sign convention: H = (k1 + k2)/2 with outward normals, so H = 1/R > 0 on a sphere.
The estimators themselves ("regularized", "consistent", "lumped", "cotan") are classes in
:mod:`helfrich.estimators`; every ``method`` argument accepts their names or an instance.
"""

from __future__ import annotations

from .estimators import (
    DEFAULT_SMOOTHING,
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
                    solver: str = "auto") -> CurvatureState:
    """Solve the state problem of ``method`` on ``mesh``.

    Parameters
    ----------
    mesh : Mesh
    method : {"regularized", "consistent", "lumped", "cotan"} or Estimator
    smoothing : float
        Dimensionless c of ``alpha = c h R0`` ("regularized" only), > 0.
    solver : {"auto", "direct", "cg"}
        Linear solver for the state (and adjoint) problems.

    Examples
    --------
    >>> import helfrich
    >>> st = helfrich.curvature_state(helfrich.icosphere(3), "lumped")
    >>> st.method, st.kappa.shape
    ('lumped', (642,))
    """
    return get_estimator(method, smoothing).state(mesh, solver)


def mean_curvature(mesh, method: str | Estimator = "regularized", smoothing: float = DEFAULT_SMOOTHING):
    """Nodal mean curvature H = (k1 + k2)/2 (n,), positive on an outward sphere (H = 1/R).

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
    return curvature_state(mesh, method, smoothing).kappa
