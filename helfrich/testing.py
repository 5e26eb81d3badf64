"""Checks users can run on their own meshes and runs: Taylor tests of the shape gradient, and
the monotone-energy check and the lowest state of its last mesh of a relaxation history. The deliberately hard meshes and starts
of the stability suite are in :mod:`helfrich.stress`.

If G is the derivative of J, the remainder ``r(t) = |J(X + tV) - J(X) - t <G, V>|`` falls
like t^2; an error in G leaves a first-order remainder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gradient import energy_and_gradient
from .geometry import edge_lengths

__all__ = ["TaylorResult", "taylor_test", "smooth_direction", "nodal_direction", "energy_monotone",
           "lowest_on_last_mesh"]


@dataclass
class TaylorResult:
    """Steps, remainders and the observed orders between consecutive steps."""

    steps: np.ndarray
    remainders: np.ndarray
    orders: np.ndarray
    slope: float
    directional_derivative: float

    def __str__(self) -> str:
        lines = ["        t     remainder   order"]
        for k, (t, r) in enumerate(zip(self.steps, self.remainders)):
            o = f"{self.orders[k - 1]:7.3f}" if k else "       "
            lines.append(f"{t:9.3e}  {r:11.4e} {o}")
        lines.append(f"fitted slope {self.slope:.3f} (2 for an exact gradient)")
        return "\n".join(lines)


def smooth_direction(mesh, seed: int = 0) -> np.ndarray:
    """A random smooth displacement field (n, 3): low-order polynomials of the position."""
    rng = np.random.default_rng(seed)
    X = mesh.vertices - mesh.vertices.mean(axis=0)
    X = X / np.abs(X).max()
    basis = np.column_stack([X, X**2, X[:, [0]] * X[:, [1]], X[:, [1]] * X[:, [2]], np.sin(3 * X)])
    V = basis @ rng.standard_normal((basis.shape[1], 3))
    return V / np.linalg.norm(V, axis=1).max()


def nodal_direction(mesh, seed: int = 0) -> np.ndarray:
    """Independent random vectors at every vertex (n, 3), scaled to max length 1."""
    V = np.random.default_rng(seed).standard_normal(mesh.vertices.shape)
    return V / np.linalg.norm(V, axis=1).max()


def taylor_test(mesh, direction=None, *, t0: float | None = None, halvings: int = 5, verbose: bool = True,
                term: str = "total", **energy_kwargs) -> TaylorResult:
    """Observed order of the remainder of the first-order Taylor expansion of J.

    Parameters
    ----------
    mesh : Mesh
    direction : (n, 3) array, optional
        Displacement field V; a random nodal field by default.
    t0 : float, optional
        Largest step; default 0.2 % of the mean edge length (per unit max ``|V|``).
    halvings : int
        Number of halvings of t (at least 4 to fit a meaningful slope).
    term : {"total", "bending", "ade", "area_penalty", "volume_penalty", "area", "volume", "total_mean_curvature"}
        Which quantity to check.
    **energy_kwargs
        Passed to :func:`helfrich.energy_and_gradient` (kappa_b, H0, area, volume, c_A,
        c_V, method, smoothing, ade_modulus, reduced_area_difference0).

    Returns
    -------
    TaylorResult
        ``slope`` close to 2 means the gradient is the derivative of J.

    Examples
    --------
    >>> import helfrich
    >>> from helfrich.testing import taylor_test
    >>> r = taylor_test(helfrich.irregular_icosphere(2), H0=0.5, verbose=False)
    >>> bool(1.9 < r.slope < 2.1)
    True
    """
    if halvings < 1:
        raise ValueError(f"halvings must be >= 1, got {halvings}")
    V = nodal_direction(mesh) if direction is None else np.asarray(direction, dtype=np.float64)
    if V.shape != mesh.vertices.shape:
        raise ValueError(f"direction must have shape {mesh.vertices.shape}, got {V.shape}")
    if t0 is None:
        t0 = 0.002 * float(edge_lengths(mesh.vertices, mesh.topology.edges).mean())

    def value_and_grad(m, with_grad):
        r = energy_and_gradient(m, mean_curvature_gradient=True, **energy_kwargs)
        value = {"total": r.total, "bending": r.terms.bending, "ade": r.terms.ade, "area_penalty": r.terms.area_penalty,
                 "volume_penalty": r.terms.volume_penalty, "area": r.terms.area, "volume": r.terms.volume,
                 "total_mean_curvature": r.terms.total_mean_curvature}
        grad = {"total": r.gradient, "bending": r.bending_gradient, "ade": r.ade_gradient,
                "area_penalty": r.area_penalty_gradient, "volume_penalty": r.volume_penalty_gradient,
                "area": r.area_gradient, "volume": r.volume_gradient, "total_mean_curvature": r.mean_curvature_gradient}
        if term not in value:
            raise ValueError(f"unknown term {term!r}; choose one of {', '.join(value)}")
        return value[term], (grad[term] if with_grad else None)

    J0, G = value_and_grad(mesh, True)
    dJ = float(np.sum(G * V))
    steps = t0 * 0.5 ** np.arange(halvings + 1)
    rem = np.array([abs(value_and_grad(mesh.with_vertices(mesh.vertices + t * V), False)[0] - J0 - t * dJ)
                    for t in steps])
    with np.errstate(divide="ignore", invalid="ignore"):
        orders = np.log2(rem[:-1] / rem[1:])
    slope = float(np.polyfit(np.log(steps), np.log(np.maximum(rem, 1e-300)), 1)[0])
    res = TaylorResult(steps, rem, orders, slope, dJ)
    if verbose:
        print(res)
    return res


def energy_monotone(history, rtol: float = 1e-12) -> bool:
    """True if W never rose between two consecutive accepted iterations at the constraint
    targets of a :func:`helfrich.relax` history, the documented tangential redistribution
    aside (its record carries the energy just before it, which is compared instead)."""
    for prev, rec in zip(history, history[1:]):
        if prev["at_target"] and rec["at_target"]:
            before = rec["energy_before_redistribution"]
            if (rec["energy"] if before is None else before) > prev["energy"] * (1 + rtol):
                return False
    return True


def lowest_on_last_mesh(history) -> float:
    """The lowest energy W at the targets on the last connectivity of a :func:`helfrich.relax`
    history: every iterate from the last remeshing event on (the whole run without one) and
    every state just before a redistribution there. A run ends at its last mesh's lowest state
    when its ``energy`` is no higher."""
    last = max([i for i, h in enumerate(history) if "remesh" in h] + [0])
    return min([h["energy"] for h in history[last:] if h["at_target"]]
               + [h["energy_before_redistribution"] for h in history[last + 1:]
                  if h["at_target"] and h["energy_before_redistribution"] is not None])
