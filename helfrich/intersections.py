"""Global self-intersection check: pairs of non-adjacent faces that cross each other.

A relaxation moves vertices only locally, so its fold checks cannot see two distant parts
of the membrane passing through each other (a closing stomatocyte neck, the two sheets of a
discocyte at very low reduced volume). This module finds such face pairs: a uniform grid
proposes candidate pairs (cells of the median face size), bounding boxes filter them, and exact
segment-triangle tests decide: two triangles in general position intersect iff an edge of
one crosses the other.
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


def _segment_hits_triangle(p, q, a, b, c, eps):
    """Does segment p->q cross triangle abc (all (k, 3)) in its interior? Moller-Trumbore with
    both the segment parameter and the barycentrics strictly inside by ``eps``."""
    d = q - p
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - a
    u = inv * np.einsum("ij,ij->i", s, h)
    qv = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", d, qv)
    t = inv * np.einsum("ij,ij->i", e2, qv)
    return ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)


def self_intersections(mesh, eps: float = 1e-9) -> np.ndarray:
    """Pairs of faces that intersect and share no vertex, shape (k, 2) int64 (face indices,
    first < second); empty for an embedded surface.

    Touching within ``eps`` (relative, in barycentric and segment parameters) does not count;
    coplanar overlaps are not detected (they do not arise from a relaxation).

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
    # cells of the typical face size: few faces per cell; the rare larger faces enter
    # every cell their box touches
    cell = float(np.median(np.max(hi - lo, axis=1)))
    pairs = _grid_pairs(lo, hi, cell if cell > 0 else 1.0)
    if pairs.size == 0:
        return pairs
    fa, fb = F[pairs[:, 0]], F[pairs[:, 1]]
    shares = (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
    pairs = pairs[~shares]
    if pairs.size == 0:
        return pairs
    A, B = P[pairs[:, 0]], P[pairs[:, 1]]
    hit = np.zeros(pairs.shape[0], dtype=bool)
    for S, T in ((A, B), (B, A)):
        for k in range(3):  # the three edges of S against triangle T
            hit |= _segment_hits_triangle(S[:, k], S[:, (k + 1) % 3], T[:, 0], T[:, 1], T[:, 2], eps)
    return pairs[hit]


def intersects_itself(mesh) -> bool:
    """True when two non-adjacent faces of ``mesh`` cross (see :func:`self_intersections`)."""
    return bool(self_intersections(mesh).shape[0])
