"""Where discrete curvature and relaxation are known to fail, and what helfrich's defaults do.
Bounds are the measured behaviour with a margin; the plain estimators' failures are asserted
too, so a change that hides them would show."""

import numpy as np
import pytest

import helfrich
from helfrich.stress import box_start, invaginated_start, stress_spheres
from helfrich.testing import energy_monotone

CASES = stress_spheres()
# default (regularized) energy error bound per case, measured 3.1e-4 / 1.5e-3 / 6.5e-4 / 4.6e-3 / 6.4e-4
BOUND = {"needles": 1e-3, "obtuse": 3e-3, "graded": 2e-3, "normal_noise": 1e-2, "high_valence": 2e-3}


@pytest.mark.parametrize("name", list(CASES))
def test_default_estimator_stays_accurate(name):
    m = CASES[name]
    H = helfrich.mean_curvature(m)
    assert np.all(np.isfinite(H))
    assert abs(helfrich.energy(m).e - 1) <= BOUND[name]


@pytest.mark.parametrize("name", ["obtuse", "normal_noise", "high_valence"])
@pytest.mark.parametrize("method", ["consistent", "lumped", "cotan"])
def test_plain_estimators_fail_where_expected(name, method):
    """Measured: 14-120 % energy errors for the plain liftings and the cotangent formula on
    obtuse and noisy meshes, 380-2400 % next to the valence-3 vertices of the hub mesh."""
    assert abs(helfrich.energy(CASES[name], method=method).e - 1) > 0.1


@pytest.mark.parametrize("name", ["needles", "graded"])
@pytest.mark.parametrize("method", helfrich.METHODS)
def test_needles_and_graded_sizes_are_harmless(name, method):
    assert abs(helfrich.energy(CASES[name], method=method).e - 1) < 2e-3


def test_near_flat_edges_and_flat_regions():
    """A subdivided cube: flat faces carry exactly zero curvature and the edges pi/2, with no
    NaN from nearly flat dihedral angles (jitter of 1e-13 out of plane)."""
    import trimesh

    tm = trimesh.creation.box(extents=(2, 2, 2)).subdivide().subdivide()
    rng = np.random.default_rng(1)
    m = helfrich.Mesh(tm.vertices + 1e-13 * rng.standard_normal(tm.vertices.shape), tm.faces)
    st = helfrich.curvature_state(m)
    assert np.all(np.isfinite(st.theta)) and np.all(np.isfinite(st.kappa))
    flat = np.abs(st.theta) < 1e-6
    assert flat.sum() > 0.8 * flat.size
    assert 0.5 * np.sum(st.theta * st.lengths) == pytest.approx(3 * np.pi * 2.0, rel=1e-9)  # Steiner, exact


@pytest.mark.parametrize("c", [1e-3, 1e6])
def test_penalties_too_soft_or_too_stiff(c):
    """Soft penalties miss the target, stiff ones make the problem ill-conditioned; either way
    the run ends with an honest status, finite numbers and no inverted triangles."""
    start = helfrich.ellipsoid(1, 1, 1.6, resolution=2)
    r = helfrich.relax(start, reduced_volume=0.9, constraints="penalty", c_A=c, c_V=c, max_iter=400)
    assert r.status in ("converged", "max_iterations", "line_search_failed")
    assert np.isfinite(r.e) and np.all(np.isfinite(r.mesh.vertices))
    n = helfrich.geometry.face_normals(r.mesh.vertices, r.mesh.faces)
    c0 = r.mesh.vertices[r.mesh.faces].mean(axis=1) - r.mesh.vertices.mean(axis=0)
    assert np.mean(np.einsum("ij,ij->i", n, c0) > 0) > 0.99  # still outward, not folded
    if c == 1e-3:
        assert abs(r.reduced_volume - 0.9) > 1e-3  # a too-soft penalty does not hold the target


def test_far_from_equilibrium_cube_start():
    r = helfrich.relax(box_start((1, 1, 1), 3))
    assert r.status == "converged" and not r.warnings
    # v = 0.7236: between Seifert's prolate values at 0.70 (1.646) and 0.75 (1.504)
    assert 1.50 < r.e < 1.65 and abs(r.reduced_volume - 0.7236) < 1e-3


# --- relaxation: far-from-equilibrium starts, large steps, necks ------------------------------


def assert_sane(r):
    """No NaN, no folded or inverted triangles, no self-crossing, and W never increased between
    two accepted iterations at the constraint targets (the accepting line search), except by
    the documented tangential redistribution (compared with the energy just before it)."""
    from helfrich.geometry import dihedral_angles
    from helfrich.intersections import self_intersections

    assert np.isfinite(r.e) and np.all(np.isfinite(r.mesh.vertices))
    theta = dihedral_angles(r.mesh.vertices, r.mesh.topology)
    assert np.degrees(np.abs(theta).max()) < 120.0  # a fold shows as a dihedral angle near 180
    assert r.quality["min_angle_deg"] > 1.0 and r.mesh.volume > 0
    assert self_intersections(r.mesh).shape[0] == 0
    assert energy_monotone(r.history)


@pytest.mark.slow
def test_elongated_box_start_reaches_a_branch():
    """A subdivided 1 x 1 x 3 box (1538 vertices, v = 0.609) used to stall in a creased local
    minimum (e = 3.85, angles collapsing to 0): every tangential redistribution was refused,
    because its fold test compared faces with the collapsed ones. It now relaxes to the
    discocyte, the lower branch at this v: Seifert's oblate branch interpolated to v = 0.609,
    e = 1.934 (+-0.02 read-off; measured 1.926 at 1.5k vertices)."""
    r = helfrich.relax(box_start((1, 1, 3), 4))
    assert r.status == "converged" and not r.warnings and "restarted" not in r.message
    assert abs(r.reduced_volume - 0.6091) < 1e-3 and abs(r.e - 1.934) < 0.03
    assert abs(r.e_check / r.e - 1) < 5e-3
    assert_sane(r)


@pytest.mark.slow
def test_stalled_creased_start_restarts_from_a_smooth_stand_in(monkeypatch):
    """The fallback for a run that stalls on a creased input: one restart from the input
    projected onto its moment ellipsoid, reported in the message. Forced here by declaring
    every ftol stop a stall (natural stalls were cured by the redistribution fix)."""
    import helfrich.optimize as opt

    monkeypatch.setattr(opt, "STALL_GNORM", 0.0)
    monkeypatch.setattr(opt, "STALL_ANGLE_DEG", 180.0)
    r = helfrich.relax(box_start((1, 1, 3), 3), gtol=1e-12)
    assert "restarted from the input projected onto its moment ellipsoid" in r.message
    assert r.status == "stalled"  # the restarted run stops the same way, and is not restarted again
    assert r.message.count("restarted") == 1
    assert_sane(r)


def test_restart_that_cannot_be_built_keeps_the_first_result(monkeypatch):
    """A start whose smooth stand-in is not a valid mesh (a self-intersecting start folds under
    the projection: 'inconsistent orientation') used to reach the user as that internal error."""
    import helfrich.optimize as opt

    monkeypatch.setattr(opt, "STALL_GNORM", 0.0)
    monkeypatch.setattr(opt, "STALL_ANGLE_DEG", 180.0)

    def folded(mesh):
        raise helfrich.MeshError("12 edge(s) have inconsistent orientation")

    monkeypatch.setattr(opt, "onto_moment_ellipsoid", folded)
    # the stall the restart needs, as soon as the energy changes by less than 1e-3 over 10
    # iterations: where this coarse box goes after that depends on rounding (measured: budded, or
    # collapsed triangles and a failed line search)
    r = helfrich.relax(box_start((1, 1, 3), 2), gtol=1e-12, ftol=1e-3)
    assert r.status == "stalled" and "no restart: a smooth stand-in of the input could not be built" in r.message
    assert r.restarted_from is None and np.all(np.isfinite(r.mesh.vertices))


def test_moment_ellipsoid_projection():
    """Star-shaped input: vertices land on an ellipsoid whose axes have the ratios of the
    surface's second moments, connectivity kept; a non-star-shaped input is left alone. For the
    1 x 1 x 3 box surface (area 14): int z^2 = 13.5, int x^2 = 13/6, so the axis ratio is
    sqrt(13.5 / (13/6)) = 2.496 (vertex-area quadrature: within 0.05)."""
    from helfrich.remesh import onto_moment_ellipsoid

    box = box_start((1, 1, 3), 3)
    e, ok = onto_moment_ellipsoid(box)
    assert ok and np.array_equal(e.faces, box.faces)
    ext = e.vertices.max(axis=0) - e.vertices.min(axis=0)
    assert abs(ext[2] / ext[0] - 2.496) < 0.05 and abs(ext[0] / ext[1] - 1) < 1e-6
    X = e.vertices - e.vertices.mean(axis=0)
    a = ext / 2
    assert np.allclose(np.sum((X / a) ** 2, axis=1), 1.0, atol=1e-2)
    m = helfrich.icosphere(3)
    X = m.vertices.copy()
    top = X[:, 2] > 0.2
    X[top, 2] = 0.4 - X[top, 2]  # invaginated: not star-shaped from its centroid
    same, ok = onto_moment_ellipsoid(helfrich.Mesh(X, m.faces))
    assert not ok and np.array_equal(same.vertices, X)


@pytest.mark.slow
@pytest.mark.parametrize("optimizer", ["lbfgs", "gradient"])
def test_too_large_initial_steps_are_cut_back(optimizer):
    """First step and cap 20 mean edge lengths (100x and 67x the defaults). Before the line
    search rejected trials the retraction could not bring back onto the constraints, L-BFGS
    accepted such a step and ended 'mesh_degenerate' after 7 iterations; now both optimizers
    reach the default run's energy."""
    start = helfrich.ellipsoid(1, 1, 1.6, resolution=3)
    ref = helfrich.relax(start, reduced_volume=0.8, optimizer=optimizer)
    r = helfrich.relax(start, reduced_volume=0.8, optimizer=optimizer, initial_step=20, max_step=20)
    assert r.status == "converged" and abs(r.reduced_volume - 0.8) < 1e-8
    assert abs(r.e / ref.e - 1) < 1e-3
    assert_sane(r)


def test_step_parameters_are_checked():
    m = helfrich.icosphere(1)
    for bad in (0, -1.0, float("nan"), "big"):
        with pytest.raises(ValueError, match="max_step must be a positive number"):
            helfrich.relax(m, max_step=bad)
    with pytest.raises(ValueError, match="initial_step"):
        helfrich.relax(m, initial_step=0.0)


@pytest.mark.slow
def test_long_run_into_a_stomatocyte_neck():
    """An invaginated start (top cap mirrored inwards) relaxed for up to 3000
    iterations at v = 0.55: the neck narrows for hundreds of iterations; the run must stay
    embedded and honest, and end on the stomatocyte level (~1.98, below the oblate 2.089)."""
    r = helfrich.relax(invaginated_start(3), reduced_volume=0.55, max_iter=3000)
    assert r.status in ("converged", "max_iterations")
    assert r.e < 2.089 and abs(r.e / 1.98 - 1) < 0.02
    assert_sane(r)


def test_redistribution_backs_off_where_the_full_one_would_turn_faces():
    """While the invaginated start's neck narrows, three full-rate sweeps of the tangential
    redistribution turn some face more than 60 degrees away from the surface, and were refused
    every time from iteration 245 on: the triangles then collapsed (smallest angle 0.01 degrees
    by 285, a stall at 483). The gentler rates and the flips alone are tried in turn, so the
    redistributions keep coming and the triangles stay open (measured 2026-12-20: a smallest
    angle of 19 degrees after 3000 iterations). The budget runs 25 iterations past the third
    redistribution after 240 (at 300): none is scheduled in a budget's last 25 iterations."""
    r = helfrich.relax(invaginated_start(3), reduced_volume=0.55, max_iter=325)
    late = [h for h in r.history if h["iteration"] > 240]
    assert sum(h["energy_before_redistribution"] is not None for h in late) >= 3
    assert min(h["min_angle_deg"] for h in late if h.get("min_angle_deg") is not None) > 5.0
    assert_sane(r)


def test_default_runs_are_monotone_and_sane():
    for start, v in ((helfrich.ellipsoid(1, 1, 2.0, resolution=3), 0.8),
                     (helfrich.generators.branch_start("oblate", 0.6, 3), 0.6)):
        assert_sane(helfrich.relax(start, reduced_volume=v))


def test_energy_monotone_reads_the_history_right():
    rec = lambda W, at=True, before=None: {"energy": W, "at_target": at, "energy_before_redistribution": before}
    assert energy_monotone([rec(3.0), rec(2.0), rec(2.5, before=1.9), rec(2.4)])  # redistribution raised W
    assert not energy_monotone([rec(3.0), rec(3.1)])
    assert not energy_monotone([rec(3.0), rec(2.9, before=3.2)])  # the step itself rose
    assert energy_monotone([rec(3.0, at=False), rec(3.5)])  # the homotopy may raise W


def test_fairing_rounds_creases_off_at_fixed_area():
    """The restart's fallback for non-star-shaped creased inputs: a box's 90-degree edges come
    down to at most 30 degrees within the 3 rounds, the area is restored exactly by the
    rescaling, the connectivity is kept; a smooth input is returned untouched (0 rounds)."""
    from helfrich.remesh import fair, max_dihedral_deg

    box = box_start((1, 1, 3), 3)
    assert max_dihedral_deg(box) == pytest.approx(90.0, abs=1e-6)
    f, rounds = fair(box, max_dihedral=30.0)
    assert 1 <= rounds <= 3 and max_dihedral_deg(f) <= 30.0
    assert f.area == pytest.approx(box.area, rel=1e-12) and np.array_equal(f.faces, box.faces)
    s = helfrich.icosphere(3)
    same, rounds = fair(s)
    assert rounds == 0 and same is s
