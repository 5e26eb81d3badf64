"""Adapters to peer libraries' mean curvature, converted to our convention at this boundary:
H = (k1 + k2)/2 > 0 on an outward sphere. Used by the benchmarks and ``helfrich-chart --peers``;
they need the ``bench`` extra (``pip install 'helfrich[bench]'``: libigl, rtree).
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from .geometry import vertex_areas, vertex_normals

__all__ = ["PEERS", "peer_mean_curvature", "peer_bending_energy", "trimesh_ball_radius"]


def trimesh_ball_radius(mesh) -> float:
    """Ball radius of the ``"trimesh_ball"`` peer: r = max(2h, sqrt(h R0) / 2), h the mean edge
    scale ``sqrt(|S| / m)``, ``R0 = sqrt(|S| / 4 pi)``. The ball average is biased by O(r^2) and noisy
    like h / r; a radius proportional to h keeps the noise fixed (measured on the irregular
    (1, 1.5, 0.8) ellipsoid with r = 2h: L2 error of H 5.8 % at 2.5k, 10k and 41k vertices), while
    r ~ sqrt(h) sends both to zero (4.7 %, 2.8 %, 1.7 %) at a cost that grows like n^1.5."""
    h = math.sqrt(mesh.area / mesh.n_faces)
    return max(2.0 * h, 0.5 * math.sqrt(h * math.sqrt(mesh.area / (4 * math.pi))))


def _igl():
    try:
        import igl  # optional: the bench extra
    except ImportError:
        raise ImportError("the libigl peers need libigl: pip install 'helfrich[bench]'") from None
    return igl


PEERS = ("libigl_quadric", "trimesh_ball")
"""Peers drawn by ``helfrich-chart --peers``; :func:`peer_mean_curvature` also knows ``"libigl_cotan"``."""


def peer_mean_curvature(mesh, method: str) -> np.ndarray:
    """Nodal H (n,) from a peer library, converted to our convention H = (k1 + k2)/2 > 0 on an
    outward sphere at this boundary. ``"libigl_cotan"``: cotmatrix + Voronoi massmatrix,
    H = -(M^-1 L X) . n / 2 with area-weighted vertex normals (the discrete Laplace-Beltrami of
    the position is -2 H n); ``"libigl_quadric"``: quadric fitting (``principal_curvature`` over
    2 rings, its smallest and least biased fit; its default 5-ring fit is 5-20 % biased below
    10^4 faces), H = (k1 + k2)/2; ``"trimesh_ball"``: trimesh's
    ``discrete_mean_curvature_measure`` over a ball of radius r, an integral, divided by
    pi r^2, with r = :func:`trimesh_ball_radius`. Needs ``pip install libigl`` / ``rtree``."""
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    if method == "libigl_cotan":
        igl = _igl()
        L = igl.cotmatrix(V, F)
        Mv = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
        return -0.5 * np.einsum("ij,ij->i", (L @ V) / Mv[:, None], vertex_normals(V, F))
    if method == "libigl_quadric":
        igl = _igl()
        _, _, k1, k2, *_ = igl.principal_curvature(V, F, radius=2)
        return 0.5 * (k1 + k2)
    if method == "trimesh_ball":
        r = trimesh_ball_radius(mesh)
        return trimesh.curvature.discrete_mean_curvature_measure(trimesh.Trimesh(V, F, process=False), V, r) / (math.pi * r * r)
    raise ValueError(f"unknown peer {method!r}; choose one of {', '.join(PEERS + ('libigl_cotan',))}")


def peer_bending_energy(mesh, method: str) -> float:
    """W = 2 sum_i A_i H_i^2 (barycentric A_i) with a peer's pointwise H
    (:func:`peer_mean_curvature`)."""
    H = peer_mean_curvature(mesh, method)
    return float(2.0 * np.sum(vertex_areas(mesh.vertices, mesh.faces) * H * H))
