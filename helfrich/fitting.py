"""Pointwise curvature by local polynomial fits: recovery for analysis, not for the energy.

At every vertex i the surface near i is written as a height function over its tangent
plane, ``z = f(x, y)``, in a frame whose z axis is the area-weighted outward vertex normal.
``f`` is the least-squares polynomial of total degree ``degree`` (2, 3 or 4) without a
constant term (the fit passes through the vertex) over the vertices within ``rings`` edge
rings. Curvatures follow from the first and second fundamental forms of the graph at the
origin, so a tilted frame normal costs nothing: the linear terms absorb it.

Why degree 4 by default. A quadric (degree 2, what libigl's ``principal_curvature`` fits)
cannot represent the cubic terms of a general surface; on an irregular patch they leak into
the fitted second derivatives and leave an O(h) error. Degree 3 removes it (O(h^2)), degree
4 leaves O(h^3) (O(h^4) where the odd terms vanish by symmetry, as on a sphere). Measured on
the irregular (1, 1.5, 0.8) ellipsoid at 328k faces, relative L2 error of H: degree 2
9.7e-4 (libigl's quadric fit: the same), degree 3 1.1e-4, degree 4 5.6e-7.

Sign convention: H = (k1 + k2)/2 > 0 on an outward sphere (H = 1/R), the convention of
:func:`helfrich.mean_curvature`; K = k1 k2.

The fits assume smooth data. Noise normal to the surface is amplified like sigma / h^2, the more
the higher the degree: measured on the irregular ellipsoid at 41k vertices with normal noise of
sigma = 0.001 h, L2 error of H 8.4e-2 (degree 4), 2.3e-2 (degree 2), 6.8e-3 (degree 2 over 4
rings), against 7.8e-3 for the regularized lifting of :func:`helfrich.mean_curvature`. On
noisy meshes (scans, segmentations) use ``degree=2`` with more rings, or the lifted H.
This estimator has no shape gradient; the energy and relaxation use the lifted curvature of
:mod:`helfrich.estimators`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from .errors import MeshError, UnresolvedPatchWarning
from .geometry import cross, vertex_normals

__all__ = ["FittedCurvature", "fit_curvature", "FIT_DEGREES"]

FIT_DEGREES = (2, 3, 4)
_BLOCK = 4096  # vertices per elimination block: fewer Python steps per vertex
_MOMENT_BLOCK = 512  # vertices per moment block: its monomial arrays stay in cache
_PIVOT_RTOL = 1e-10  # a Schur pivot this small against its diagonal means a rank-deficient patch


@dataclass(frozen=True)
class FittedCurvature:
    """Curvature of the local polynomial fits, one value per vertex.

    Attributes
    ----------
    mean : (n,) float64
        H = (k1 + k2)/2, positive on an outward sphere.
    gaussian : (n,) float64
        K = k1 k2.
    k1, k2 : (n,) float64
        Principal curvatures, k1 >= k2.
    normal : (n, 3) float64
        Unit outward normal of the fitted surface at the vertex.
    direction1, direction2 : (n, 3) float64
        Unit principal directions of k1 and k2, tangent to the fitted surface and orthogonal
        to each other (at umbilic points, where k1 = k2, any tangent pair).
    degree : (n,) int8
        Degree of the fit used at each vertex: the requested one, or lower where the patch
        has too few or too degenerate points for it.
    resolved : (n,) bool
        False where even the 1-ring is not a height function over the tangent plane (a
        neighbour lies more than 45 degrees off it): the mesh is too coarse there and the
        value is unreliable. :func:`fit_curvature` warns when any vertex is unresolved.
    rings : (n,) int8
        Patch size used at each vertex, in edge rings: the requested one, or 1 (with a quadric)
        where the requested patch is not a height function but the 1-ring is.
    """

    mean: np.ndarray
    gaussian: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    normal: np.ndarray
    direction1: np.ndarray
    direction2: np.ndarray
    degree: np.ndarray
    resolved: np.ndarray
    rings: np.ndarray


@lru_cache(maxsize=None)
def _layout(degree: int):
    """Monomials and where the normal equations find them.

    Unknowns are ordered highest degree first, so that after forward elimination the last five
    (a20, a11, a02, a10, a01: the ones curvature needs) are solved by a 5-row back substitution.
    Returns (steps, n_mono, G_index (p, p), r_index (p,)). ``steps`` builds every monomial
    x^i y^j of total degree 1..2 degree from an earlier one: (target, source, 0 for x / 1 for y);
    row n_mono + k holds z times unknown k's monomial.
    """
    terms = [(i, s - i) for s in range(degree, 2, -1) for i in range(s, -1, -1)]
    terms += [(2, 0), (1, 1), (0, 2), (1, 0), (0, 1)]
    monos = [(i, s - i) for s in range(1, 2 * degree + 1) for i in range(s, -1, -1)]
    where = {m: k for k, m in enumerate(monos)}
    steps = []
    for k, (i, j) in enumerate(monos[2:], start=2):
        steps.append((k, where[(i - 1, j)], 0) if i > 0 else (k, where[(i, j - 1)], 1))
    G_index = np.array([[where[(a[0] + b[0], a[1] + b[1])] for b in terms] for a in terms])
    r_index = np.array([where[t] for t in terms])
    return tuple(steps), len(monos), G_index, r_index


def _frames(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (n, 3) completing ``normal`` (n, 3) to a right-handed frame."""
    n = normal.shape[0]
    axis = np.zeros_like(normal)
    axis[np.arange(n), np.argmin(np.abs(normal), axis=1)] = 1.0  # the least aligned axis: never parallel
    t1 = cross(normal, axis)
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    return t1, cross(normal, t1)


def _ring_matrix(mesh, rings: int) -> sp.csr_matrix:
    """(n, n) CSR whose row i lists the vertices within ``rings`` edge rings of i, i included."""
    P = mesh.topology.pattern
    one = sp.csr_matrix((np.ones(P.indices.size, dtype=np.int8), P.indices, P.indptr), shape=(P.n, P.n))
    R = one
    for _ in range(rings - 1):
        R = R @ one
        R.data[:] = 1  # a pattern: keep the int8 counts from overflowing
    return R


def _moments(ids, R, Vc, frame, degree):
    """Normal-equation moments of the vertices ``ids`` (b,): (n_mono + p, b); the scale h (b,),
    neighbour count (b,) and height-function mask (b,) of their patches."""
    steps, n_mono, _, r_index = _layout(degree)
    p = r_index.size
    b = ids.size
    start = R.indptr[ids]
    count = R.indptr[ids + 1] - start
    width = int(count.max())
    # pad each patch with the vertex itself: a zero offset adds nothing to any moment. Layout
    # (width, b): the sums over a patch then run along contiguous rows (measured 1.8x faster)
    slot = np.arange(width)[:, None]
    cols = np.where(slot < count, R.indices[np.minimum(start + slot, R.indices.size - 1)], ids)
    d = [np.take(Vc[k], cols) - Vc[k][ids] for k in range(3)]
    h = np.sqrt((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sum(axis=0) / np.maximum(count - 1, 1))
    inv_h = 1.0 / h
    mono = np.empty((n_mono + p, width, b))
    z = np.empty((width, b))
    for k, axes in enumerate(frame):  # x, y, z in the frame, in units of h
        out = mono[k] if k < 2 else z
        e = axes[ids].T * inv_h
        np.multiply(d[0], e[0], out=out)
        out += d[1] * e[1]
        out += d[2] * e[2]
    # a patch is a height function only if every neighbour is within 45 degrees of the plane
    graph = ~np.any(z * z > mono[0] * mono[0] + mono[1] * mono[1], axis=0)
    for target, source, axis in steps:
        np.multiply(mono[source], mono[axis], out=mono[target])
    for k, m in enumerate(r_index):
        np.multiply(mono[m], z, out=mono[n_mono + k])
    return np.ones(width) @ mono, h, count - 1, graph


def _solve(S, degree):
    """Solve the b normal equations held in the moments S (n_mono + p, b) at once.

    Returns (a20, a11, a02, a10, a01) (5, b) and the rank-deficient mask (b,)."""
    _, n_mono, G_index, _ = _layout(degree)
    p = G_index.shape[0]
    G = S[G_index]  # (p, p, b), vertex last; only the upper triangle is kept up to date
    r = S[n_mono:]
    diag = G[np.arange(p), np.arange(p)]
    bad = ~(diag[p - 1] > 0)
    for k in range(p - 1):  # symmetric Gaussian elimination (SPD: no pivoting needed)
        bad |= ~(G[k, k] > _PIVOT_RTOL * diag[k])
        f = G[k, k + 1:] / np.where(bad, 1.0, G[k, k])
        for i in range(k + 1, p):
            G[i, i:] -= f[i - k - 1] * G[k, i:]
        r[k + 1:] -= f * r[k]
    bad |= ~(G[p - 1, p - 1] > _PIVOT_RTOL * diag[p - 1])
    c = np.empty((5, S.shape[1]))
    for q in range(4, -1, -1):  # back substitution, the last five unknowns only
        k = p - 5 + q
        acc = r[k] - np.einsum("jb,jb->b", G[k, k + 1:], c[q + 1:]) if q < 4 else r[k]
        c[q] = acc / np.where(bad, 1.0, G[k, k])
    return c, bad


def _fit_block(ids, R, Vc, frame, degree):
    """Fit the vertices ``ids`` (b,); returns (a20, a11, a02, fx, fy) (5, b) in the scaled frame,
    the scale h (b,), the mask (b,) of patches too small or degenerate for ``degree`` and the
    mask (b,) of patches that are height functions."""
    _, n_mono, G_index, _ = _layout(degree)
    p = G_index.shape[0]
    S = np.empty((n_mono + p, ids.size))
    h = np.empty(ids.size)
    neighbours = np.empty(ids.size, dtype=np.int64)
    graph = np.empty(ids.size, dtype=bool)
    for s in range(0, ids.size, _MOMENT_BLOCK):
        part = slice(s, s + _MOMENT_BLOCK)
        S[:, part], h[part], neighbours[part], graph[part] = _moments(ids[part], R, Vc, frame, degree)
    c, bad = _solve(S, degree)
    return c, h, bad | (neighbours < p), graph


def fit_curvature(mesh, degree: int = 4, rings: int = 2) -> FittedCurvature:
    """Pointwise mean, Gaussian and principal curvatures and directions by local polynomial fits.

    For analysis: the most accurate pointwise H on fine, smooth meshes, structured or not
    (measured relative L2 error of H on the irregular (1, 1.5, 0.8) ellipsoid at 328k faces:
    5.6e-7 with the defaults, 9.7e-4 for libigl's quadric fit). It is not the curvature of the
    energy: :func:`helfrich.bending_energy` and relaxation use the lifted curvature, which has
    an exact shape gradient. See :mod:`helfrich.fitting` for the method.

    Parameters
    ----------
    mesh : Mesh
        Closed, outward oriented. Normals and the sign of H follow the orientation.
    degree : {2, 3, 4}
        Total degree of the height-function polynomial. 2 is the classical quadric fit (first
        order on irregular meshes); 3 is second order; 4 is third order, the default. A vertex
        whose patch has too few points for the degree (fewer neighbours than unknowns: 5, 9
        or 14) or a rank-deficient one is fitted with the next lower degree, and
        ``result.degree`` says so.
    rings : int
        Patch size in edge rings, >= 1. Two rings hold about 18 vertices on a regular mesh,
        enough for every degree; more rings average noise at the price of resolution. Where
        the patch is not a height function (a neighbour more than 45 degrees off the tangent
        plane: the surface turns within the patch), the vertex is fitted by a quadric over
        its 1-ring, and ``result.rings`` says so.

    Returns
    -------
    FittedCurvature
        ``mean``, ``gaussian``, ``k1``, ``k2`` (n,); ``normal``, ``direction1``, ``direction2``
        (n, 3); ``degree``, ``resolved`` (n,).

    Warns
    -----
    UnresolvedPatchWarning
        Some patches are not height functions (see ``FittedCurvature.resolved``).

    Raises
    ------
    ValueError
        ``degree`` or ``rings`` out of range.
    MeshError
        A vertex has fewer than 5 neighbours within ``rings`` rings (too coarse for even a
        quadric), or its patch is degenerate at every degree.

    Examples
    --------
    >>> import helfrich
    >>> fit = helfrich.fit_curvature(helfrich.irregular_icosphere(4, radius=2.0))
    >>> bool(abs(fit.mean - 0.5).max() < 1e-4), bool(abs(fit.gaussian - 0.25).max() < 1e-4)
    (True, True)
    """
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree not in FIT_DEGREES:
        raise ValueError(f"degree must be one of {', '.join(map(str, FIT_DEGREES))}, got {degree!r}")
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 1:
        raise ValueError(f"rings must be an integer >= 1, got {rings!r}")
    V, F = mesh.vertices, mesh.faces
    n = V.shape[0]
    N = vertex_normals(V, F)
    frame = (*_frames(N), N)
    R = _ring_matrix(mesh, int(rings))
    Vc = [np.ascontiguousarray(V[:, k]) for k in range(3)]
    coef = np.empty((5, n))
    scale = np.empty(n)
    used = np.zeros(n, dtype=np.int8)
    resolved = np.ones(n, dtype=bool)
    todo = np.arange(n)
    for deg in range(int(degree), 1, -1):
        failed = []
        for s in range(0, todo.size, _BLOCK):
            ids = todo[s:s + _BLOCK]
            c, h, bad, graph = _fit_block(ids, R, Vc, frame, deg)
            ok = ~bad
            coef[:, ids[ok]], scale[ids[ok]], used[ids[ok]] = c[:, ok], h[ok], deg
            resolved[ids] = graph
            failed.append(ids[bad])
        todo = np.concatenate(failed)
        if todo.size == 0:
            break
    if todo.size:
        count = np.diff(R.indptr)[todo] - 1
        raise MeshError(
            f"{todo.size} vertex/vertices cannot be fitted even by a quadric: the first, {todo[0]}, has "
            f"{count[0]} neighbour(s) within {rings} ring(s), and a quadric needs 5 points in general "
            f"position. Use more rings (rings={rings + 1}), a finer mesh, or helfrich.mean_curvature.")
    rings_used = np.full(n, rings, dtype=np.int8)
    unresolved = np.flatnonzero(~resolved)
    if unresolved.size and rings > 1:
        # where the patch is not a height function, the 1-ring may still be: a quadric over it
        # is the best fit the mesh supports there (measured: a stomatocyte start's lip)
        c, h, bad, graph = _fit_block(unresolved, _ring_matrix(mesh, 1), Vc, frame, 2)
        ok = ~bad & graph
        ids = unresolved[ok]
        coef[:, ids], scale[ids], used[ids], rings_used[ids], resolved[ids] = c[:, ok], h[ok], 2, 1, True
    if not resolved.all():
        bad = np.flatnonzero(~resolved)
        warnings.warn(
            f"{bad.size} of {n} vertices (first: {bad[0]}) have a neighbour within 1 ring more than 45 "
            "degrees off their tangent plane: the mesh is too coarse there for a local fit, "
            "and their values are unreliable (FittedCurvature.resolved marks them). Refine the mesh there.",
            UnresolvedPatchWarning, stacklevel=2)
    return _curvatures(coef, scale, frame, used, resolved, rings_used)


def _curvatures(coef, h, frame, used, resolved, rings) -> FittedCurvature:
    """Curvatures of the graphs z = f(x, y) at the origin from their scaled coefficients."""
    a20, a11, a02, fx, fy = coef
    fxx, fxy, fyy = 2.0 * a20 / h, a11 / h, 2.0 * a02 / h
    w = 1.0 + fx * fx + fy * fy
    s = np.sqrt(w)
    # the frame's z is the outward normal, and an outward sphere bends away from it (fxx < 0):
    # H = -div(grad f / sqrt(w)) / 2 at the origin, so that H = 1/R > 0
    H = -((1.0 + fy * fy) * fxx - 2.0 * fx * fy * fxy + (1.0 + fx * fx) * fyy) / (2.0 * w * s)
    K = (fxx * fyy - fxy * fxy) / (w * w)
    root = np.sqrt(np.maximum(H * H - K, 0.0))
    k1, k2 = H + root, H - root
    t1, t2, N = frame
    normal = (N - fx[:, None] * t1 - fy[:, None] * t2) / s[:, None]
    # principal directions: eigenvectors of the shape operator -I^-1 II in the graph's (x, y)
    # parameters, mapped to space by the tangents X_x = t1 + fx N, X_y = t2 + fy N
    E, Fm, G = 1.0 + fx * fx, fx * fy, 1.0 + fy * fy
    L, M, Nn = -fxx / s, -fxy / s, -fyy / s
    det = E * G - Fm * Fm
    s11, s12 = (G * L - Fm * M) / det, (G * M - Fm * Nn) / det
    s21, s22 = (E * M - Fm * L) / det, (E * Nn - Fm * M) / det
    # (S - k1) v = 0: of the two forms of the null vector take the better conditioned one
    a = np.stack([s12, k1 - s11], axis=1)
    b = np.stack([k1 - s22, s21], axis=1)
    v = np.where((np.einsum("ij,ij->i", a, a) >= np.einsum("ij,ij->i", b, b))[:, None], a, b)
    Xx, Xy = t1 + fx[:, None] * N, t2 + fy[:, None] * N
    d1 = v[:, :1] * Xx + v[:, 1:] * Xy
    size = np.linalg.norm(d1, axis=1)
    umbilic = ~(size > 1e-12 * (1.0 + np.abs(k1)))
    d1[umbilic] = Xx[umbilic]  # any tangent direction will do
    d1 /= np.linalg.norm(d1, axis=1)[:, None]
    d2 = np.cross(normal, d1)
    return FittedCurvature(mean=H, gaussian=K, k1=k1, k2=k2, normal=normal, direction1=d1, direction2=d2,
                           degree=used, resolved=resolved, rings=rings)
