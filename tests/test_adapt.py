"""Adaptive remeshing: size field, splits, collapses, the cup and pear starts, and relax with a
changing vertex count."""

import math

import numpy as np
import pytest

import helfrich
from helfrich.adapt import (
    COLLAPSE_RATIO,
    SPLIT_RATIO,
    SizeField,
    adapt,
    collapse_short_edges,
    out_of_band,
    split_long_edges,
    target_edge_lengths,
    vertex_curvature,
)
from helfrich.branches import find_neck
from helfrich.generators import branch_start, budded_pear, stomatocyte, surface_of_revolution
from helfrich.geometry import corner_angles, edge_lengths, face_normals_and_areas
from helfrich.intersections import self_intersections
from helfrich.optimize import FITS_AT_CONVERGENCE
from helfrich.options import RelaxOptions
from helfrich.testing import energy_monotone, lowest_on_last_mesh


def _outward(mesh):
    """Every face normal points away from the origin (a star-shaped mesh with no fold)."""
    n, _ = face_normals_and_areas(mesh.vertices, mesh.faces)
    return np.all(np.einsum("ij,ij->i", n, mesh.vertices[mesh.faces].mean(axis=1)) > 0)


def test_vertex_curvature_is_one_over_radius_on_a_sphere():
    """|theta| / (circumcentre distance) on an icosphere of radius 2 is 1/2 up to O(h^2):
    1.5 % at 162 vertices, and the error falls about 4-fold per subdivision (rate 2)."""
    err = [np.abs(vertex_curvature(helfrich.icosphere(s, radius=2.0)) / 0.5 - 1).max() for s in (2, 3, 4)]
    assert err[0] < 0.02
    assert all(a / b > 3.5 for a, b in zip(err, err[1:]))


def test_target_lengths_follow_curvature_are_clipped_and_graded():
    m = helfrich.ellipsoid(1, 1, 0.3, resolution=4)  # rim curvature a / c^2 = 11, poles c / a^2 = 0.3
    size = SizeField(edge_angle=0.2, h_min=0.03, h_max=0.2, grading=1.3)
    h, needed, limited = target_edge_lengths(m, size)
    assert h.min() >= 0.03 - 1e-15 and h.max() <= 0.2 + 1e-15
    rim, pole = np.abs(m.vertices[:, 2]) < 0.02, np.abs(m.vertices[:, 2]) > 0.299
    assert h[rim].max() < 0.05 and np.all(h[pole] == 0.2)
    i, j = m.topology.edges.T
    assert np.all(h[i] <= 1.3 * h[j] * (1 + 1e-12)) and np.all(h[j] <= 1.3 * h[i] * (1 + 1e-12))
    assert not limited and needed > m.n_vertices / 10


def test_budget_scales_the_field_up():
    m = helfrich.icosphere(4)
    free, n_free, _ = target_edge_lengths(m, SizeField(edge_angle=0.05, h_min=0.01, h_max=0.2))
    h, needed, limited = target_edge_lengths(m, SizeField(edge_angle=0.05, h_min=0.01, h_max=0.2, max_vertices=800))
    assert limited and needed == n_free > 800
    assert np.all(h > free)
    fine, rep = adapt(m, SizeField(edge_angle=0.05, h_min=0.01, h_max=0.2, max_vertices=800))
    assert rep.budget_limited and 500 < fine.n_vertices < 1.3 * 800


def test_splits_put_new_vertices_on_the_sphere_and_keep_orientation():
    m = helfrich.icosphere(2)  # edges ~0.25
    h = np.full(m.n_vertices, 0.08)
    fine, h2, n = split_long_edges(m, h)
    L = edge_lengths(fine.vertices, fine.topology.edges)
    assert n > 0 and fine.n_vertices == m.n_vertices + n and h2.shape == (fine.n_vertices,)
    assert L.max() <= SPLIT_RATIO * 0.08 * 1.05  # the passes stop when none is left (tolerance: max_passes)
    # the curved midpoint lies on the circle arc the end points' normals define: the first
    # generation is on the sphere up to O(L^4), later ones use interpolated normals; all are at
    # least 3x closer than the first chords' midpoints (sagitta L^2 / 8 = 7.8e-3 for L = 0.25)
    assert np.abs(np.linalg.norm(fine.vertices, axis=1) - 1).max() < 7.8e-3 / 3
    assert fine.volume > 0 and fine.topology.euler_characteristic == 2 and _outward(fine)


def test_collapses_coarsen_and_never_fold():
    m = helfrich.irregular_icosphere(4, seed=3)  # 2562 vertices, edges ~0.08
    h = np.full(m.n_vertices, 0.2)
    coarse, h2, n = collapse_short_edges(m, h)
    assert n > 1000 and coarse.n_vertices == m.n_vertices - n and h2.shape == (coarse.n_vertices,)
    assert coarse.topology.euler_characteristic == 2 and _outward(coarse)
    assert np.abs(np.linalg.norm(coarse.vertices, axis=1) - 1).max() < 5e-3
    # no collapse made an edge the next split would cut again
    i, j = coarse.topology.edges.T
    assert edge_lengths(coarse.vertices, coarse.topology.edges).max() <= SPLIT_RATIO * 0.2 * (1 + 1e-12)


def test_adapt_fits_the_band_on_a_cup():
    """The stomatocyte start: after one call at most ~3 % of edges lie outside [4/5, 4/3] of
    their targets, no triangle below 20 degrees, still a closed embedded sphere, and the neck
    (curvature ~ 1/lip = 12.5) gets edges near h_min."""
    m = stomatocyte(0.55)
    R0 = math.sqrt(m.area / (4 * math.pi))
    size = SizeField(edge_angle=0.1, h_min=0.01 * R0, h_max=0.15 * R0)
    a, rep = adapt(m, size)
    h, _, _ = target_edge_lengths(a, size)
    assert out_of_band(a, h) <= 0.035
    assert np.degrees(corner_angles(a.vertices, a.faces).min()) > 20
    assert a.topology.euler_characteristic == 2 and self_intersections(a).shape[0] == 0
    assert rep.splits > 0 and rep.collapses > 0 and rep.n_vertices == a.n_vertices
    assert abs(a.reduced_volume - m.reduced_volume) < 2e-3  # splits on the smooth surface keep v
    L = edge_lengths(a.vertices, a.topology.edges)
    assert L.min() < 2 * COLLAPSE_RATIO * 0.01 * R0 and L.max() > 0.1 * R0


def test_neck_circumference_has_many_edges():
    """At the cup's neck (radius 0.15) the adapted mesh has far more than 10 edges around."""
    a, _ = adapt(stomatocyte(0.55), SizeField(edge_angle=0.1, h_min=0.01, h_max=0.15))
    X = a.vertices
    r = np.hypot(X[:, 0], X[:, 1])
    z_neck = X[np.argmin(np.where(X[:, 2] > 0.5, r, np.inf)), 2]
    band = np.abs(X[:, 2] - z_neck) < 0.01
    assert np.unique(np.round(np.arctan2(X[band, 1], X[band, 0]), 2)).size > 20


@pytest.mark.parametrize("v", [0.5, 0.55, 0.6, 0.7])
def test_stomatocyte_start_has_the_requested_shape(v):
    m = stomatocyte(v)
    assert abs(m.reduced_volume - v) < 0.015  # the lip, not counted by the two-sphere formula
    assert np.degrees(corner_angles(m.vertices, m.faces).min()) > 25
    assert self_intersections(m).shape[0] == 0 and m.topology.euler_characteristic == 2
    assert m.volume > 0


def test_budded_pear_start():
    m = budded_pear(0.75)
    assert abs(m.reduced_volume - 0.75) < 0.02 and m.volume > 0
    assert self_intersections(m).shape[0] == 0 and np.degrees(corner_angles(m.vertices, m.faces).min()) > 25
    with pytest.raises(ValueError, match="0.71 <= reduced_volume"):
        budded_pear(0.6)


def test_surface_of_revolution_of_a_circle_is_a_sphere():
    t = np.linspace(-np.pi / 2, np.pi / 2, 2001)
    r, z = np.cos(t), np.sin(t)
    r[0] = r[-1] = 0.0
    m = surface_of_revolution(r, z, edge=0.05)
    assert abs(m.area / (4 * np.pi) - 1) < 2e-3 and abs(m.volume / (4 / 3 * np.pi) - 1) < 3e-3
    assert np.allclose(np.linalg.norm(m.vertices, axis=1), 1, atol=1e-6)
    with pytest.raises(ValueError, match="r = 0"):
        surface_of_revolution(r + 0.1, z)


def test_a_graded_surface_of_revolution_follows_its_edge_lengths():
    """With one edge length per profile sample, rings lie at equal steps of the integral of
    ds / edge: a sphere meshed at 0.02 on its upper half and 0.08 on its lower one has edges
    near each; a constant array gives the scalar's mesh; a wrong-sized array is refused."""
    t = np.linspace(-np.pi / 2, np.pi / 2, 4001)
    r, z = np.cos(t), np.sin(t)
    r[0] = r[-1] = 0.0
    h = np.where(z > 0, 0.02, 0.08)
    m = surface_of_revolution(r, z, h)
    assert np.allclose(np.linalg.norm(m.vertices, axis=1), 1, atol=1e-6)
    E = m.topology.edges
    L = helfrich.geometry.edge_lengths(m.vertices, E)
    zm = 0.5 * (m.vertices[E[:, 0], 2] + m.vertices[E[:, 1], 2])
    # away from the poles and the step between the halves; a ring's zipped edges are the
    # longest (the diagonal of a cell about an edge square: up to sqrt(2) edge)
    assert 0.015 < np.median(L[zm > 0.3]) < 0.025 and 0.06 < np.median(L[zm < -0.3]) < 0.1
    const = surface_of_revolution(r, z, np.full_like(r, 0.05))
    same = surface_of_revolution(r, z, 0.05)
    assert const.n_vertices == same.n_vertices and np.allclose(const.vertices, same.vertices, atol=1e-9)
    with pytest.raises(ValueError, match="one positive length per profile sample"):
        surface_of_revolution(r, z, h[:-1])


# --- relax with an adaptive mesh ------------------------------------------------------------------

COARSE = dict(adaptive=True, edge_angle=0.3, h_max=0.35, stability=False)
# The prolate runs below test L-BFGS's own machinery on adaptive meshes (drift control, the
# polish, the two-period stop), so they name it: Newton, the adaptive default, converges those
# starts in about 30 iterations without any of it (test_the_default_adaptive_prolate_...)
LBFGS = dict(optimizer="lbfgs")


FINE = {**COARSE, "edge_angle": 0.2, "h_max": 0.25}


def rotated(mesh, seed: int):
    """The mesh turned by the random rotation of ``seed`` (as benchmarks/rotated_starts.py turns
    its starts): only the rounding changes."""
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q[:, 0] *= np.sign(np.linalg.det(q))  # a rotation, not a reflection
    return mesh.with_vertices(mesh.vertices @ q.T)


@pytest.fixture(scope="module")
def adaptive_prolate():
    """An adaptive relaxation to v = 0.85 from a coarse 162-vertex sphere (~650 vertices, 10 s).

    Before drift control, whether it converged within its 1500 iterations followed the rounding:
    on an AVX-512 machine (2026-12-21) 9 of 12 starts rotated at random did, and this one and two
    others drifted on their last mesh, e falling about 1e-4 relative per redistribution period
    while the edge lengths' spread doubled (docs/relax.md, item 6). With it, 11 of 12 converge;
    this one in 405 iterations, drift control on from iteration 325
    (benchmarks/rotated_starts.py)."""
    return helfrich.relax(helfrich.icosphere(2), reduced_volume=0.85, max_iter=1500, **COARSE, **LBFGS)


@pytest.fixture(scope="module")
def adaptive_prolate_fine():
    """The same at a finer size field (~1500 vertices, 10-25 s): 12 of 12 rotated starts converge
    (11 of 12 before a polish that degrades a triangle was abandoned, docs/relax.md item 3)."""
    return helfrich.relax(helfrich.icosphere(2), reduced_volume=0.85, max_iter=1500, **FINE, **LBFGS)


@pytest.mark.slow
@pytest.mark.parametrize("run", ["adaptive_prolate", "adaptive_prolate_fine"])
def test_adaptive_relax_converges_on_a_new_mesh(run, request):
    r = request.getfixturevalue(run)
    assert r.status == "converged", r.message
    assert r.mesh.n_vertices > 3 * 162
    assert abs(r.reduced_volume - 0.85) < 1e-6
    # Seifert's prolate at v = 0.85: e = 1.286 (read off the published figure, +-0.01)
    assert abs(r.e - 1.286) < 0.015
    events = [h for h in r.history if "remesh" in h]
    assert events and all(h["energy_before_redistribution"] is not None for h in events)
    assert all(h["remesh"]["n_vertices"] > 0 for h in events)
    # events on schedule wait twice as long each time, so that the run converges on its last
    # mesh: after the k-th event the next "size" event comes at least redistribute_every 2^k
    # iterations later; "quality" events (triangles below 15 degrees) may come any time, and
    # double the wait too (measured 2026-12-21: events at 25, 75, 175, 375, or a "quality" event
    # at 25 first)
    its = [h["iteration"] for h in events]
    reasons = [h["remesh"]["reason"] for h in events]
    # "fit": the run met gtol on a mesh out of its size field's band and remeshed first (at most
    # FITS_AT_CONVERGENCE times)
    assert set(reasons) <= {"size", "quality", "fit"} and reasons.count("size") >= 2
    assert reasons.count("fit") <= FITS_AT_CONVERGENCE
    every = helfrich.RelaxOptions().redistribute_every
    for k in range(1, len(events)):
        if reasons[k] == "size":
            assert its[k] - its[k - 1] >= every * 2**k, (its, reasons)
    assert energy_monotone(r.history)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 3, 4, 8])
def test_a_coarse_adaptive_prolate_converges_from_rotated_starts(seed):
    """Four rotated L-BFGS starts of the coarse prolate (the fixture's size field). On seeds 1 and 4
    drift control came on (at iterations 325 and 350, AVX-512 machine, 2026-12-21) and they then
    converged (550 and 525 iterations, 10 s). On seed 3 the redistributions came to alternate
    between two vertex distributions (the energy before them between two levels 1.2e-6 apart):
    it converged at 1125 by the two-period test, and ran to max_iterations before it. Each ends
    near the unrotated run's e: how near is a discretisation error (converged rotated starts of
    this size field end between 1.28435 and 1.28466, against 1.285676 for the surface of
    revolution). The final triangles stay above 20 degrees. Each ends at the lowest energy at the
    targets of its last mesh: seed 8 used to end 6.3e-5 above it, after a polish that degraded
    a triangle and was abandoned; polishing with Newton steps, it converges at iteration 704
    (949 before) at that lowest state (benchmarks/rotated_starts.py, Zen 4 machine,
    2026-12-22)."""
    r = helfrich.relax(rotated(helfrich.icosphere(2), seed), reduced_volume=0.85, max_iter=1500, **COARSE,
                       **LBFGS)
    assert r.status == "converged", r.message
    assert abs(r.reduced_volume - 0.85) < 1e-6
    assert abs(r.e / 1.285676 - 1) < 2e-3  # the coarse size field's own error: 8e-4 to 1.0e-3 below
    assert r.quality["min_angle_deg"] > 20
    assert r.energy <= lowest_on_last_mesh(r.history) * (1 + 1e-12)


def test_lowest_on_last_mesh_reads_only_the_last_connectivity_at_the_targets():
    """helfrich.testing.lowest_on_last_mesh: an earlier mesh's lower energy, a state off the
    targets and the energy just before the remeshing event itself do not count; the energy
    just before a later redistribution does; without any event the whole run is one mesh."""
    def rec(W, at=True, before=None, remesh=False):
        r = {"energy": W, "at_target": at, "energy_before_redistribution": before}
        return {**r, "remesh": {"reason": "size"}} if remesh else r

    history = [rec(1.0), rec(0.5), rec(2.0, before=0.4, remesh=True), rec(1.5), rec(0.9, at=False),
               rec(1.4, before=1.2), rec(1.3)]
    assert lowest_on_last_mesh(history) == 1.2
    assert lowest_on_last_mesh(history[:2]) == 0.5


@pytest.mark.parametrize("seed", [0, 4, 7])
def test_the_default_adaptive_prolate_converges_at_the_lowest_state_of_its_mesh(seed):
    """optimizer=None is Newton on an adaptive mesh. The coarse prolate of the L-BFGS tests above,
    from rotated starts (benchmarks/rotated_starts.py --optimizer newton, 2026-12-22): 36 of 36
    runs over three size fields converged in 24-34 iterations (L-BFGS: 300-1450, 35 of 36), each
    at the lowest energy at the targets of its last mesh; the surface of revolution's e is
    1.285676, the coarse field's error 8e-4 to 1.3e-3 below it. Each run takes about a second."""
    r = helfrich.relax(rotated(helfrich.icosphere(2), seed), reduced_volume=0.85, max_iter=1500, **COARSE)
    assert r.options.resolved_optimizer == "newton"
    assert r.status == "converged" and r.iterations <= 60, r.message
    assert abs(r.reduced_volume - 0.85) < 1e-6
    assert -2e-3 < r.e / 1.285676 - 1 < 0
    assert r.energy <= lowest_on_last_mesh(r.history) * (1 + 1e-12)
    assert energy_monotone(r.history)
    assert r.quality["min_angle_deg"] > 25  # measured 29.3-38.9 degrees over the 36 runs


@pytest.mark.slow  # about 5 s
def test_a_default_adaptive_run_resumes_after_a_remeshing_event(tmp_path):
    """Newton on an adaptive mesh, stopped by its callback after its first remeshing event (a
    quality event at iteration 25, 162 -> ~900 vertices) and resumed from the checkpoint: it goes
    on from the changed mesh and converges where the run without the stop does. Not to the last
    bit: the resumed run factors the H1 metric afresh on the checkpoint's mesh (the other reuses
    an older factorization between refreshes), and the inexact Newton step depends on its
    preconditioner (measured: e 2e-10 relative apart, the same 32 iterations)."""
    kw = dict(reduced_volume=0.8, max_iter=60, **COARSE)
    start = helfrich.icosphere(2)
    whole = helfrich.relax(start, **kw)
    ck = tmp_path / "run.npz"
    first = helfrich.relax(start, checkpoint=ck, callback=lambda it, mesh, rec: it == 27, **kw)
    assert first.status == "interrupted" and any("remesh" in h for h in first.history)
    assert first.mesh.n_vertices != start.n_vertices
    resumed = helfrich.relax(start, resume=ck, **kw)
    assert resumed.history[:27] == first.history
    assert whole.status == resumed.status == "converged"
    assert resumed.mesh.n_vertices == whole.mesh.n_vertices
    assert resumed.e == pytest.approx(whole.e, rel=1e-8)


@pytest.mark.slow
def test_remeshing_a_converged_prolate_moves_e_less_than_its_discretisation_error(adaptive_prolate,
                                                                                  adaptive_prolate_fine):
    """Remesh the converged prolate to another size field and relax again (fixed mesh): e moves
    by less than the discretisation error, measured as the distance to the same adaptive run at
    a finer size field (edge_angle 0.2: 1.28518 against 1.28448, 7.0e-4; the move: 3.7e-4). The
    finer run converges at the redistribution's resolution: its gradient norm stays at 2-5 gtol,
    because descent between redistributions lowers the discrete energy partly by degrading the
    triangles and each redistribution undoes that."""
    r = adaptive_prolate
    assert r.status == "converged", r.message
    other, _ = adapt(r.mesh, SizeField(edge_angle=0.25, h_min=0.01, h_max=0.3))
    assert other.n_vertices != r.mesh.n_vertices
    again = helfrich.relax(other, reduced_volume=0.85, max_iter=600, stability=False)
    fine = adaptive_prolate_fine
    assert fine.status == "converged", fine.message
    # it ends on the lowest state it reached on its last mesh, before or after any
    # redistribution there: its last iterate (descending from the lowest one when that was less
    # stationary, "polished"), or the lowest one returned instead
    H = fine.history
    assert any("remesh" in h for h in H)
    assert fine.energy <= lowest_on_last_mesh(H) * (1 + 1e-12)
    if fine.returned_iteration is not None:  # the last iterate was above the lowest (measured once: 5.9e-6)
        assert "lowest state" in fine.message and fine.energy < H[-1]["energy"]
    else:
        assert fine.energy == pytest.approx(H[-1]["energy"], rel=1e-12)
    discretisation = abs(r.e - fine.e)
    assert 0 < abs(again.e - r.e) < discretisation


@pytest.mark.slow  # about 30 s each
@pytest.mark.parametrize("family, v, start, reference", [
    # the surfaces of revolution (helfrich.axisymmetric, no shared code): 1.955680 and 1.983866
    ("discocyte", 0.6, lambda: branch_start("oblate", 0.6, resolution=2), ("oblate", 48)),
    ("stomatocyte", 0.55, lambda: stomatocyte(0.55, edge=0.16), ("stomatocyte", 64)),
])
def test_remeshing_a_converged_discocyte_or_stomatocyte_moves_e_less_than_its_discretisation_error(
        family, v, start, reference):
    """As for the prolate: remesh the converged adaptive shape to another size field and relax
    again with the same settings. e moves by less than the discretisation error, here measured
    against the surface of revolution. Measured (coarse size field, Newton): the discocyte
    1.946818 at 2.4k vertices, 8.9e-3 below its surface of revolution, and 1.942964 after the
    remeshing (a move of 3.9e-3); the stomatocyte 1.992149 at 1.4k vertices, 8.3e-3 above, and
    1.991855 after (2.9e-4)."""
    from helfrich.axisymmetric import axisymmetric_shape

    first = helfrich.relax(start(), reduced_volume=v, optimizer="newton", max_iter=1500, **COARSE)
    branch = "oblate" if family == "discocyte" else family
    assert first.status == "converged" and first.branch == branch, first.message
    other, _ = adapt(first.mesh, SizeField(edge_angle=0.25, h_min=0.01, h_max=0.3))
    assert other.n_vertices != first.mesh.n_vertices
    again = helfrich.relax(other, reduced_volume=v, optimizer="newton", max_iter=600, **COARSE)
    assert again.status == "converged" and again.branch == first.branch, again.message
    exact = axisymmetric_shape(v, reference[0], modes=reference[1])
    assert exact.success
    discretisation = abs(first.e - exact.energy)
    assert 0 < abs(again.e - first.e) < discretisation


@pytest.mark.slow
def test_adaptive_checkpoint_resumes_on_the_changed_mesh(tmp_path):
    ck = tmp_path / "run.npz"
    start = helfrich.icosphere(2)
    first = helfrich.relax(start, reduced_volume=0.95, max_iter=40, checkpoint=ck, **COARSE, **LBFGS)
    assert first.mesh.n_vertices != start.n_vertices
    resumed = helfrich.relax(start, reduced_volume=0.95, max_iter=20, resume=ck, **COARSE, **LBFGS)
    # the run goes on from the checkpoint's mesh (another vertex count than the input's)
    assert resumed.history[:40] == first.history
    assert resumed.history[40]["iteration"] == 41 and len(resumed.history) == 60
    assert resumed.history[40]["energy"] <= first.history[-1]["energy"] * (1 + 1e-12)


def test_budget_too_small_is_reported():
    r = helfrich.relax(stomatocyte(0.6), reduced_volume=0.6, adaptive=True, max_vertices=1500, max_iter=30,
                       stability=False)
    assert any("max_vertices = 1500" in w and "--max-vertices" in w for w in r.warnings)
    assert r.mesh.n_vertices < 1.3 * 1500
    assert np.degrees(corner_angles(r.mesh.vertices, r.mesh.faces).min()) > 5


@pytest.mark.slow
def test_second_spontaneous_curvature_branch_by_continuation_onto_an_adaptive_mesh():
    """c0 = 2.4 (H0 = 1.2 on a unit vesicle): Seifert, Berndl and Lipowsky (1991) have a second
    branch, a symmetric dumbbell, with e ~ 0.037 near v = 0.70 (read off their figure, +-0.01),
    where the fixed mesh's prolate collapses its neck (0.2 degrees, e 0.061 unconverged). The
    stable prolate at v = 0.72, continued to v = 0.70 on an adaptive mesh, reaches it (~30 s;
    at h_min 0.005 and edge_angle 0.1, 10.8k vertices: e = 0.0369, so the coarse mesh's
    discretisation error is about 0.001)."""
    prolate = helfrich.relax(helfrich.ellipsoid(1, 1, 2, resolution=3), reduced_volume=0.72, H0=1.2,
                             area=4 * math.pi, max_iter=3000, stability=False)
    assert prolate.status == "converged" and prolate.branch == "prolate", prolate.message
    r = helfrich.relax(prolate.mesh, reduced_volume=0.70, H0=1.2, area=4 * math.pi, adaptive=True, edge_angle=0.3,
                       h_min=0.01, optimizer="newton", max_iter=400, stability=False)
    assert r.status == "converged", r.message
    assert abs(r.e - 0.037) < 0.01 and r.e < prolate.e - 0.03
    neck = find_neck(r.mesh)
    # an open neck between two nearly round, nearly equal halves: the dumbbell, not a closed bud
    assert neck is not None and 3 * 0.01 < neck.radius < 0.15
    areas = [c["area"] for c in neck.compartments]
    assert all(c["reduced_volume"] > 0.97 for c in neck.compartments) and abs(areas[0] / areas[1] - 1) < 0.1
    assert np.degrees(corner_angles(r.mesh.vertices, r.mesh.faces).min()) > 15


@pytest.mark.slow  # about 20 s
def test_a_bud_is_caught_as_its_neck_crosses_the_resolution():
    """H0 = 2, v = 0.75 (R0 = 1) from the pear start with the adaptive defaults (Newton, h_min 0.01).
    The neck is checked every 5 iterations, so the run ends budded soon after the neck passes
    2.5 h_min and before the neck, narrowing below what the mesh resolves, puts e up. Measured:
    budded at iteration 40, neck radius 0.0248 (0.0234 with two BLAS threads), e 3.4 % (3.3 %)
    above the two-sphere limit; checked every 25 iterations, as before, the neck reached 0.0127
    and e 16 % above the limit."""
    r = helfrich.relax(budded_pear(0.75), reduced_volume=0.75, H0=2.0, area=4 * math.pi, adaptive=True,
                       max_iter=800, stability=False)
    assert r.status == "budded", r.message
    assert 2 * 0.01 < r.neck["radius"] < 2.5 * 0.01
    assert 0 < r.neck["e_over_limit"] < 0.05
    assert r.quality["min_angle_deg"] > 20  # measured 27


@pytest.mark.slow  # about 25-40 s
def test_a_bud_at_a_finer_neck_resolution_is_within_two_percent_of_its_limit():
    """The issue's budding case: H0 = 2, v = 0.75 from the pear start buds within 2 % of the
    energy of its limit shape (two spheres of the same total area and volume, 0.46253 here,
    solved for in the test). e approaches the limit about linearly in the neck
    radius, so this needs h_min = 0.005 (the neck closes to 2.5 h_min = 0.0125): measured budded
    at iteration 60, neck 0.0108, +1.7 %, smallest angle 15 degrees (benchmarks/adaptive.py
    --cases budding-fine); with two BLAS threads at 65, neck 0.0090, +1.4 %, 10.7 degrees. The
    default h_min = 0.01 gives +3.4 %."""
    r = helfrich.relax(budded_pear(0.75), reduced_volume=0.75, H0=2.0, area=4 * math.pi, adaptive=True,
                       h_min=0.005, max_iter=800, stability=False)
    assert r.status == "budded", r.message
    from scipy.optimize import brentq

    # radii cos t, sin t (in R0) hold the area; cos^3 t + sin^3 t = v holds the volume
    v = r.reduced_volume
    t = brentq(lambda t: math.cos(t) ** 3 + math.sin(t) ** 3 - v, 1e-9, math.pi / 4)
    limit = (1 - 2.0 * math.cos(t)) ** 2 + (1 - 2.0 * math.sin(t)) ** 2
    assert r.neck["limit_e"] == pytest.approx(limit, rel=1e-9) and limit == pytest.approx(0.46253, abs=1e-5)
    assert r.neck["radius"] < 2.5 * 0.005
    assert 0 < r.neck["e_over_limit"] < 0.02
    assert np.isfinite(r.mesh.vertices).all() and r.quality["min_angle_deg"] > 5  # the floor


@pytest.mark.slow  # about 30 s
def test_a_run_that_converges_with_its_neck_at_the_resolution_ends_budded():
    """c0 = 3, v = 0.80 from the pear start at h_min = 0.005: the neck closes to about 3 h_min and
    stops there, where the mesh cannot tell an open neck from a closed one; the surface of
    revolution's waist closes as its modes increase, towards the two-sphere limit
    (benchmarks/RESULTS.md). Measured: converged at iteration 107 with the neck at 0.0144
    (2.9 h_min, above the 2.5 h_min a descending run stops at), e 0.03 % above the limit; the run
    ends budded there instead of converged."""
    r = helfrich.relax(budded_pear(0.8), reduced_volume=0.8, H0=1.5, area=4 * math.pi, adaptive=True,
                       h_min=0.005, max_iter=600, stability=False)
    assert r.status == "budded", r.message
    assert "where the run converged" in r.message
    assert 2.5 * 0.005 <= r.neck["radius"] < 3 * 0.005
    assert r.neck["limit_e"] == pytest.approx(0.2127, abs=1e-4)
    assert 0 < r.neck["e_over_limit"] < 0.005  # measured 3e-4
    assert r.gradient_norm < 10 * r.options.gtol  # stationary: gtol, or the two-period stop's bound


@pytest.mark.slow  # about 10 s
def test_adaptive_pear_lies_on_the_pear_of_revolution():
    """c0 = 2.4, v = 0.75: Seifert, Berndl and Lipowsky's pear range (0.706 < v < 0.80). From the
    pear start on a coarse size field (edge_angle 0.3, h_min 0.01: 1.6k vertices) the run
    converges onto the pear of revolution with an open waist (helfrich.axisymmetric, no shared
    code: e = 0.11101 at 96 modes, waist 0.0596): measured e +3.9 %, mean vertex distance
    2.5e-3 R0, waist 0.059. The prolate there (e = 0.1088) is a different shape: its waist is
    0.46 R0. Finer meshes converge on it (benchmarks/pears.py: +0.44 % and 4.8e-4 at 12.8k
    vertices)."""
    from helfrich.axisymmetric import axisymmetric_shape

    r = helfrich.relax(budded_pear(0.75), reduced_volume=0.75, H0=1.2, area=4 * math.pi, adaptive=True,
                       edge_angle=0.3, h_min=0.01, optimizer="newton", max_iter=300, stability=False)
    assert r.status == "converged", r.message
    pear = axisymmetric_shape(0.75, "budded", H0=1.2, modes=96)
    assert pear.success and pear.branch == "pear"
    d = pear.distances(r.mesh)  # scaled to R0 = 1, as the pear
    assert d.mean() < 4e-3
    assert 0 < r.e / pear.energy - 1 < 0.06  # from above: the lumped estimator's error on 1.6k vertices
    neck = find_neck(r.mesh)
    assert neck is not None and abs(neck.radius * math.sqrt(4 * math.pi / r.mesh.area) / pear.neck_radius - 1) < 0.1


def _history(segments, spike_len=3):
    """A relax history: per segment a remeshing event (its record has "remesh"), a short spike
    of e after it (three times the segment's largest e, as events put it up), then the
    segment's e values, all at the targets."""
    out, it = [], 0
    for seg in segments:
        for k, e in enumerate([3 * max(seg)] * spike_len + list(seg)):
            it += 1
            rec = {"iteration": it, "e": float(e), "at_target": True}
            if k == 0:
                rec["remesh"] = {"reason": "quality"}
            out.append(rec)
    return out


def _cycle_note(history, adaptive=True):
    from types import SimpleNamespace
    from helfrich.optimize import Relaxation

    fake = SimpleNamespace(size_field=object() if adaptive else None, history=history,
                           options=SimpleNamespace(edge_angle=0.2, h_max=0.15))
    return Relaxation.cycle_note(fake)


def test_cycle_note_names_a_sawtooth_and_nothing_else():
    """A max_iterations message says when an adaptive run cycles: e falls between remeshing
    events (here 0.0148 -> 0.0124, as on the c0 = 3 dumbbell's neck) and each event puts it back.
    A descent that goes on (each interval below the last), one that has settled (falls of 1e-5)
    and a fixed mesh get no such sentence."""
    saw = [np.linspace(0.0148, 0.0124, 60)] * 4
    note = _cycle_note(_history(saw))
    # the events of the last two thirds of the run (252 records: from 84 on, at 127 and 190)
    assert "the energy cycles between remeshing events (2 since iteration 127)" in note
    assert "(--edge-angle, now 0.2) or h_max (--h-max, now 0.15)" in note
    assert "to 0.0124" in note and "edge_angle (--edge-angle, now 0.2)" in note
    fall = float(note.split("e falls by ")[1].split(" %")[0])
    interval = np.concatenate([[3 * 0.0148] * 2, saw[0]])  # after the event's record: two of the spike, the fall
    assert fall == pytest.approx(100 * (1 - 0.0124 / np.median(interval)), abs=0.05)
    descent = [np.linspace(1.5 - 0.1 * k, 1.4 - 0.1 * k, 60) for k in range(4)]
    assert _cycle_note(_history(descent)) == ""
    settled = [np.linspace(1.28450, 1.28449, 60)] * 4
    assert _cycle_note(_history(settled)) == ""
    assert _cycle_note(_history(saw), adaptive=False) == ""


@pytest.mark.slow  # about 5 s
def test_the_c0_three_dumbbell_converges_on_a_coarse_size_field():
    """The surface of revolution of c0 = 3, v = 0.70 (helfrich.axisymmetric: e = 0.016391, an open
    neck of 0.0616) relaxed adaptively at edge_angle 0.2. Until the rigid motions left the Newton
    step this run cycled: between remeshing events the neck narrowed and e fell 8-17 % below the
    shape of revolution, each event put it back, and it ended max_iterations after 300
    iterations (benchmarks/RESULTS.md). Now it converges (measured: 12 iterations, one `fit`
    event) with the neck open and two equal, round compartments. Its e is 11 % below the shape of
    revolution: this coarse field's error on an energy that small (the tops of the old cycles,
    0.0148 here and 0.0159 at edge_angle 0.1, extrapolated at second order to 0.0163)."""
    from helfrich.axisymmetric import axisymmetric_shape

    s = axisymmetric_shape(0.70, "prolate", H0=1.5, modes=96)
    r = helfrich.relax(s.mesh(0.06), reduced_volume=0.70, H0=1.5, adaptive=True, h_min=0.005, edge_angle=0.2,
                       optimizer="newton", max_iter=300, stability=False)
    assert r.status == "converged", r.message
    assert r.iterations <= 100
    assert -0.15 < r.e / s.energy - 1 < 0  # measured -0.110
    neck = find_neck(r.mesh)
    assert neck is not None and 0.04 < neck.radius < 0.0616  # measured 0.055: open, a little narrower
    assert all(c["reduced_volume"] > 0.98 for c in neck.compartments)  # measured 0.990, 0.990
    assert abs(neck.compartments[0]["area"] / neck.compartments[1]["area"] - 1) < 0.01
    assert r.quality["min_angle_deg"] > 25  # measured 32


def _volume_centroid(mesh) -> np.ndarray:
    p0, p1, p2 = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    vol = np.einsum("ij,ij->i", p0, np.cross(p1, p2)) / 6.0  # signed tetrahedra on the origin
    return ((p0 + p1 + p2) / 4.0 * vol[:, None]).sum(axis=0) / vol.sum()


@pytest.mark.parametrize("seed", [4, 5])
def test_a_coarse_adaptive_discocyte_does_not_drift_and_converges_on_a_fitting_mesh(seed):
    """The coarse discocyte from rotated oblate starts (benchmarks/rotated_starts.py, seeds 4 and
    5; 5-10 s). Newton steps used to translate the shape through normal motion, which shears the
    triangles: the volume centroid moved 0.4 R0 between two remeshings while the smallest angle
    fell from 30 to 11 degrees, a triangle below 15 degrees forced the next remeshing, and these
    seeds took 489 and 1072 iterations through 9 and 21 such events. With the rigid motions out
    of the step and of the gradient they converge in 24-28 iterations (measured 2026-12-21).
    The shape travels far after the start's adaptation, so the run meets gtol first on a mesh
    resolved for another shape (67 % of its edges out of band): it then remeshes once more
    ("fit") and converges on a mesh that fits its size field."""
    start = rotated(branch_start("oblate", 0.6, resolution=2), seed)
    centroids = []

    def watch(it, mesh, rec):
        centroids.append(_volume_centroid(mesh))

    r = helfrich.relax(start, reduced_volume=0.6, optimizer="newton", max_iter=300, callback=watch, **COARSE)
    assert r.status == "converged" and r.branch == "oblate", r.message
    assert r.iterations <= 60
    reasons = [h["remesh"]["reason"] for h in r.history if "remesh" in h]
    assert reasons.count("quality") <= 1 and "fit" in reasons, reasons
    R0 = math.sqrt(r.mesh.area / (4 * math.pi))
    drift = np.linalg.norm(np.array(centroids) - centroids[0], axis=1).max()
    assert drift < 0.01 * R0
    size = RelaxOptions.coerce(None, **COARSE).size_field(R0)
    assert out_of_band(r.mesh, target_edge_lengths(r.mesh, size)[0]) <= 0.05
    assert r.quality["min_angle_deg"] > 20
    assert abs(r.e / 1.955680 - 1) < 1e-2  # the coarse field's own error: 4.4-5.9e-3 below
