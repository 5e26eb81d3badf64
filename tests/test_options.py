"""RelaxOptions: validated once, serialisable, the one way a run is configured."""

import json

import pytest

import helfrich
from helfrich.options import FIELDS, RelaxOptions


def test_round_trip_through_json(tmp_path):
    opts = RelaxOptions(H0=0.4, reduced_volume=0.75, method="regularized", smoothing=0.2, optimizer="gradient",
                        max_iter=7, normal_motion=False)
    assert RelaxOptions.from_dict(json.loads(json.dumps(opts.to_dict()))) == opts
    summary = tmp_path / "run.json"
    summary.write_text(json.dumps({"status": "converged", "options": opts.to_dict()}))
    assert RelaxOptions.from_json(summary) == opts  # a run summary
    bare = tmp_path / "opts.json"
    bare.write_text(json.dumps({"gtol": 1e-6}))
    assert RelaxOptions.from_json(bare) == RelaxOptions(gtol=1e-6)  # a bare options object
    assert set(opts.to_dict()) == set(FIELDS)


@pytest.mark.parametrize("changes, message", [
    ({"kappa_b": 0}, r"kappa_b \(bending modulus\) must be > 0"),
    ({"method": "voronoi"}, "unknown curvature method 'voronoi'"),
    ({"smoothing": -1.0}, "smoothing must be > 0"),
    ({"memory": 0}, "memory must be an integer >= 1"),
    ({"max_iter": -3}, "max_iter must be an integer >= 0"),
    ({"normal_motion": "yes"}, "normal_motion must be true or false"),
    ({"volume_rate": 0.7}, r"volume_rate must be in \(0, 0.5\]"),
    ({"area": 1.0, "area_fraction": 0.5}, "give area or area_fraction, not both"),
    ({"constraints": "soft"}, "unknown constraints 'soft'"),
    ({"constraints": "penalty"}, "needs c_A > 0"),
    ({"max_step": float("inf")}, "max_step must be a positive number of mean edge lengths"),
    ({"gtol": True}, "gtol must be a number"),
])
def test_bad_values_name_the_option(changes, message):
    with pytest.raises(ValueError, match=message):
        RelaxOptions(**changes)


def test_replace_validates_and_suggests():
    opts = RelaxOptions()
    assert opts.replace(max_iter=5).max_iter == 5 and opts.max_iter == 2000  # a copy: frozen
    with pytest.raises(ValueError, match=r"unknown relax option 'gtoll' \(did you mean 'gtol'\?\)"):
        opts.replace(gtoll=1.0)
    with pytest.raises(ValueError, match="reduced_volume must be in"):
        opts.replace(reduced_volume=2.0)


def test_targets_and_with_targets():
    m = helfrich.icosphere(2, radius=2.0)
    opts = RelaxOptions(area_fraction=1.5, reduced_volume=0.8)
    t = opts.targets(m)
    assert t.area == pytest.approx(1.5 * m.area) and t.reduced_volume == pytest.approx(0.8)
    fixed = opts.with_targets(t)
    assert fixed.area == t.area and fixed.reduced_volume is None and fixed.targets(helfrich.icosphere(1)) == t


def test_relax_accepts_options_and_changes_alike():
    start = helfrich.ellipsoid(1, 1, 1.6, resolution=1)
    a = helfrich.relax(start, RelaxOptions(reduced_volume=0.9, max_iter=15))
    b = helfrich.relax(start, reduced_volume=0.9, max_iter=15)
    c = helfrich.relax(start, {"reduced_volume": 0.9}, max_iter=15)
    assert a.e == b.e == c.e and a.options == b.options == c.options


def test_the_default_optimizer_follows_the_mesh():
    """optimizer=None: Newton on an adaptive mesh, L-BFGS on a fixed one; a named optimizer is
    kept either way, and switching adaptive on a default copy switches the optimizer too (the
    field stays None, so to_dict and a run summary repeat the same choice)."""
    fixed = RelaxOptions()
    assert fixed.optimizer is None and fixed.resolved_optimizer == "lbfgs"
    adaptive = fixed.replace(adaptive=True)
    assert adaptive.resolved_optimizer == "newton"
    assert adaptive.replace(adaptive=False).resolved_optimizer == "lbfgs"
    assert RelaxOptions(adaptive=True, optimizer="lbfgs").resolved_optimizer == "lbfgs"
    assert RelaxOptions(optimizer="newton").resolved_optimizer == "newton"
    assert RelaxOptions.from_dict(adaptive.to_dict()) == adaptive and adaptive.to_dict()["optimizer"] is None
    with pytest.raises(ValueError, match="unknown optimizer 'bfgs'; choose one of lbfgs, gradient, newton"):
        RelaxOptions(optimizer="bfgs")


def test_a_checkpoint_that_names_the_default_optimizer_resumes_under_the_default(tmp_path):
    """A checkpoint whose options spell the optimizer out (as before the adaptive default, when
    the field held "lbfgs") resumes under optimizer=None when that resolves to the same one; a
    different one is still a change of options."""
    from helfrich.optimize import CheckpointError

    start = helfrich.ellipsoid(1, 1, 1.6, resolution=1)
    ck = tmp_path / "run.npz"
    helfrich.relax(start, reduced_volume=0.9, max_iter=3, optimizer="lbfgs", checkpoint=ck, stability=False)
    r = helfrich.relax(start, reduced_volume=0.9, max_iter=6, resume=ck, stability=False)
    assert r.iterations == 3 + 6 and not any("changed options" in w for w in r.warnings)  # max_iter more
    with pytest.raises(CheckpointError, match=r"optimizer 'lbfgs' -> 'newton'"):
        helfrich.relax(start, reduced_volume=0.9, max_iter=6, resume=ck, optimizer="newton", stability=False)
