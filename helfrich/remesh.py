"""Mesh quality figures and tangential redistribution (shape-preserving at first order)."""

from __future__ import annotations

import numpy as np

from .geometry import corner_angles, edge_lengths, face_normals_and_areas, vertex_normals

__all__ = ["quality", "redistribute_tangentially"]


def quality(mesh) -> dict:
    """Minimum corner angle (degrees), maximum aspect ratio (longest edge over the height
    on it) and edge-length spread (max/min and coefficient of variation)."""
    V, F = mesh.vertices, mesh.faces
    ang = corner_angles(V, F)
    L = edge_lengths(V, mesh.topology.edges)
    _, areas = face_normals_and_areas(V, F)
    sides = np.stack([np.linalg.norm(V[F[:, (k + 1) % 3]] - V[F[:, (k + 2) % 3]], axis=1) for k in range(3)], 1)
    longest = sides.max(axis=1)
    aspect = longest**2 / (2.0 * areas)  # longest edge / height over it; sqrt(3)/2... = 1.15 when equilateral
    return {
        "min_angle_deg": float(np.degrees(ang.min())),
        "max_aspect_ratio": float(aspect.max()),
        "edge_length_ratio": float(L.max() / L.min()),
        "edge_length_cv": float(L.std() / L.mean()),
    }


def redistribute_tangentially(mesh, sweeps: int = 3, rate: float = 0.5):
    """Move every vertex towards the area-weighted centroid of its incident faces, within
    its tangent plane, ``sweeps`` times. Normal motion is removed, so the surface changes
    only at second order in the step while triangles become more regular."""
    V = mesh.vertices.copy()
    F = mesh.faces
    n = V.shape[0]
    for _ in range(sweeps):
        _, areas = face_normals_and_areas(V, F)
        c = V[F].mean(axis=1) * areas[:, None]
        w = np.bincount(F.ravel(), np.repeat(areas, 3), n)
        target = np.stack([np.bincount(F.ravel(), np.repeat(c[:, d], 3), n) for d in range(3)], axis=1) / w[:, None]
        u = target - V
        nv = vertex_normals(V, F)
        u -= np.einsum("ij,ij->i", u, nv)[:, None] * nv
        V += rate * u
    return mesh.with_vertices(V)
