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


def _clip_crosses(A, B, eps):
    """Independent reference for one ordered pair: the segment where triangle B meets the plane
    of A, clipped to A edge by edge, is longer than eps times the edge scale."""
    n = np.cross(A[1] - A[0], A[2] - A[0])
    n /= np.linalg.norm(n)
    d = (B - A[0]) @ n
    scale = max(np.abs(A - A[0]).max(), np.abs(B - B[0]).max())
    d[np.abs(d) <= 1e-12 * scale] = 0
    if np.all(d > 0) or np.all(d < 0) or np.all(d == 0):
        return False
    pts = [B[a] for a in range(3) if d[a] == 0]
    pts += [B[a] + (B[b] - B[a]) * d[a] / (d[a] - d[b]) for a, b in ((0, 1), (1, 2), (2, 0)) if d[a] * d[b] < 0]
    if len(pts) < 2:
        return False
    pts = np.array(pts)
    p, q = pts[0], pts[np.argmax(np.linalg.norm(pts - pts[0], axis=1))]
    t0, t1 = 0.0, 1.0
    for k in range(3):
        inward = np.cross(n, A[(k + 1) % 3] - A[k])
        fp, fq = (p - A[k]) @ inward, (q - A[k]) @ inward
        if fp < 0 and fq < 0:
            return False
        if fp < 0:
            t0 = max(t0, fp / (fp - fq))
        elif fq < 0:
            t1 = min(t1, fp / (fp - fq))
    return (t1 - t0) * np.linalg.norm(q - p) > eps * scale


def brute_force(mesh, eps=1e-9):
    """All face pairs with overlapping boxes, decided one by one by :func:`_clip_crosses`."""
    P = mesh.vertices[mesh.faces]
    lo, hi = P.min(axis=1), P.max(axis=1)
    out = set()
    for i in range(mesh.n_faces):
        j = np.arange(i + 1, mesh.n_faces)
        for k in j[np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)]:
            if not set(mesh.faces[i]) & set(mesh.faces[k]) and (_clip_crosses(P[i], P[k], eps)
                                                                 or _clip_crosses(P[k], P[i], eps)):
                out.add((i, int(k)))
    return out


@pytest.mark.parametrize("level", [2, 3])
def test_mirror_symmetric_spheres_match_brute_force(level):
    """Two icospheres offset by one radius are mirror images across x = 1/2: their faces cross
    where edges meet edges, which the former edge-through-triangle test missed (0 pairs). The
    interval test must find exactly the brute-force pairs (measured: 34 and 74)."""
    a = helfrich.icosphere(level)
    m = helfrich.Mesh(np.vstack([a.vertices, a.vertices + [1.0, 0.0, 0.0]]),
                      np.vstack([a.faces, a.faces + a.n_vertices]))
    found = set(map(tuple, self_intersections(m)))
    assert len(found) > 20
    assert found == brute_force(m)


def test_one_long_face_does_not_blow_up_the_grid():
    """A vertex pulled 30 radii out makes five faces thousands of grid cells long; the grid used
    to enumerate every cell of the largest face for every face (minutes). They are compared by
    boxes instead; the pairs must be those of a brute-force box check."""
    from helfrich.intersections import _candidate_pairs

    m = helfrich.icosphere(3)
    V = m.vertices.copy()
    V[0] *= 30
    P = V[m.faces]
    lo, hi = P.min(axis=1), P.max(axis=1)
    pairs = set(map(tuple, _candidate_pairs(lo, hi)))
    ov = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2)
    i, j = np.nonzero(np.triu(ov, 1))
    assert pairs == set(zip(i.tolist(), j.tolist()))
    assert self_intersections(m.with_vertices(V)).shape == (0, 2)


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
    """A converged run whose surface crosses itself is not called converged: status
    ``self_intersecting`` (forced here: its result for a prolate start is embedded, so the check
    is stubbed to a positive count)."""
    import helfrich.optimize as opt

    monkeypatch.setattr(opt, "self_intersections", lambda m: np.zeros((3, 2), dtype=np.int64))
    r = helfrich.relax(helfrich.ellipsoid(1, 1, 1.4, resolution=2), reduced_volume=0.95)
    assert r.status == "self_intersecting" and not r.converged and "intersects itself (3 pairs" in r.message
    assert any("intersects itself (3 pairs" in w for w in r.warnings)


def test_several_components_are_refused():
    """Two spheres under one area and one volume constraint would trade area silently."""
    a = helfrich.icosphere(2)
    two = helfrich.Mesh(np.vstack([a.vertices, a.vertices + [3.0, 0, 0]]), np.vstack([a.faces, a.faces + a.n_vertices]))
    with pytest.raises(helfrich.MeshError, match="2 connected components.*relax each component on its own"):
        helfrich.relax(two, reduced_volume=0.9)
