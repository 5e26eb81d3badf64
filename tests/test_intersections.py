"""Global self-intersection check against constructed cases with known answers."""

import numpy as np
import pytest

import helfrich
from helfrich.intersections import intersects_itself, self_intersections


@pytest.mark.parametrize("mesh", [helfrich.torus(3, 1, 24), helfrich.irregular_icosphere(4, seed=2),
                                  helfrich.ellipsoid(1, 1, 0.3, resolution=4)], ids=["torus", "irregular", "flat"])
def test_embedded_surfaces_have_no_crossings(mesh):
    assert self_intersections(mesh).shape == (0, 2) and not intersects_itself(mesh)


def test_two_interpenetrating_spheres():
    """Offset generic (not a symmetry of the icosphere, which would put edges exactly on
    edges); every crossing pair joins one face of each sphere."""
    a = helfrich.icosphere(3)
    m = helfrich.Mesh(np.vstack([a.vertices, a.vertices + [0.9137, 0.0123, 0.0311]]),
                      np.vstack([a.faces, a.faces + a.n_vertices]))
    p = self_intersections(m)
    assert len(p) > 50
    assert np.all(p[:, 0] < a.n_faces) and np.all(p[:, 1] >= a.n_faces)
    # the crossing faces straddle the intersection circle: x of their centroids near 0.4569
    c = m.vertices[m.faces[p[:, 0]]].mean(axis=1)
    assert np.all(np.abs(c[:, 0] - 0.4569) < 0.2)


def bent(rho):
    """A (1, 1, 4) prolate bent around the y axis with bend radius ``rho``: once the bend angle
    4 / rho exceeds pi the thin tip of each end runs inside the other end, and the two tubes
    cross where their radii are equal. Irregular mesh: a mirror-symmetric one makes the two
    ends mirror images about the crossing plane, so that they meet edge on edge exactly (a
    touching, not a crossing, in floating point)."""
    m = helfrich.irregular_ellipsoid(1, 1, 4, resolution=4, seed=5)
    x, y, z = m.vertices.T
    a = (z + 0.137) / rho
    return m.with_vertices(np.column_stack([(rho + x) * np.cos(a) - rho, y, (rho + x) * np.sin(a)])), z


def test_bent_prolate_crosses_itself_only_when_the_ends_meet():
    m, z = bent(1.1)
    p = self_intersections(m)
    assert len(p) > 10
    zc = z[m.faces].mean(axis=1)
    assert np.all(np.abs(zc[p]) > 2.0)  # only end caps take part ...
    assert np.all(np.sign(zc[p[:, 0]]) != np.sign(zc[p[:, 1]]))  # ... one from each end
    assert not intersects_itself(bent(2.0)[0])  # bend angle 2 rad < pi: embedded


def test_relax_flags_a_self_intersecting_result(monkeypatch):
    """The relaxation's final report carries the crossing count (forced here: its result for a
    prolate start is embedded, so the check is stubbed to a positive count)."""
    import helfrich.optimize as opt

    monkeypatch.setattr(opt, "self_intersections", lambda m: np.zeros((3, 2), dtype=np.int64))
    r = helfrich.relax(helfrich.ellipsoid(1, 1, 1.4, resolution=2), reduced_volume=0.95)
    assert any("intersects itself (3 pairs" in w for w in r.warnings)
