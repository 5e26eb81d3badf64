"""Remeshing operations keep a valid closed 2-manifold."""

import numpy as np

import helfrich
from helfrich.remesh import delaunay_flips


def jittered_sphere(seed, scale=0.12):
    m = helfrich.icosphere(2)
    rng = np.random.default_rng(seed)
    V = m.vertices + rng.normal(scale=scale, size=m.vertices.shape)
    return helfrich.Mesh(V / np.linalg.norm(V, axis=1)[:, None], m.faces)


def test_one_pass_of_flips_never_creates_an_edge_twice():
    """Seed 219: two flips of one pass created the same edge (113, 114), shared by four faces,
    and the Mesh built from the result was refused as non-manifold (found in a bilayer-coupling
    sweep, where it ended a point as an internal error). Every pass must stay a 2-manifold of
    the sphere's topology with the vertices untouched."""
    for seed in (219, 3, 17):
        m = jittered_sphere(seed)
        out, n = delaunay_flips(m, max_passes=3)  # raised MeshError for seed 219
        assert n > 0 and np.array_equal(out.vertices, m.vertices)
        V, E, F = out.n_vertices, out.topology.n_edges, out.n_faces
        assert V - E + F == 2
        assert len({tuple(sorted(f)) for f in out.faces.tolist()}) == F
        assert np.bincount(out.topology.edges.ravel(), minlength=V).min() >= 3
