"""Deliberately hard meshes and starts: badly meshed spheres with an exact energy, and
far-from-equilibrium relaxation starts (creased boxes, invaginated spheres). The stability
tests and benchmarks use them; users can check their own pipelines on them.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from .generators import icosphere, irregular_icosphere
from .mesh import Mesh

__all__ = ["stress_spheres", "box_start", "invaginated_start"]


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
    tm = trimesh.creation.box(extents=extents)
    for _ in range(subdivisions):
        tm = trimesh.Trimesh(tm.vertices, tm.faces, process=False).subdivide()
    return Mesh(tm.vertices, tm.faces)


def invaginated_start(subdivisions: int = 3):
    """An icosphere whose cap above z = 0.2 is mirrored inwards (and narrowed by 15 %): a
    stomatocyte start, not star-shaped from its centroid, with a sharp rim."""
    m = icosphere(subdivisions)
    X = m.vertices.copy()
    top = X[:, 2] > 0.2
    X[top, 2] = 0.4 - X[top, 2]
    X[top, :2] *= 0.85
    return Mesh(X, m.faces)
