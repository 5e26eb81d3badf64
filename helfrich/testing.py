"""Checks users can run on their own meshes: Taylor tests of the shape gradient; and the
deliberately hard meshes and starts of the stability suite.

If G is the derivative of J, the remainder ``r(t) = |J(X + tV) - J(X) - t <G, V>|`` falls
like t^2; an error in G leaves a first-order remainder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gradient import energy_and_gradient
from .geometry import edge_lengths

__all__ = ["TaylorResult", "taylor_test", "smooth_direction", "nodal_direction", "stress_spheres", "box_start",
           "invaginated_start", "energy_monotone"]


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
    term : {"total", "bending", "area_penalty", "volume_penalty", "area", "volume"}
        Which quantity to check.
    **energy_kwargs
        Passed to :func:`helfrich.energy_and_gradient` (kappa_b, H0, area, volume, c_A,
        c_V, method, smoothing).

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
        r = energy_and_gradient(m, **energy_kwargs)
        value = {"total": r.total, "bending": r.terms.bending, "area_penalty": r.terms.area_penalty,
                 "volume_penalty": r.terms.volume_penalty, "area": r.terms.area, "volume": r.terms.volume}
        grad = {"total": r.gradient, "bending": r.bending_gradient, "area_penalty": r.area_penalty_gradient,
                "volume_penalty": r.volume_penalty_gradient, "area": r.area_gradient, "volume": r.volume_gradient}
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


def stress_spheres(seed: int = 0) -> dict:
    """Unit spheres meshed badly on purpose, each exact value int H^2 = 4 pi (e = 1):

    ``"needles"``: UV sphere (48 x 48), needle triangles and valence-48 poles;
    ``"obtuse"``: icosphere level 4 with jitter 0.45 edge lengths (angles down to ~0.2 degrees);
    ``"graded"``: triangle sizes varying ~10x from pole to pole;
    ``"normal_noise"``: icosphere level 4 with radial noise of 2 % of the edge length (the
    surface itself is rough, so the smooth sphere is only the limit);
    ``"high_valence"``: icosphere level 4 whose 12 valence-5 vertices are made hubs of
    valence 14 by edge flips, leaving 48 valence-3 vertices next to them (vertices stay on the
    sphere; angles down to 2 degrees around each hub).
    """
    import math

    import trimesh

    from .generators import icosphere, irregular_icosphere
    from .mesh import Mesh

    uv = trimesh.creation.uv_sphere(count=[48, 48])
    out = {"needles": Mesh(uv.vertices, uv.faces), "obtuse": irregular_icosphere(4, jitter=0.45, seed=seed + 3)}
    m = icosphere(4)
    X = m.vertices
    th = np.arccos(np.clip(X[:, 2], -1, 1))
    th2 = np.pi * (th / np.pi) ** 1.8
    s = np.sin(th2) / np.maximum(np.sin(th), 1e-12)
    Y = np.column_stack([X[:, 0] * s, X[:, 1] * s, np.cos(th2)])
    pole = np.sin(th) < 1e-12
    Y[pole] = X[pole]
    out["graded"] = Mesh(Y, m.faces)
    h = math.sqrt(m.area / m.n_faces)
    rng = np.random.default_rng(seed)
    out["normal_noise"] = m.with_vertices(X * (1 + 0.02 * h * rng.standard_normal((m.n_vertices, 1))))
    out["high_valence"] = Mesh(X, _hubs(X, m.faces, np.arange(12), rounds=2))
    return out


def _hubs(X, F, hubs, rounds):
    """Raise the valence of ``hubs`` by flipping, ``rounds`` times, every edge opposite a hub
    whose flip adds a new edge at the hub and keeps both new faces facing outwards (convex
    quad); a few dozen flips, so a plain loop is fine here."""
    F = [list(f) for f in np.asarray(F)]

    def outward(f):
        p = X[f]
        return np.dot(np.cross(p[1] - p[0], p[2] - p[0]), p.mean(axis=0)) > 0

    def edge_map():
        emap = {}
        for fi, f in enumerate(F):
            for k in range(3):
                emap[(f[k], f[(k + 1) % 3])] = fi
        return emap

    for _ in range(rounds):
        for hub in hubs:
            emap = edge_map()
            for fi in [i for i, f in enumerate(F) if hub in f]:
                f = F[fi]
                k = f.index(hub)
                a, b = f[(k + 1) % 3], f[(k + 2) % 3]
                if (a, b) not in emap or (b, a) not in emap:  # face already changed by an earlier flip
                    continue
                gi = emap[(b, a)]
                g = F[gi]
                w = g[(g.index(b) + 2) % 3]
                if (hub, w) in emap or (w, hub) in emap or w == hub:
                    continue
                if not (outward([hub, a, w]) and outward([hub, w, b])):
                    continue
                F[fi], F[gi] = [hub, a, w], [hub, w, b]
                emap = edge_map()
    return np.array(F, dtype=np.int64)


def box_start(extents=(1.0, 1.0, 3.0), subdivisions: int = 4):
    """A box with sharp 90-degree creases, midpoint-subdivided ``subdivisions`` times
    (4: 1538 vertices): a far-from-equilibrium relaxation start."""
    import trimesh

    from .mesh import Mesh

    tm = trimesh.creation.box(extents=extents)
    for _ in range(subdivisions):
        tm = trimesh.Trimesh(tm.vertices, tm.faces, process=False).subdivide()
    return Mesh(tm.vertices, tm.faces)


def invaginated_start(subdivisions: int = 3):
    """An icosphere whose cap above z = 0.2 is mirrored inwards (and narrowed by 15 %): a
    stomatocyte start, not star-shaped from its centroid, with a sharp rim."""
    from .generators import icosphere
    from .mesh import Mesh

    m = icosphere(subdivisions)
    X = m.vertices.copy()
    top = X[:, 2] > 0.2
    X[top, 2] = 0.4 - X[top, 2]
    X[top, :2] *= 0.85
    return Mesh(X, m.faces)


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
