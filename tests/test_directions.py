"""Search directions: L-BFGS with its metric taken from stored Riesz maps.

The reference for every check is the two-loop recursion that solves for G q and G y of the
newest pair afresh (the metric's own solver), which the stored maps must reproduce."""

import numpy as np
import pytest

import helfrich
from helfrich import solvers
from helfrich.directions import _two_loop
from helfrich.optimize import Relaxation, _Metric
from helfrich.options import RelaxOptions


def instrumented_run(monkeypatch, normal_motion, iterations):
    """Relax a 642-vertex prolate for ``iterations`` iterations; per direction, the relative
    difference from the solving recursion, the number of stored pairs and the Riesz-map
    columns solved since the last direction."""
    mesh = helfrich.ellipsoid(1, 1, 1.6, resolution=3)
    opts = RelaxOptions.coerce(None, reduced_volume=0.9, normal_motion=normal_motion, gtol=0, ftol=0)
    columns, metrics = [0], []
    solve = _Metric.solve

    def counted(self, G):
        columns[0] += G.shape[1]
        return solve(self, G)
    monkeypatch.setattr(_Metric, "solve", counted)
    run = Relaxation(mesh, opts, opts.targets(mesh))
    own = run.stepper.direction
    rows = []

    def checked(r, cg):
        if not metrics or metrics[-1] is not r.metric:
            metrics.append(r.metric)
        p = own(r, cg)
        solved = columns[0]
        st = r.stepper
        ref = -_two_loop(cg.gc, cg.zc, st.s_list, st.y_list, [None] * len(st.y_list), r.metric, False)
        rows.append((np.linalg.norm(p - ref) / np.linalg.norm(ref), len(st.s_list), solved))
        columns[0] = 0
        return p

    run.stepper.direction = checked
    for it in range(1, iterations + 1):
        assert run.iterate(it) is None
    return np.array(rows), len(metrics)


def test_lbfgs_stored_maps_reproduce_the_solves_exactly(monkeypatch):
    # without normal motion G = B^-1 is one linear map per factorization: G y as a difference
    # of two maps and G q from them agree with fresh solves to rounding (the direct factor)
    rows, n_metrics = instrumented_run(monkeypatch, False, 45)
    with_memory = rows[rows[:, 1] > 0]
    assert n_metrics >= 3  # the stored maps were re-solved on refactored metrics
    assert len(with_memory) >= 30 and with_memory[:, 1].max() == 10
    assert with_memory[:, 0].max() < 1e-10
    # 3 vectors (the gradient and two constraint gradients) per iteration, never the 5 of the
    # solving recursion; a refactored metric adds one batch of the stored pairs
    extra = with_memory[:, 2] - 9
    assert np.all((extra == 0) | (extra == 3 * with_memory[:, 1]))
    assert 2 <= np.count_nonzero(extra) <= n_metrics


def test_lbfgs_with_normal_motion_and_the_direct_factor_solves_as_before(monkeypatch):
    # the default: G y and G q solved (5 vectors per iteration), the iterates exactly the
    # solving recursion's
    rows, _ = instrumented_run(monkeypatch, True, 30)
    with_memory = rows[rows[:, 1] > 0]
    assert len(with_memory) >= 20
    assert np.all(with_memory[:, 2] == 15)
    assert np.all(with_memory[:, 0] == 0)


def test_lbfgs_with_normal_motion_and_multigrid_takes_the_scale_from_stored_maps(monkeypatch):
    # the multigrid metric (forced here on 642 vertices): G changes with the normals every
    # iteration, so the stored difference gives only the scale (a few per cent off) and G q
    # is solved: 4 vectors per iteration, not 5; the directions differ from the solving
    # recursion's by the scale's error, more than the CG tolerance (1e-8) and below 10 %
    monkeypatch.setattr(solvers, "REUSED_DIRECT_MAX_UNKNOWNS", 0)
    rows, _ = instrumented_run(monkeypatch, True, 30)
    with_memory = rows[rows[:, 1] > 0]
    assert len(with_memory) >= 20
    assert np.all(with_memory[:, 2] == 12)
    assert 1e-6 < np.median(with_memory[:, 0]) and with_memory[:, 0].max() < 0.1


@pytest.mark.parametrize("normal_motion", [False, True])
def test_lbfgs_relaxation_reaches_seifert_prolate(normal_motion):
    # the whole loop with stored maps: Seifert, Berndl & Lipowsky's e = 1.192 at v = 0.9
    # (digitized, +-0.01; docs/references.md). Without normal motion the tangential drift keeps
    # the dual norm above gtol on this mesh (so before the stored maps too): e only
    r = helfrich.relax(helfrich.ellipsoid(1, 1, 1.6, resolution=3), reduced_volume=0.9,
                       normal_motion=normal_motion, max_iter=1000)
    assert r.status == "converged" or not normal_motion
    assert abs(r.e - 1.192) < 0.02


@pytest.mark.parametrize("normal_motion", [True, False])
def test_newton_steps_have_no_rigid_motion(normal_motion):
    """The Newton step is lumped-L2 orthogonal to the six rigid motions (as the motion can make
    them: projected onto the vertex normals with normal motion). The energy does not resist
    them, so nothing else bounds them: measured on a coarse adaptive discocyte before the
    deflation, the volume centroid moved 0.4 R0 between two remeshings while its smallest angle
    fell from 30 to 11 degrees (tests/test_adapt.py checks that run). The step on this mesh,
    off equilibrium, is not small, so a rigid part would show at its size."""
    from helfrich.directions import Newton, RigidMotions
    from helfrich.geometry import vertex_areas

    mesh = helfrich.ellipsoid(1, 1.2, 1.6, resolution=2)
    opts = RelaxOptions.coerce(None, reduced_volume=0.9, optimizer="newton", normal_motion=normal_motion,
                               gtol=0, ftol=0, stability=False)
    run = Relaxation(mesh, opts, opts.targets(mesh))
    assert run.iterate(1) is None and run.iterate(2) is None  # the homotopy moves the volume first
    run.refresh_metric(3)
    cg = run.constrained_gradient()
    p = Newton().direction(run, cg)
    V = run.mesh.vertices
    for d in RigidMotions(V, vertex_areas(V, run.mesh.faces), run.metric.project).duals:
        # relative to the component the step would have along a unit motion of the same size
        assert abs(np.sum(d * p)) <= 1e-8 * np.linalg.norm(d) * np.linalg.norm(p)
    assert np.linalg.norm(p) > 1e-3 * np.sqrt(len(V))  # a real step, not a vanishing one


def test_the_constrained_gradient_does_nothing_along_the_rigid_motions():
    """With the Newton direction the constrained gradient gc annihilates the six rigid motions'
    fields, and L-BFGS's is the one with the constraints alone. Without normal
    motion the exact gradient already does (sum g_i = 0, sum X_i x g_i = 0), so the dual norm is
    the one with the constraints alone, to rounding; with normal motion the gradient with the
    constraints alone acts on the motions' normal fields (the normal projection of its
    tangential part), and that part is taken out."""
    from helfrich.directions import RigidMotions
    from helfrich.geometry import vertex_areas

    mesh = helfrich.ellipsoid(1, 1.2, 1.6, resolution=2)
    mesh = mesh.with_vertices(mesh.vertices + 0.01 * np.random.default_rng(0).normal(size=mesh.vertices.shape))
    norms, leaks = {}, {}
    for normal_motion in (False, True):
        opts = RelaxOptions.coerce(None, normal_motion=normal_motion, optimizer="newton", stability=False)
        run = Relaxation(mesh, opts, opts.targets(mesh))
        run.refresh_metric(1)
        cg = run.constrained_gradient()
        V = run.mesh.vertices
        motions = RigidMotions(V, vertex_areas(V, run.mesh.faces), run.metric.project)
        for f in motions.fields:
            assert abs(np.sum(cg.gc * f)) <= 1e-10 * np.linalg.norm(cg.gc) * np.linalg.norm(f)
        # the norm with the constraints alone, as before the rigid motions were taken out
        g = run.objective_gradient(run.current)
        cons = run.constraint_gradients(run.current)
        Z = run.metric.solve(np.concatenate([g] + cons, axis=1))
        Zc = [Z[:, 3 * i + 3:3 * i + 6] for i in range(len(cons))]
        lam = np.linalg.solve([[np.sum(a * z) for z in Zc] for a in cons], [np.sum(a * Z[:, :3]) for a in cons])
        gc, zc = g - sum(m * a for m, a in zip(lam, cons)), Z[:, :3] - sum(m * z for m, z in zip(lam, Zc))
        norms[normal_motion] = (cg.norm, run.R0 * np.sqrt(np.sum(gc * zc)) / run.scale)
        leaks[normal_motion] = max(abs(np.sum(gc * f)) / (np.linalg.norm(gc) * np.linalg.norm(f))
                                   for f in motions.fields)
    assert norms[False][0] == pytest.approx(norms[False][1], rel=1e-8)
    assert leaks[False] < 1e-8
    assert leaks[True] > 1e-3  # measured 1.8e-2
    opts = RelaxOptions.coerce(None, stability=False)  # L-BFGS, normal motion
    run = Relaxation(mesh, opts, opts.targets(mesh))
    run.refresh_metric(1)
    cg = run.constrained_gradient()
    assert cg.motions is None and cg.norm == pytest.approx(norms[True][1], rel=1e-12)
