"""Remeshing operations keep a valid closed 2-manifold."""

import numpy as np
import pytest

import helfrich
from helfrich.geometry import vertex_normals
from helfrich.remesh import delaunay_flips, redistribute_implicitly, redistribute_tangentially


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


# --- implicit tangential redistribution -------------------------------------------------------------

def onto_sphere(m):
    return m.with_vertices(m.vertices / np.linalg.norm(m.vertices, axis=1)[:, None])


def twisted(m, rate):
    """Each vertex turned about z by ``rate`` z radians: a smooth slide along the unit sphere."""
    V = m.vertices
    c, s = np.cos(rate * V[:, 2]), np.sin(rate * V[:, 2])
    return m.with_vertices(np.stack([c * V[:, 0] - s * V[:, 1], s * V[:, 0] + c * V[:, 1], V[:, 2]], axis=1))


def twist_left(m, base):
    """The twist rate of m against base: least squares of the turn about z against z."""
    turn = np.arctan2(m.vertices[:, 1], m.vertices[:, 0]) - np.arctan2(base.vertices[:, 1], base.vertices[:, 0])
    turn = (turn + np.pi) % (2 * np.pi) - np.pi
    z = base.vertices[:, 2]
    return np.linalg.lstsq(np.stack([z, np.ones_like(z)], axis=1), turn, rcond=None)[0][0]


def test_implicit_redistribution_is_the_sweep_for_small_steps_and_tangential():
    """For tau -> 0 one implicit step is one sweep at rate tau, to first order: the difference,
    relative to the move, is O(tau) (0.07 % at 1e-3), so it falls tenfold with tau. Every step moves
    the vertices within the tangent planes of its starting vertex normals."""
    m = twisted(jittered_sphere(5, scale=0.05), 0.3)
    size = 0.1 + 0.1 * (m.vertices[:, 2] + 1)
    rel = []
    for tau in (1e-3, 1e-4):
        implicit = redistribute_implicitly(m, tau, size=size, steps=1).vertices - m.vertices
        sweep = redistribute_tangentially(m, sweeps=1, rate=tau, size=size).vertices - m.vertices
        rel.append(np.abs(implicit - sweep).max() / np.abs(sweep).max())
    assert rel[0] < 5e-3 and 8 < rel[0] / rel[1] < 12, rel
    moved = redistribute_implicitly(m, 30.0, size=size, steps=1)
    normal = np.einsum("ij,ij->i", moved.vertices - m.vertices, vertex_normals(m.vertices, m.faces))
    assert np.abs(normal).max() < 1e-12 * np.abs(moved.vertices - m.vertices).max() + 1e-15
    assert np.array_equal(moved.faces, m.faces)


def test_implicit_redistribution_undoes_a_smooth_slide_that_sweeps_barely_touch():
    """The fixed point of the sweeps on a 162-vertex sphere (the sweeps run to convergence, each
    time back onto the sphere), then twisted by 0.3 z radians about z. Three sweeps at rate 0.5
    take off 15 % of the twist (a smooth mode: its Laplacian eigenvalue mu is about 0.1, and the
    sweeps damp it by (1 - mu / 2)^3); two implicit steps at tau = 30 by 1 / (1 + 30 mu)^2 in the
    linear model, 94 %. Measured: 15 % and 77 %, the implicit steps' shortfall being the
    twist's nonlinearity (up to 17 degrees). The bounds: sweeps leave over 80 %, the implicit
    steps under 30 %."""
    base = helfrich.icosphere(2)
    for _ in range(200):
        base = onto_sphere(redistribute_tangentially(base, sweeps=5))
    start = twisted(base, 0.3)
    swept = onto_sphere(redistribute_tangentially(start))
    implicit = onto_sphere(redistribute_tangentially(redistribute_implicitly(start, 30.0)))
    assert twist_left(start, base) == pytest.approx(0.3, rel=1e-9)
    assert twist_left(swept, base) > 0.8 * 0.3
    assert twist_left(implicit, base) < 0.3 * 0.3
