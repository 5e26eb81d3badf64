"""Global self-intersection check: pairs of non-adjacent faces that cross each other.

A relaxation moves vertices only locally, so its fold checks cannot see two distant parts
of the membrane passing through each other (a closing stomatocyte neck, the two sheets of a
discocyte at very low reduced volume). This module finds such face pairs: a uniform grid
proposes candidate pairs (cells of the median face size; much larger faces are compared by
boxes directly), bounding boxes filter them, and the interval test of Moller decides: two
triangles cross iff each straddles the other's plane and their intervals on the planes' common
line overlap.
"""

from __future__ import annotations

import numpy as np

__all__ = ["self_intersections", "intersects_itself"]


def _grid_pairs(lo: np.ndarray, hi: np.ndarray, cell: float) -> np.ndarray:
    """Face pairs (k, 2), i < j, whose bounding boxes overlap, each once; lo, hi (m, 3) boxes."""
    c0 = np.floor(lo / cell).astype(np.int64)
    c1 = np.floor(hi / cell).astype(np.int64)
    origin = c0.min(axis=0)
    c0, c1 = c0 - origin, c1 - origin
    span = np.max(c1, axis=0) + 2
    reach = int((c1 - c0).max())
    faces, keys = [], []
    for dx in range(reach + 1):
        for dy in range(reach + 1):
            for dz in range(reach + 1):
                c = c0 + np.array([dx, dy, dz])
                f = np.flatnonzero(np.all(c <= c1, axis=1))
                faces.append(f)
                keys.append((c[f, 0] * span[1] + c[f, 1]) * span[2] + c[f, 2])
    faces, keys = np.concatenate(faces), np.concatenate(keys)
    order = np.argsort(keys, kind="stable")
    faces, keys = faces[order], keys[order]
    # every entry pairs with the later entries of its cell
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    ends = np.r_[starts[1:], keys.size]
    run_end = np.repeat(ends, ends - starts)
    later = run_end - np.arange(keys.size) - 1
    if later.sum() == 0:
        return np.empty((0, 2), dtype=np.int64)
    first = np.repeat(np.arange(keys.size), later)
    offset = np.arange(first.size) - np.repeat(np.cumsum(later) - later, later)
    cell_of = keys[first]
    a, b = faces[first], faces[first + 1 + offset]
    # boxes that do not overlap cannot intersect; an overlapping pair shares every cell of the
    # overlap box, so keep it only in the cell holding the overlap's lower corner: each pair
    # is then reported once, with no sort-based deduplication
    keep = np.all((lo[a] <= hi[b]) & (lo[b] <= hi[a]), axis=1)
    a, b, cell_of = a[keep], b[keep], cell_of[keep]
    c = np.floor(np.maximum(lo[a], lo[b]) / cell).astype(np.int64) - origin
    home = (c[:, 0] * span[1] + c[:, 1]) * span[2] + c[:, 2]
    a, b = a[home == cell_of], b[home == cell_of]
    return np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)


def _plane_distances(T, S):
    """Signed distances (k, 3) of the corners of triangles S from the planes of triangles T,
    and T's unit normals (k, 3); T, S (k, 3, 3)."""
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    return np.einsum("kd,kjd->kj", n, S - T[:, None, 0, :]), n


def _interval_on_line(P, d, D):
    """Interval (lo, hi) (k,) where triangles P (k, 3, 3) meet the other triangle's plane,
    projected on the line direction D (k, 3); d (k, 3) the corners' signed distances (zeros
    exact). An edge whose ends are on opposite sides (or on the plane) contributes its crossing."""
    x = np.einsum("kjd,kd->kj", P, D)
    lo = np.full(P.shape[0], np.inf)
    hi = np.full(P.shape[0], -np.inf)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        di, dj = d[:, i], d[:, j]
        cross = (di * dj <= 0) & (di != dj)
        w = np.where(cross, di / np.where(cross, di - dj, 1.0), 0.0)
        t = x[:, i] + w * (x[:, j] - x[:, i])
        lo = np.where(cross, np.minimum(lo, t), lo)
        hi = np.where(cross, np.maximum(hi, t), hi)
        on = (di == 0) & (dj == 0)  # an edge lying in the plane: both ends belong to the interval
        lo = np.where(on, np.minimum(lo, np.minimum(x[:, i], x[:, j])), lo)
        hi = np.where(on, np.maximum(hi, np.maximum(x[:, i], x[:, j])), hi)
    return lo, hi


def _triangles_cross(A, B, eps):
    """Do triangles A and B (k, 3, 3) cross along a segment of positive length? The interval
    test of Moller (1997): each triangle must straddle the other's plane, and their intervals
    on the planes' common line must overlap by more than ``eps`` (relative to the edge scale).
    Unlike edge-through-triangle tests it sees crossings where edges meet edges, as in a
    mirror-symmetric pair. Coplanar pairs are left out (``False``)."""
    scale = np.maximum(np.abs(A - A[:, :1]).max(axis=(1, 2)), np.abs(B - B[:, :1]).max(axis=(1, 2)))
    dB, nA = _plane_distances(A, B)
    dA, nB = _plane_distances(B, A)
    tol = 1e-12 * scale[:, None]
    dB = np.where(np.abs(dB) <= tol, 0.0, dB)
    dA = np.where(np.abs(dA) <= tol, 0.0, dA)
    straddle = ~(np.all(dB > 0, axis=1) | np.all(dB < 0, axis=1) | np.all(dA > 0, axis=1) | np.all(dA < 0, axis=1))
    D = np.cross(nA, nB)
    coplanar = np.linalg.norm(D, axis=1) < 1e-12
    loA, hiA = _interval_on_line(A, dA, D)
    loB, hiB = _interval_on_line(B, dB, D)
    overlap = np.minimum(hiA, hiB) - np.maximum(loA, loB)
    return straddle & ~coplanar & (overlap > eps * scale)


def self_intersections(mesh, eps: float = 1e-9) -> np.ndarray:
    """Pairs of faces that intersect and share no vertex, shape (k, 2) int64 (face indices,
    first < second); empty for an embedded surface.

    Two faces intersect when they cross along a segment longer than ``eps`` times their edge
    scale: faces that merely touch at a point do not count, faces that cross where their edges
    meet do (mirror-symmetric crossings). Coplanar overlaps are not detected (a relaxation,
    whose faces keep their orientation, does not produce them).

    Examples
    --------
    >>> import helfrich
    >>> from helfrich.intersections import self_intersections
    >>> self_intersections(helfrich.torus(3, 1, 24)).shape
    (0, 2)
    """
    V, F = mesh.vertices, mesh.faces
    if F.shape[0] < 2:
        return np.empty((0, 2), dtype=np.int64)
    P = V[F]  # (m, 3, 3)
    lo, hi = P.min(axis=1), P.max(axis=1)
    pairs = _candidate_pairs(lo, hi)
    if pairs.size == 0:
        return pairs
    fa, fb = F[pairs[:, 0]], F[pairs[:, 1]]
    shares = (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
    pairs = pairs[~shares]
    if pairs.size == 0:
        return pairs
    return pairs[_triangles_cross(P[pairs[:, 0]], P[pairs[:, 1]], eps)]


LARGE_FACE_CELLS = 3  # faces whose box spans more grid cells than this are paired by boxes directly


def _candidate_pairs(lo, hi) -> np.ndarray:
    """Face pairs (k, 2), i < j, with overlapping boxes. Grid cells of the median face size hold
    the typical faces; the few much larger ones (whose many cells made the grid cost explode:
    4 s for one long face among 5k) are compared with every box directly, in chunks."""
    cell = float(np.median(np.max(hi - lo, axis=1)))
    cell = cell if cell > 0 else 1.0
    big = np.flatnonzero(np.max(np.floor(hi / cell) - np.floor(lo / cell), axis=1) > LARGE_FACE_CELLS)
    small = np.setdiff1d(np.arange(lo.shape[0]), big)
    pairs = [small[_grid_pairs(lo[small], hi[small], cell)]] if small.size > 1 else []
    chunk = max(1, 2_000_000 // lo.shape[0])
    for start in range(0, big.size, chunk):  # a loop over chunks of the rare large faces
        b = big[start:start + chunk]
        ov = np.all((lo[b][:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[b][:, None, :]), axis=2)
        i, j = np.nonzero(ov)
        i = b[i]
        keep = (i != j) & ~(np.isin(j, big) & (j < i))  # big-big pairs once
        pairs.append(np.stack([np.minimum(i[keep], j[keep]), np.maximum(i[keep], j[keep])], axis=1))
    if not pairs:
        return np.empty((0, 2), dtype=np.int64)
    out = np.concatenate(pairs)
    return out.reshape(-1, 2).astype(np.int64)


def intersects_itself(mesh) -> bool:
    """True when two non-adjacent faces of ``mesh`` cross (see :func:`self_intersections`)."""
    return bool(self_intersections(mesh).shape[0])
