"""Adaptive remeshing: a size field that follows the curvature, edge splits and edge collapses.

A neck or a bud is a small region of high curvature on a gentle surface. A uniform mesh either
under-resolves it or spends most of its vertices where nothing happens. :func:`adapt` gives
every region the edge length its curvature asks for:

1. :func:`target_edge_lengths`: h = ``edge_angle`` / ``|kappa_max|`` at each vertex (every edge
   turns the normal by about ``edge_angle`` radians), clipped to [h_min, h_max], graded so that
   neighbouring vertices' sizes differ by at most a factor ``grading``, and scaled up uniformly
   when the estimated vertex count exceeds ``max_vertices``;
2. :func:`split_long_edges`: edges longer than 4/3 of their target are split at a point on the
   smooth surface through their end points (not the chord's midpoint, which would lose volume);
3. :func:`collapse_short_edges`: edges shorter than 4/5 of their target are collapsed, where
   the link condition holds and no face folds or grows an edge past the split threshold;
4. Delaunay flips and a tangential redistribution weighted by the size field
   (:func:`helfrich.remesh.redistribute_tangentially` with ``size``).

The 4/3 and 4/5 thresholds leave a band in which nothing changes, so that splits and collapses
do not undo each other (the usual choice of isotropic remeshers, e.g. Botsch and Kobbelt 2004).
Vertices are renumbered; :class:`AdaptReport` says what changed.

Examples
--------
>>> import helfrich
>>> from helfrich.adapt import SizeField, adapt
>>> m = helfrich.icosphere(2)                      # 162 vertices, edges ~0.25
>>> fine, report = adapt(m, SizeField(edge_angle=0.1, h_min=0.01, h_max=0.12))
>>> fine.n_vertices > 4 * m.n_vertices, abs(fine.area / (4 * 3.14159265) - 1) < 0.01
(True, True)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import MeshError
from .geometry import corner_cotangents, dihedral_angles, edge_lengths, face_normals_and_areas, vertex_normals
from .mesh import Mesh
from .remesh import delaunay_flips, redistribute_tangentially

__all__ = ["SizeField", "AdaptReport", "edge_curvature", "vertex_curvature", "target_edge_lengths",
           "estimated_vertices", "split_long_edges", "collapse_short_edges", "out_of_band", "adapt", "SPLIT_RATIO",
           "COLLAPSE_RATIO"]

SPLIT_RATIO = 4.0 / 3.0
COLLAPSE_RATIO = 4.0 / 5.0
_EQUILATERAL = math.sqrt(3.0) / 4.0  # area of an equilateral triangle of unit side
_MADE_PER_ESTIMATED = 1.5
ROUNDS = 6  # of split, collapse and flip in one adapt() call
FIT_FRACTION = 0.02  # ... until at most this fraction of edges is outside the band


@dataclass(frozen=True)
class SizeField:
    """Parameters of the target edge length (lengths in the mesh's units).

    ``edge_angle``: radians the normal turns along one edge (0.1: about 63 edges around a
    circle of curvature kappa); ``h_min``, ``h_max``: bounds on the target; ``grading``: largest
    ratio of neighbouring targets (> 1); ``max_vertices``: budget (None: unbounded).
    """

    edge_angle: float = 0.1
    h_min: float = 0.005
    h_max: float = 0.15
    grading: float = 1.5
    max_vertices: int | None = None

    def __post_init__(self):
        if not (self.edge_angle > 0 and 0 < self.h_min <= self.h_max and self.grading > 1):
            raise ValueError(f"size field needs edge_angle > 0, 0 < h_min <= h_max and grading > 1; got {self}")
        if self.max_vertices is not None and self.max_vertices < 12:
            raise ValueError(f"max_vertices must be at least 12 (an icosahedron), got {self.max_vertices}")


@dataclass
class AdaptReport:
    """What one :func:`adapt` call did, and whether the budget limited the resolution.

    ``needed_vertices`` is the estimated count the size field asked for before the budget;
    ``resolution_angle`` the largest dihedral angle of the result (radians): the normal's
    largest turn across one edge, below ``edge_angle`` unless the budget or h_min bind.
    """

    splits: int = 0
    collapses: int = 0
    flips: int = 0
    n_vertices_before: int = 0
    n_vertices: int = 0
    needed_vertices: int = 0
    budget_limited: bool = False
    resolution_angle: float = 0.0

    @property
    def changed(self) -> bool:
        return bool(self.splits or self.collapses or self.flips)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def edge_curvature(mesh) -> np.ndarray:
    """(n_edges,) normal curvature across each edge, ``|theta|`` / d: the dihedral angle over the
    distance between the two faces' circumcentres, d = L (cot alpha + cot beta) / 2 with alpha,
    beta the angles opposite the edge. On a sphere of radius R a flat face's normal points at its
    circumcentre, so this is 1/R up to O(h^2) on any mesh (the centroids' distance is not: 10 to
    15 % off on an icosphere). Where the dual length is small or negative (non-Delaunay pairs),
    0.8 of the centroids' distance is the floor (they are equal on equilateral pairs). Units 1/length."""
    t = mesh.topology
    V, F = mesh.vertices, mesh.faces
    fl, fr = t.edge_faces[:, 0], t.edge_faces[:, 1]
    cot = corner_cotangents(V, F)
    cot_l = cot[fl, np.argmax(F[fl] == t.edge_opposite[:, 0][:, None], axis=1)]
    cot_r = cot[fr, np.argmax(F[fr] == t.edge_opposite[:, 1][:, None], axis=1)]
    dual = 0.5 * edge_lengths(V, t.edges) * (cot_l + cot_r)
    c = V[F].mean(axis=1)
    d = np.maximum(dual, 0.8 * np.linalg.norm(c[fl] - c[fr], axis=1))
    return np.abs(dihedral_angles(V, t)) / np.maximum(d, 1e-300)


def vertex_curvature(mesh) -> np.ndarray:
    """(n,) estimate of ``|kappa_max|`` at each vertex: the largest :func:`edge_curvature` of its edges."""
    t = mesh.topology
    k = edge_curvature(mesh)
    out = np.zeros(t.n_vertices)
    np.maximum.at(out, t.edges[:, 0], k)
    np.maximum.at(out, t.edges[:, 1], k)
    return out


def _ring_mean(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of x over each vertex and its neighbours: the per-edge curvature estimate is noisy
    on irregular meshes, and a noisy target moves edges in and out of the band at every call."""
    i, j = edges[:, 0], edges[:, 1]
    n = x.size
    total = x + np.bincount(i, x[j], n) + np.bincount(j, x[i], n)
    return total / (1.0 + np.bincount(edges.ravel(), minlength=n))


def _grade(h: np.ndarray, edges: np.ndarray, factor: float) -> np.ndarray:
    """Lower h until h_i <= factor * h_j across every edge (a few vectorized passes: the
    correction travels log(h_max/h_min)/log(factor) edges at most)."""
    i, j = edges[:, 0], edges[:, 1]
    for _ in range(200):
        lim = h.copy()
        np.minimum.at(lim, i, factor * h[j])
        np.minimum.at(lim, j, factor * h[i])
        if np.array_equal(lim, h):
            break
        h = lim
    return h


def estimated_vertices(mesh, h: np.ndarray) -> int:
    """Vertices :func:`adapt` makes for per-vertex target lengths ``h``: sum over faces of
    area / (sqrt(3)/4 h_f^2), halved (a closed mesh has two faces per vertex), times 1.5
    because the edges it leaves lie between 4/5 and 4/3 of h and are shorter than h on average
    (measured ratio of made to equilateral-estimated count: 1.53 on a sphere, 1.49 on a
    flat ellipsoid)."""
    _, areas = face_normals_and_areas(mesh.vertices, mesh.faces)
    hf = h[mesh.faces].mean(axis=1)
    return int(math.ceil(_MADE_PER_ESTIMATED * 0.5 * np.sum(areas / (_EQUILATERAL * hf**2)))) + 2


def target_edge_lengths(mesh, size: SizeField) -> tuple[np.ndarray, int, bool]:
    """(h (n,), vertices the field asks for, whether the budget scaled it up).

    h = edge_angle / kappa_max clipped to [h_min, h_max] and graded; over budget, h and its
    bounds are scaled by sqrt(needed / max_vertices), which keeps the grading.
    """
    kappa = _ring_mean(vertex_curvature(mesh), mesh.topology.edges)
    h = np.clip(size.edge_angle / np.maximum(kappa, 1e-300), size.h_min, size.h_max)
    h = _grade(h, mesh.topology.edges, size.grading)
    needed = estimated_vertices(mesh, h)
    limited = size.max_vertices is not None and needed > size.max_vertices
    if limited:
        # the estimate scales as 1/h^2; one more pass corrects for the clipping at h_max
        for _ in range(3):
            s = math.sqrt(estimated_vertices(mesh, h) / size.max_vertices)
            if s <= 1.0:
                break
            h = np.minimum(h * s, max(size.h_max, size.h_min * s))
    return h, needed, bool(limited)


def _curved_midpoints(V, N, i, j) -> tuple[np.ndarray, np.ndarray]:
    """Points on the circle arc through x_i, x_j that the vertex normals define: the chord's
    midpoint moved along the mean normal by the sagitta kappa_n L^2 / 8, with the normal
    curvature kappa_n = (n_i - n_j).(x_i - x_j) / L^2 (1/R on a sphere of radius R).
    Returns (points, their normals: the normalised mean normal)."""
    d = V[i] - V[j]
    L2 = np.einsum("ij,ij->i", d, d)
    kn = np.einsum("ij,ij->i", N[i] - N[j], d) / np.maximum(L2, 1e-300)
    nm = N[i] + N[j]
    nm /= np.maximum(np.linalg.norm(nm, axis=1), 1e-300)[:, None]
    return 0.5 * (V[i] + V[j]) + (kn * L2 / 8.0)[:, None] * nm, nm


def _independent_edges(cand, priority, edge_faces, n_faces) -> np.ndarray:
    """Candidate edges that rank first (highest priority) among the candidates of both their
    faces: no two of them share a face."""
    order = cand[np.argsort(-priority[cand], kind="stable")]
    rank = np.arange(order.size, dtype=np.int64)
    best = np.full(n_faces, np.iinfo(np.int64).max)
    fl, fr = edge_faces[order, 0], edge_faces[order, 1]
    np.minimum.at(best, fl, rank)
    np.minimum.at(best, fr, rank)
    return order[(best[fl] == rank) & (best[fr] == rank)]


def split_long_edges(mesh, h: np.ndarray, ratio: float = SPLIT_RATIO, max_passes: int = 8):
    """Split every edge longer than ``ratio`` x its target (the mean of its end points' h) at a
    point on the smooth surface, in passes of splits that share no face.

    Edge (i, j) with faces (i, j, k) and (j, i, l) becomes vertex m and faces (i, m, k),
    (m, j, k), (j, m, l), (m, i, l): orientation kept. New vertices are numbered after the old
    ones and get h_m = (h_i + h_j) / 2. Returns (mesh, h, number of splits).
    """
    total = 0
    # normals of the input's vertices, interpolated to new ones: normals recomputed from the
    # split faces would inherit their flatness, and the next pass's points would sink
    N = vertex_normals(mesh.vertices, mesh.faces)
    for _ in range(max_passes):
        t = mesh.topology
        i, j = t.edges[:, 0], t.edges[:, 1]
        L = edge_lengths(mesh.vertices, t.edges)
        excess = L / (0.5 * (h[i] + h[j]))
        cand = np.flatnonzero(excess > ratio)
        if cand.size == 0:
            break
        e = _independent_edges(cand, excess, t.edge_faces, t.n_faces)
        mesh, h, N = _apply_splits(mesh, h, N, e)
        total += e.size
    return mesh, h, total


def _apply_splits(mesh, h, N, e):
    t = mesh.topology
    V, F = mesh.vertices, mesh.faces
    i, j = t.edges[e, 0], t.edges[e, 1]
    k, l = t.edge_opposite[e, 0], t.edge_opposite[e, 1]
    fl, fr = t.edge_faces[e, 0], t.edge_faces[e, 1]
    m = V.shape[0] + np.arange(e.size)
    P, Nm = _curved_midpoints(V, N, i, j)
    F2 = F.copy()
    F2[fl] = np.stack([i, m, k], axis=1)
    F2[fr] = np.stack([j, m, l], axis=1)
    F2 = np.concatenate([F2, np.stack([m, j, k], axis=1), np.stack([m, i, l], axis=1)])
    return (Mesh(np.concatenate([V, P]), F2, fix_orientation=False), np.concatenate([h, 0.5 * (h[i] + h[j])]),
            np.concatenate([N, Nm]))


def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    ones = np.ones(edges.shape[0], dtype=np.int8)
    A = sp.coo_matrix((ones, (edges[:, 0], edges[:, 1])), shape=(n, n))
    return (A + A.T).tocsr()


def _two_ring_independent(cand, priority, edges, A) -> np.ndarray:
    """Candidates that rank first within the closed neighbourhoods of both end points' rings:
    no end point of one chosen edge is an end point or a neighbour of another's, so the faces
    each collapse rewrites are disjoint."""
    n = A.shape[0]
    order = cand[np.argsort(-priority[cand], kind="stable")]
    rank = np.arange(order.size, dtype=np.int64)
    big = np.iinfo(np.int64).max
    best = np.full(n, big)
    np.minimum.at(best, edges[order, 0], rank)
    np.minimum.at(best, edges[order, 1], rank)
    Ac = A.tocoo()
    ring = best.copy()
    np.minimum.at(ring, Ac.row, best[Ac.col])
    return order[(ring[edges[order, 0]] == rank) & (ring[edges[order, 1]] == rank)]


def collapse_short_edges(mesh, h: np.ndarray, ratio: float = COLLAPSE_RATIO, max_passes: int = 20,
                         min_cos: float = 0.5):
    """Collapse every edge shorter than ``ratio`` x its target to a point on the smooth surface,
    in passes of independent collapses, where it is safe:

    - the link condition: the end points share exactly the two opposite vertices (else the
      collapse pinches the surface);
    - the opposite vertices keep at least three edges, the merged vertex at least three;
    - no rewritten face turns its normal by more than acos(``min_cos``) or gets an edge longer
      than the split threshold (else the next split would undo it).

    The merged vertex keeps min(h_i, h_j). Vertices are renumbered. Returns (mesh, h, number
    of collapses).
    """
    total = 0
    for _ in range(max_passes):
        if mesh.n_vertices <= 12:
            break
        t = mesh.topology
        i, j = t.edges[:, 0], t.edges[:, 1]
        L = edge_lengths(mesh.vertices, t.edges)
        short = ratio * np.minimum(h[i], h[j]) / np.maximum(L, 1e-300)
        cand = np.flatnonzero(short > 1.0)
        if cand.size == 0:
            break
        A = _adjacency(t.edges, t.n_vertices)
        cand = cand[_collapsible(t, A, cand)]
        e = _two_ring_independent(cand, short, t.edges, A)
        e, P = _safe_collapses(mesh, h, e)
        if e.size == 0:
            break
        mesh, h = _apply_collapses(mesh, h, e, P)
        total += e.size
    return mesh, h, total


def _collapsible(t, A, cand) -> np.ndarray:
    """Mask of candidates that pass the link condition and keep every valence >= 3."""
    i, j = t.edges[cand, 0], t.edges[cand, 1]
    k, l = t.edge_opposite[cand, 0], t.edge_opposite[cand, 1]
    common = np.asarray(A[i].multiply(A[j]).sum(axis=1)).ravel()
    valence = np.asarray(A.sum(axis=1)).ravel()
    return (common == 2) & (valence[k] > 3) & (valence[l] > 3) & (valence[i] + valence[j] - 4 >= 3)


def _collapse_map(n, i, j, P, V):
    """Vertex map (j -> i) and new positions (x_i = P) for the collapses i <- j."""
    r = np.arange(n)
    r[j] = i
    X = V.copy()
    X[i] = P
    return r, X


def _proper(F: np.ndarray) -> np.ndarray:
    """Mask of the faces whose three corners are distinct (a collapse removes the others)."""
    return (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])


def _safe_collapses(mesh, h, e):
    """(the collapses of ``e`` (independent) that fold no face and make no edge too long, their
    merged positions)."""
    t = mesh.topology
    V, F = mesh.vertices, mesh.faces
    if e.size == 0:
        return e, np.zeros((0, 3))
    i, j = t.edges[e, 0], t.edges[e, 1]
    P, _ = _curved_midpoints(V, vertex_normals(V, F), i, j)
    r, X = _collapse_map(V.shape[0], i, j, P, V)
    owner = np.full(V.shape[0], -1)
    owner[i], owner[j] = np.arange(e.size), np.arange(e.size)
    touched = owner[F].max(axis=1)  # independent collapses: at most one owner per face
    f = np.flatnonzero(touched >= 0)
    Fn = r[F[f]]
    keep = _proper(Fn)
    f, Fn = f[keep], Fn[keep]
    n_old, _ = face_normals_and_areas(V, F[f])
    n_new, a_new = face_normals_and_areas(X, Fn)
    bad = (np.einsum("ij,ij->i", n_old, n_new) < 0.5) | (a_new <= 0)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        L = np.linalg.norm(X[Fn[:, a]] - X[Fn[:, b]], axis=1)
        bad |= L > SPLIT_RATIO * 0.5 * (h[Fn[:, a]] + h[Fn[:, b]])
    rejected = np.zeros(e.size, dtype=bool)
    rejected[touched[f][bad]] = True
    return e[~rejected], P[~rejected]


def _apply_collapses(mesh, h, e, P):
    """Collapse the independent edges ``e`` (j onto i) to the positions ``P``; renumber."""
    t = mesh.topology
    V, F = mesh.vertices, mesh.faces
    i, j = t.edges[e, 0], t.edges[e, 1]
    r, X = _collapse_map(V.shape[0], i, j, P, V)
    hn = h.copy()
    hn[i] = np.minimum(h[i], h[j])
    Fn = r[F]
    Fn = Fn[_proper(Fn)]
    alive = np.ones(V.shape[0], dtype=bool)
    alive[j] = False
    new_index = np.cumsum(alive) - 1
    return Mesh(X[alive], new_index[Fn], fix_orientation=False), hn[alive]


def out_of_band(mesh, h: np.ndarray) -> float:
    """Fraction of edges longer than SPLIT_RATIO or shorter than COLLAPSE_RATIO times their
    target: what :func:`adapt` would act on (0 on a mesh that fits its size field)."""
    t = mesh.topology
    i, j = t.edges[:, 0], t.edges[:, 1]
    L = edge_lengths(mesh.vertices, t.edges)
    return float(np.mean((L > SPLIT_RATIO * 0.5 * (h[i] + h[j])) | (L < COLLAPSE_RATIO * np.minimum(h[i], h[j]))))


def adapt(mesh, size: SizeField, *, redistribute: int = 3, targets=None):
    """Remesh ``mesh`` to the size field: split, collapse, flip, redistribute (see the module).

    Parameters
    ----------
    mesh : Mesh
        Closed, oriented; renumbered in the result.
    size : SizeField
        Target edge lengths, in the mesh's length units.
    redistribute : int
        Sweeps of size-weighted tangential redistribution after each round (0: none).
    targets : (h, needed, limited), optional
        What :func:`target_edge_lengths` returned for ``mesh``, if already computed.

    Returns
    -------
    (Mesh, AdaptReport)
        The input mesh itself (unchanged) when a step would give an invalid mesh.
    """
    rep = AdaptReport(n_vertices_before=mesh.n_vertices)
    h, rep.needed_vertices, rep.budget_limited = targets if targets is not None else target_edge_lengths(mesh, size)
    m = mesh
    try:
        # splitting a long edge leaves halves below the collapse threshold, which the next
        # collapses (in independent sets, a fraction per pass) merge again: rounds until the
        # mesh fits the band; the redistribution between rounds evens out the caps (one short
        # edge between two long ones) whose collapse would make an edge too long
        for k in range(ROUNDS):
            if k:  # the refined mesh estimates its curvature better than the coarse one did
                h, _, _ = target_edge_lengths(m, size)
            m, h, n_split = split_long_edges(m, h)
            m, h, n_collapsed = collapse_short_edges(m, h)
            m, n_flips = delaunay_flips(m, max_passes=5)
            rep.splits, rep.collapses, rep.flips = rep.splits + n_split, rep.collapses + n_collapsed, rep.flips + n_flips
            if redistribute:
                m = redistribute_tangentially(m, sweeps=redistribute, size=h)
            if out_of_band(m, h) <= FIT_FRACTION or not (n_split or n_collapsed or n_flips):
                break
    except MeshError:  # a step that would break the manifold: keep the input
        return mesh, AdaptReport(n_vertices_before=mesh.n_vertices, n_vertices=mesh.n_vertices)
    rep.n_vertices = m.n_vertices
    rep.resolution_angle = float(np.abs(dihedral_angles(m.vertices, m.topology)).max())
    return m, rep
