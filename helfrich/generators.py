"""Closed test surfaces with exact geometry: spheres, ellipsoids, tori, and seeded
irregular variants whose vertices still lie on the exact surface; and starts for each branch
of the phase diagram (:func:`branch_start`), the cup and the budded pear among them meshed as
surfaces of revolution (:func:`surface_of_revolution`).

Irregular variants move every vertex tangentially (on the exact surface) by a random
vector of length ``jitter`` times its mean incident edge length, in a random direction.
Steps that would fold a triangle (flip its normal against the exact surface normal) are
halved for the vertices involved until no triangle is folded.
"""

from __future__ import annotations

import math

import numpy as np

from .mesh import Mesh
from .validate import finite_number

__all__ = [
    "icosphere",
    "ellipsoid",
    "torus",
    "irregular_icosphere",
    "irregular_ellipsoid",
    "irregular_torus",
    "icosphere_subdivisions_for",
    "branch_start",
    "surface_of_revolution",
    "stomatocyte",
    "stomatocyte_profile",
    "budded_pear",
    "budded_pear_profile",
    "reference_surface",
]


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + 5.0**0.5) / 2.0
    V = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
        dtype=np.float64,
    )
    F = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
        dtype=np.int64,
    )
    return V / np.linalg.norm(V, axis=1)[:, None], F


def _subdivide(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One 1-to-4 split; new vertices at edge midpoints, projected to the unit sphere."""
    n = V.shape[0]
    he = np.stack([F[:, [0, 1, 2]], F[:, [1, 2, 0]]], axis=2).reshape(-1, 2)  # (3m, 2)
    key = np.minimum(he[:, 0], he[:, 1]) * n + np.maximum(he[:, 0], he[:, 1])
    uniq, inv = np.unique(key, return_inverse=True)
    a, b = uniq // n, uniq % n
    mid = V[a] + V[b]
    mid /= np.linalg.norm(mid, axis=1)[:, None]
    e = (inv.reshape(-1, 3) + n).astype(np.int64)  # midpoint of edges (0,1), (1,2), (2,0)
    c0, c1, c2 = F[:, 0], F[:, 1], F[:, 2]
    F2 = np.concatenate(
        [np.stack([c0, e[:, 0], e[:, 2]], 1), np.stack([c1, e[:, 1], e[:, 0]], 1),
         np.stack([c2, e[:, 2], e[:, 1]], 1), np.stack([e[:, 0], e[:, 1], e[:, 2]], 1)]
    )
    return np.concatenate([V, mid]), F2


def _unit_icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    if int(subdivisions) != subdivisions or subdivisions < 0:
        raise ValueError(f"subdivisions must be a non-negative integer, got {subdivisions!r}")
    V, F = _icosahedron()
    for _ in range(int(subdivisions)):
        V, F = _subdivide(V, F)
    return V, F


def icosphere_subdivisions_for(n_vertices: int) -> int:
    """Smallest subdivision level whose icosphere has at least ``n_vertices`` (10 4^s + 2)."""
    s = 0
    while 10 * 4**s + 2 < n_vertices:
        s += 1
    return s


def icosphere(subdivisions: int = 4, radius: float = 1.0) -> Mesh:
    """Geodesic sphere: icosahedron split 1-to-4 ``subdivisions`` times, projected.

    Vertices: 10 4^s + 2 (s = 5: 10 242; s = 6: 40 962).

    Examples
    --------
    >>> import helfrich
    >>> helfrich.icosphere(1).n_vertices
    42
    """
    radius = finite_number("radius", radius, positive=True)
    V, F = _unit_icosphere(subdivisions)
    return Mesh(radius * V, F)


def ellipsoid(a: float = 1.0, b: float = 1.5, c: float = 0.8, resolution: int = 4) -> Mesh:
    """Ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1: an icosphere of level ``resolution``
    stretched along the axes (a structured mesh, vertices on the exact surface)."""
    axes = _semi_axes(a, b, c)
    V, F = _unit_icosphere(resolution)
    return Mesh(V * axes, F)


def _semi_axes(a, b, c) -> np.ndarray:
    """The semi-axes as a (3,) array, each a finite positive number (``ValueError`` naming it)."""
    return np.array([finite_number(name, x, positive=True) for name, x in zip("abc", (a, b, c))])


def _torus_grid(nu: int, nv: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    p00 = (i * nv + j).ravel()
    p10 = (((i + 1) % nu) * nv + j).ravel()
    p01 = (i * nv + (j + 1) % nv).ravel()
    p11 = (((i + 1) % nu) * nv + (j + 1) % nv).ravel()
    return np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)]).astype(np.int64)


def _torus_point(u, v, R, r):
    return np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], axis=-1)


def _torus_sizes(R: float, r: float, resolution) -> tuple[int, int]:
    if np.ndim(resolution) == 0:
        nv = int(resolution)
        nu = max(3, int(round(nv * R / r)))
    else:
        nu, nv = (int(x) for x in resolution)
    if nu < 3 or nv < 3:
        raise ValueError(f"torus needs at least 3 segments each way, got ({nu}, {nv})")
    return nu, nv


def torus(R: float = 3.0, r: float = 1.0, resolution=32) -> Mesh:
    """Torus of revolution about z, centre-line radius ``R``, tube radius ``r`` < R.

    ``resolution`` is the number of segments around the tube (the ring gets
    ``round(resolution R / r)``), or a pair (n_ring, n_tube). Quads on the (u, v)
    parameter grid are split along one diagonal.
    """
    R, r = finite_number("R", R), finite_number("r", r)
    if not 0 < r < R:
        raise ValueError(f"torus needs 0 < r < R, got R={R}, r={r}")
    nu, nv = _torus_sizes(R, r, resolution)
    u, v = np.meshgrid(2 * np.pi * np.arange(nu) / nu, 2 * np.pi * np.arange(nv) / nv, indexing="ij")
    return Mesh(_torus_point(u.ravel(), v.ravel(), R, r), _torus_grid(nu, nv))


# --- irregular variants -------------------------------------------------------------------------


def _mean_incident_edge(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    lens = np.linalg.norm(V[he[:, 0]] - V[he[:, 1]], axis=1)
    n = V.shape[0]
    return np.bincount(he[:, 0], lens, n) / np.bincount(he[:, 0], minlength=n)


def _jitter(place, params0, tangent_step, normal_of, F, rng, max_halvings=30):
    """Move parameters by ``tangent_step`` (n, d), halving the step of vertices of folded
    faces until no face normal turns against the exact surface normal."""
    scale = np.ones(params0.shape[0])
    for _ in range(max_halvings):
        p = params0 + scale[:, None] * tangent_step
        X = place(p)
        c = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
        centroid_normal = normal_of(X[F].mean(axis=1))
        # folded, or squeezed to a sliver much thinner than before
        folded = np.einsum("ij,ij->i", c, centroid_normal) <= 0.05 * np.linalg.norm(c, axis=1)
        if not folded.any():
            return X
        bad = np.unique(F[folded].ravel())
        scale[bad] *= 0.5
    return place(params0)


def _random_directions(rng, n, dim):
    d = rng.standard_normal((n, dim))
    return d / np.linalg.norm(d, axis=1)[:, None]


def irregular_icosphere(subdivisions: int = 4, radius: float = 1.0, jitter: float = 0.3, seed: int = 0) -> Mesh:
    """Icosphere with every vertex slid on the sphere by ``jitter`` x its mean edge length
    in a random tangent direction (seeded; fold-free)."""
    radius = finite_number("radius", radius, positive=True)
    return irregular_ellipsoid(radius, radius, radius, subdivisions, jitter=jitter, seed=seed)


def irregular_ellipsoid(
    a: float = 1.0, b: float = 1.5, c: float = 0.8, resolution: int = 4, jitter: float = 0.3, seed: int = 0
) -> Mesh:
    """Ellipsoid whose vertices are slid along the exact surface at random (seeded).

    Vertices move on the unit sphere before the axis stretch, by ``jitter`` times the
    mean incident edge length *measured on the ellipsoid*, so they stay on the exact
    surface and the local jitter-to-edge ratio is as asked.
    """
    axes = _semi_axes(a, b, c)
    jitter = finite_number("jitter", jitter, nonnegative=True)
    rng = np.random.default_rng(seed)
    S, F = _unit_icosphere(resolution)
    X0 = S * axes
    h = _mean_incident_edge(X0, F)
    d = _random_directions(rng, S.shape[0], 3)
    d -= np.einsum("ij,ij->i", d, S)[:, None] * S  # tangent to the sphere
    d /= np.linalg.norm(d, axis=1)[:, None]
    # length of the step on the ellipsoid per unit step on the sphere along d
    stretch = np.linalg.norm(d * axes, axis=1)
    step = (jitter * h / stretch)[:, None] * d

    def place(p):
        return p / np.linalg.norm(p, axis=1)[:, None] * axes

    def normal_of(x):
        g = x / axes**2
        return g / np.linalg.norm(g, axis=1)[:, None]

    return Mesh(_jitter(place, S, step, normal_of, F, rng), F)


def irregular_torus(R: float = 3.0, r: float = 1.0, resolution=32, jitter: float = 0.3, seed: int = 0) -> Mesh:
    """Structured torus with every vertex slid on the exact torus by ``jitter`` x its mean
    edge length in a random direction (seeded; fold-free)."""
    R, r = finite_number("R", R), finite_number("r", r)
    if not 0 < r < R:
        raise ValueError(f"torus needs 0 < r < R, got R={R}, r={r}")
    jitter = finite_number("jitter", jitter, nonnegative=True)
    rng = np.random.default_rng(seed)
    nu, nv = _torus_sizes(R, r, resolution)
    u, v = np.meshgrid(2 * np.pi * np.arange(nu) / nu, 2 * np.pi * np.arange(nv) / nv, indexing="ij")
    P = np.stack([u.ravel(), v.ravel()], axis=1)
    F = _torus_grid(nu, nv)

    def place(p):
        return _torus_point(p[:, 0], p[:, 1], R, r)

    X0 = place(P)
    h = _mean_incident_edge(X0, F)
    d = _random_directions(rng, P.shape[0], 2)
    # metric of the parametrization: |dx| = sqrt(((R + r cos v) du)^2 + (r dv)^2)
    stretch = np.hypot((R + r * np.cos(P[:, 1])) * d[:, 0], r * d[:, 1])
    step = (jitter * h / stretch)[:, None] * d

    def normal_of(x):
        rho = np.hypot(x[:, 0], x[:, 1])
        centre = np.stack([R * x[:, 0] / rho, R * x[:, 1] / rho, np.zeros_like(rho)], axis=1)
        g = x - centre
        return g / np.linalg.norm(g, axis=1)[:, None]

    return Mesh(_jitter(place, P, step, normal_of, F, rng), F)


def surface_of_revolution(r, z, edge=0.08) -> Mesh:
    """The closed surface swept by the profile (r(s), z(s)) about the z axis, meshed in rings:
    rings every ``edge`` of arc length, each with round(2 pi r / edge) vertices (at least 3),
    alternate rings turned by half a segment, neighbouring rings zipped by angle, a fan at
    each pole. Edges are about ``edge`` long everywhere, so necks and cups are sampled as
    finely as the rest (a conformal or equal-area map of a sphere is not: behind a neck of
    radius 0.15 it leaves a few vertices for a whole inner sphere, or slivers).

    Parameters
    ----------
    r, z : (k,) array_like
        The profile sampled densely from one pole to the other: r = 0 exactly at both ends
        and r > 0 in between. It may fold back in z (a cup).
    edge : float or (k,) array_like
        Target edge length, in the profile's units: one for the whole surface, or one per
        profile sample for a graded mesh (rings then lie at equal steps of the integral of
        ds / edge, each with round(2 pi r / edge) vertices at its own edge), e.g. fine at a neck
        and coarse on the bulbs.

    Returns
    -------
    Mesh
        Faces oriented outwards (:class:`helfrich.Mesh` fixes the global orientation).
    """
    r, z = np.asarray(r, dtype=float), np.asarray(z, dtype=float)
    if r.ndim != 1 or r.shape != z.shape or r.size < 8 or r[0] != 0 or r[-1] != 0 or np.any(r[1:-1] <= 0):
        raise ValueError("the profile must be two 1-D arrays of the same length (at least 8 samples), with r = 0 "
                         "at both ends and r > 0 in between")
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(r), np.diff(z)))])
    graded = np.ndim(edge) > 0
    if graded:
        h = np.asarray(edge, dtype=float)
        if h.shape != r.shape or not np.all(h > 0) or not 4 * h.max() < s[-1]:
            raise ValueError(f"a graded edge must have one positive length per profile sample ({r.size}), each "
                             f"well below the profile's length {s[-1]:.3g}")
        t = np.concatenate([[0.0], np.cumsum(np.diff(s) * 2.0 / (h[1:] + h[:-1]))])  # rings at equal steps of it
        n_rings = max(int(round(t[-1])) - 1, 2)
        sk = np.interp(np.linspace(0.0, t[-1], n_rings + 2)[1:-1], t, s)
        ek = np.interp(sk, s, h)
    else:
        if not (edge > 0 and 4 * edge < s[-1]):
            raise ValueError(f"edge must be positive and well below the profile's length {s[-1]:.3g}, got {edge!r}")
        n_rings = max(int(round(s[-1] / edge)) - 1, 2)
        sk = np.linspace(0.0, s[-1], n_rings + 2)[1:-1]
        ek = edge
    rk, zk = np.interp(sk, s, r), np.interp(sk, s, z)
    counts = np.maximum(np.round(2 * np.pi * rk / ek).astype(np.int64), 3)
    start = np.concatenate([[1], 1 + np.cumsum(counts)])  # vertex 0: first pole; rings; last vertex: other pole
    ring = np.repeat(np.arange(n_rings), counts)
    local = np.arange(counts.sum()) - (start[ring] - 1)
    phi = 2 * np.pi * (local + 0.5 * (ring % 2)) / counts[ring]
    V = np.concatenate([[[0.0, 0.0, z[0]]], np.stack([rk[ring] * np.cos(phi), rk[ring] * np.sin(phi), zk[ring]], 1),
                        [[0.0, 0.0, z[-1]]]])
    last = V.shape[0] - 1
    faces = [_fan(0, start[0], counts[0], reverse=True)]
    faces += [_zip_rings(start[k], counts[k], start[k + 1], counts[k + 1], 0.5 * (k % 2), 0.5 * ((k + 1) % 2))
              for k in range(n_rings - 1)]
    faces.append(_fan(last, start[-2], counts[-1], reverse=False))
    return Mesh(V, np.concatenate(faces))


def _fan(pole, first, n, reverse):
    i = first + np.arange(n)
    j = first + (np.arange(n) + 1) % n
    p = np.full(n, pole)
    return np.stack([p, j, i] if reverse else [i, j, p], axis=1)


def _zip_rings(a0, na, b0, nb, oa, ob):
    """Triangles between ring A (na vertices from index a0, angles 2 pi (i + oa) / na) and the
    ring B above it: walk both rings by increasing angle; each step forward on A makes
    (a_i, a_i+1, b_j), each step on B makes (a_i, b_j+1, b_j), so neighbours share edges in
    opposite directions."""
    ta = 2 * np.pi * (np.arange(1, na + 1) + oa) / na  # the next A vertex of each A step
    tb = 2 * np.pi * (np.arange(1, nb + 1) + ob) / nb
    # both rings start at their first vertex; the one that starts later in angle is advanced
    # first, so that each step's triangle spans the smallest angular gap
    is_a = np.concatenate([np.ones(na, bool), np.zeros(nb, bool)])
    order = np.argsort(np.concatenate([ta, tb]), kind="stable")
    is_a = is_a[order]
    ia = np.cumsum(is_a) - is_a  # A steps done before this one
    ib = np.cumsum(~is_a) - ~is_a
    ai, an = a0 + ia % na, a0 + (ia + 1) % na
    bj, bn = b0 + ib % nb, b0 + (ib + 1) % nb
    return np.where(is_a[:, None], np.stack([ai, an, bj], 1), np.stack([ai, bn, bj], 1))


def _arc(center, radius, a0, a1, n):
    t = np.linspace(a0, a1, n)
    return center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)


def _profile(pieces):
    """Concatenate (r, z) pieces, dropping each piece's first point (the previous one's last)."""
    r = np.concatenate([pieces[0][0]] + [p[0][1:] for p in pieces[1:]])
    z = np.concatenate([pieces[0][1]] + [p[1][1:] for p in pieces[1:]])
    r[0] = r[-1] = 0.0
    return np.maximum(r, 0.0), z


def stomatocyte_profile(reduced_volume: float = 0.55, neck: float = 0.15, lip: float = 0.08):
    """The profile (r, z) of :func:`stomatocyte`, from the bottom pole (r = 0, z = -1) over the
    lip to the inner sphere's pole, sampled densely (4498 points); see :func:`stomatocyte`."""
    v = float(reduced_volume)
    if not 0.2 <= v <= 0.85:
        raise ValueError(f"a stomatocyte start needs 0.2 <= reduced_volume <= 0.85, got {reduced_volume}")
    ri = _solve_monotone(lambda x: (1 - x**3) / (1 + x**2) ** 1.5 - v, 0.0, 0.95)
    rho, x = lip, neck + lip
    cz = math.sqrt((1 - rho) ** 2 - x**2)  # lip centre: inside the unit sphere, tangent to it
    zc = cz - math.sqrt((ri + rho) ** 2 - x**2)  # inner centre: tangent to the lip from inside
    a_out = math.atan2(cz, x)  # direction of the lip centre seen from the origin
    a_in = math.atan2(cz - zc, x)  # ... and from the inner centre
    n = 1500
    outer = _arc((0.0, 0.0), 1.0, -0.5 * np.pi, a_out, n)
    lip_arc = _arc((x, cz), rho, a_out, a_in + np.pi, n)  # over the top and down into the cup
    inner = _arc((0.0, zc), ri, a_in, -0.5 * np.pi, n)
    return _profile([outer, lip_arc, inner])


def stomatocyte(reduced_volume: float = 0.55, edge: float = 0.08, neck: float = 0.15, lip: float = 0.08) -> Mesh:
    """A cup: a unit sphere with a spherical invagination open to the outside through a neck at
    the top (a stomatocyte start), meshed by :func:`surface_of_revolution`.

    The profile is three circle arcs, tangent where they meet: the outer sphere (radius 1), a lip
    of radius ``lip`` whose innermost point is at radius ``neck`` from the axis, and the inner
    sphere (radius r_i) hanging from the lip. r_i is chosen so that the two nested spheres alone
    have the requested reduced volume, (1 - r_i^3) / (1 + r_i^2)^(3/2) = v; the lip moves v by
    about 0.01, which a relaxation's volume homotopy absorbs. Needs 0.2 <= v <= 0.85.
    """
    r, z = stomatocyte_profile(reduced_volume, neck, lip)
    return surface_of_revolution(r, z, edge)


def budded_pear_profile(reduced_volume: float = 0.75, neck: float = 0.2, lip: float = 0.1):
    """The profile (r, z) of :func:`budded_pear`, from the big sphere's bottom pole (r = 0,
    z = -1) to the small sphere's top pole, sampled densely (4498 points); see :func:`budded_pear`."""
    v = float(reduced_volume)
    if not 0.71 <= v <= 0.99:
        raise ValueError(f"a budded-pear start needs 0.71 <= reduced_volume <= 0.99 (two equal spheres have "
                         f"v = 0.707), got {reduced_volume}")
    r2 = _solve_monotone(lambda x: v - (1 + x**3) / (1 + x**2) ** 1.5, 0.0, 1.0)
    rho, x = lip, neck + lip
    cz = math.sqrt((1 + rho) ** 2 - x**2)  # lip centre: outside the big sphere, tangent to it
    z2 = cz + math.sqrt((r2 + rho) ** 2 - x**2)  # small sphere's centre above the lip
    a1 = math.atan2(cz, x)
    a2 = math.atan2(cz - z2, x)
    n = 1500
    big = _arc((0.0, 0.0), 1.0, -0.5 * np.pi, a1, n)
    lip_arc = _arc((x, cz), rho, a1 + np.pi, a2 + np.pi, n)  # the concave side: facing the axis
    small = _arc((0.0, z2), r2, a2, 0.5 * np.pi, n)
    return _profile([big, lip_arc, small])


def budded_pear(reduced_volume: float = 0.75, edge: float = 0.08, neck: float = 0.2, lip: float = 0.1) -> Mesh:
    """Two spheres, radius 1 and r_2 <= 1, joined by a neck of radius ``neck`` (a concave lip of
    radius ``lip`` tangent to both): a pear or budded start, meshed by
    :func:`surface_of_revolution`. r_2 is chosen so that the two spheres alone have the
    requested reduced volume, (1 + r_2^3) / (1 + r_2^2)^(3/2) = v; needs 0.71 <= v <= 0.99."""
    r, z = budded_pear_profile(reduced_volume, neck, lip)
    return surface_of_revolution(r, z, edge)


def _solve_monotone(f, lo, hi, iterations: int = 80) -> float:
    """Root of a function of one variable that changes sign on [lo, hi], by bisection."""
    flo = f(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if (f(mid) > 0) == (flo > 0):
            lo, flo = mid, f(mid)
        else:
            hi = mid
    return 0.5 * (lo + hi)


PEAR_STRETCH = 1.4
"""The pear start's upper half is its prolate start stretched this much along the axis."""


def start_aspect(family: str, reduced_volume: float) -> float:
    """Polar over equatorial semi-axis of the spheroid that starts the "prolate" or "oblate"
    branch at ``reduced_volume`` (:func:`branch_start`; also the starts of
    :func:`helfrich.axisymmetric.axisymmetric_shape`)."""
    if family == "prolate":
        return 1.0 + 1.3 * max(1 - reduced_volume, 0.05) / 0.2
    return max(0.3, reduced_volume - 0.35)


def branch_start(family: str, reduced_volume: float, resolution: int = 3) -> Mesh:
    """A starting shape for relaxing to ``reduced_volume`` on a given branch.

    ``"sphere"``: icosphere. ``"prolate"``: spheroid (1, 1, c) a little rounder than the target,
    so the volume homotopy is short. ``"oblate"``: a flat spheroid (1, 1, max(0.3, v - 0.35)). Measured
    at v = 0.8: a (1, 1, 0.55) start slid onto the lower prolate branch at 162 vertices, and a
    (1, 1, 0.35) start at 642 vertices; this one stays oblate there. ``"pear"``: the prolate start
    with its upper half stretched 1.4-fold along z, up-down asymmetric (a symmetric start cannot
    break its symmetry by descent, so pear-shaped equilibria of the bilayer-coupling model need one).
    ``"stomatocyte"``: :func:`stomatocyte` at the target (clipped to [0.2, 0.85]).
    """
    if family == "sphere":
        return icosphere(resolution)
    if family in ("prolate", "oblate"):
        return ellipsoid(1, 1, start_aspect(family, reduced_volume), resolution=resolution)
    if family == "stomatocyte":  # a cup at the target volume; edges 0.16 at resolution 3 (~650 vertices)
        return stomatocyte(min(max(reduced_volume, 0.2), 0.85), edge=0.08 * 2.0 ** (4 - resolution))
    if family == "pear":
        m = branch_start("prolate", reduced_volume, resolution)
        V = m.vertices.copy()
        V[:, 2] *= np.where(V[:, 2] > 0, PEAR_STRETCH, 1.0)
        return m.with_vertices(V)
    raise ValueError(f"unknown shape family {family!r}; use sphere, prolate, oblate, stomatocyte or pear")


def reference_surface(family: str, n_vertices: int, irregular: bool = False, seed: int = 0) -> Mesh:
    """The surfaces with exact energies in :mod:`helfrich.reference_data`, with at least about
    ``n_vertices`` vertices: ``"sphere"`` (unit icosphere), ``"ellipsoid"`` (1, 1.5, 0.8, mapped
    icosphere) and ``"torus"`` (R = 3, r = 1, ring/tube segments 3:1), structured or with the
    seeded tangential jitter of the ``irregular_*`` generators."""
    s = icosphere_subdivisions_for(n_vertices)
    nt = int(math.ceil(math.sqrt(n_vertices / 3)))
    makers = {
        ("sphere", False): lambda: icosphere(s), ("sphere", True): lambda: irregular_icosphere(s, seed=seed),
        ("ellipsoid", False): lambda: ellipsoid(1, 1.5, 0.8, s),
        ("ellipsoid", True): lambda: irregular_ellipsoid(1, 1.5, 0.8, s, seed=seed),
        ("torus", False): lambda: torus(3, 1, nt), ("torus", True): lambda: irregular_torus(3, 1, nt, seed=seed),
    }
    if (family, bool(irregular)) not in makers:
        raise ValueError(f"family must be one of sphere, ellipsoid, torus, got {family!r}")
    return makers[(family, bool(irregular))]()
