import json
import math

import numpy as np
import pytest

import helfrich
from helfrich.cli import main
from helfrich.curvature import STATE_RTOL

from conftest import regular_tetrahedron, spike


def test_evaluate_file(tmp_path, capsys):
    src = helfrich.write(tmp_path / "ell.ply", helfrich.ellipsoid(1, 1.5, 0.8, resolution=5))
    before = src.read_bytes()
    out, summ = tmp_path / "o" / "ell.vtu", tmp_path / "o" / "s.json"
    code = main([str(src), "--max-iter", "0", "-o", str(out), "--summary", str(summ), "--H0", "0.2", "--kappa-b", "2"])
    assert code == 0
    s = json.loads(summ.read_text())
    for key in ("status", "energy", "e", "area", "volume", "reduced_volume", "iterations", "wall_time_s", "kappa_b", "H0"):
        assert key in s
    assert s["status"] == "evaluated" and s["iterations"] == 0 and s["kappa_b"] == 2.0 and s["H0"] == 0.2
    ref = helfrich.energy(helfrich.read(src), kappa_b=2.0, H0=0.2)
    assert s["energy"] == pytest.approx(ref.bending, rel=1e-12)
    assert s["e"] == pytest.approx(ref.bending / (16 * math.pi), rel=1e-12)
    assert s["input"]["sha256"] and len(s["input"]["sha256"]) == 64
    back = helfrich.read(out)
    np.testing.assert_allclose(back.point_data["H"], helfrich.mean_curvature(back, rtol=STATE_RTOL), rtol=1e-12)  # the evaluation's state
    assert src.read_bytes() == before
    assert "e = " in capsys.readouterr().out


def test_fit_curvature_point_data(tmp_path, capsys):
    """--fit-curvature writes the fitted fields beside H; they equal helfrich.fit_curvature on the
    file's mesh, and the summary says which degree was used and where it fell back. A spike's
    patches are not height functions: the warning reaches the summary and stderr."""
    src = helfrich.write(tmp_path / "ell.ply", helfrich.irregular_ellipsoid(1, 1.5, 0.8, 3, seed=4))
    out = tmp_path / "ell.vtu"
    assert main([str(src), "--max-iter", "0", "-o", str(out), "--fit-curvature", "-q"]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    back = helfrich.read(out)
    fit = helfrich.fit_curvature(back)
    for name, ref in (("H_fit", fit.mean), ("K_fit", fit.gaussian), ("k1_fit", fit.k1), ("direction2_fit", fit.direction2)):
        np.testing.assert_allclose(back.point_data[name], ref, rtol=1e-12, atol=1e-14)
    assert s["fitted_curvature"]["degree"] == 4 and s["fitted_curvature"]["unresolved_vertices"] == 0
    assert s["fitted_curvature"]["H_fit"]["max"] == pytest.approx(fit.mean.max(), rel=1e-12)
    coarse = helfrich.write(tmp_path / "spike.ply", spike())  # its 1-ring and its neighbours' are not height functions
    assert main([str(coarse), "--max-iter", "0", "-o", str(tmp_path / "spike.vtu"), "--fit-curvature", "2", "-q"]) == 0
    s = json.loads((tmp_path / "spike.json").read_text())
    assert s["fitted_curvature"]["degree"] == 2 and s["fitted_curvature"]["unresolved_vertices"] == 6
    assert any("too coarse there for a local fit" in w for w in s["warnings"])
    assert "too coarse there for a local fit" in capsys.readouterr().err
    assert "fitted_curvature" in s and json.loads(out.with_suffix(".json").read_text())["warnings"] == []
    tet = helfrich.write(tmp_path / "tet.ply", regular_tetrahedron())
    assert main([str(tet), "--max-iter", "0", "-o", str(tmp_path / "tet.vtu"), "--fit-curvature", "-q"]) == 0
    s = json.loads((tmp_path / "tet.json").read_text())  # too coarse to fit: said, and the rest is written
    assert "cannot be fitted even by a quadric" in s["fitted_curvature"]["error"]
    assert any(w.startswith("no fitted curvature") for w in s["warnings"]) and "H" in helfrich.read(tmp_path / "tet.vtu").point_data
    relaxed = tmp_path / "relaxed.vtu"  # after a relaxation: fitted on the relaxed mesh
    assert main(["--generate", "icosphere", "--resolution", "3", "--reduced-volume", "0.95", "--max-iter", "3",
                 "--no-stability", "-o", str(relaxed), "--fit-curvature", "3", "-q"]) in (0, 1)
    s, back = json.loads(relaxed.with_suffix(".json").read_text()), helfrich.read(relaxed)
    assert s["fitted_curvature"]["degree"] == 3
    assert "polished_from" in s and s["polished_from"] is None  # a fixed mesh never polishes
    assert "drift_control_from" in s and s["drift_control_from"] is None  # drift control is for adaptive runs
    np.testing.assert_allclose(back.point_data["H_fit"], helfrich.fit_curvature(back, 3).mean, rtol=1e-12)


def test_generate(tmp_path):
    out = tmp_path / "t.vtu"
    assert main(["--generate", "torus", "--radii", "3,1", "--resolution", "24", "--max-iter", "0", "-o", str(out), "-q"]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["e"] == pytest.approx(31.4048888984 / (4 * math.pi), rel=3e-3)
    assert s["input"]["generate"] == "torus"


def test_generate_stomatocyte_adaptive(tmp_path):
    """--generate stomatocyte builds the cup at the requested v; --adaptive remeshes it before the
    first step (more vertices than the start's ~2500 at resolution 4)."""
    out = tmp_path / "cup.vtu"
    argv = ["--generate", "stomatocyte", "--reduced-volume", "0.6", "--adaptive", "--max-vertices", "6000",
            "--max-iter", "2", "--no-stability", "-o", str(out), "-q"]
    assert main(argv) in (0, 1)
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["input"]["generate"] == "stomatocyte" and s["options"]["adaptive"] is True
    assert s["reduced_volume"] == pytest.approx(0.6, abs=0.01)
    assert 2600 < helfrich.read(out).n_vertices <= 1.3 * 6000


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--generate", "icosphere", "--kappa-b", "-1"], "kappa_b (bending modulus) must be > 0"),
        ([], "no input: give a mesh file or --generate"),
        (["missing.vtu"], "no such file"),
        (["--generate", "torus", "--radii", "1,3"], "0 < r < R"),
        (["--generate", "icosphere", "--max-step", "0"], "--max-step must be a positive number of mean edge lengths"),
    ],
)
def test_errors_are_one_line(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("helfrich-relax: error: ") and message in err and "\n" not in err


def test_bad_option_values_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--generate", "icosphere", "--H0", "nan"])
    assert exc.value.code == 2
    assert "expected a finite number" in capsys.readouterr().err


def test_mesh_error_from_file(tmp_path, capsys):
    import meshio

    ico = helfrich.icosphere(1)
    meshio.write(tmp_path / "open.vtu", meshio.Mesh(ico.vertices, [("triangle", ico.faces[2:])]))
    assert main([str(tmp_path / "open.vtu"), "-o", str(tmp_path / "x.vtu")]) == 2
    assert "mesh is open: " in capsys.readouterr().err
    assert not (tmp_path / "x.vtu").exists()


def test_help_documents_conventions(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for needle in ("H = (k1+k2)/2", "kappa_b", "--H0", "1/length", "reduced volume", "Exit codes"):
        assert needle in text


def test_relax_writes_everything(tmp_path, capsys):
    src = helfrich.write(tmp_path / "start.vtu", helfrich.ellipsoid(1, 1, 2.0, resolution=2))
    before = src.read_bytes()
    out = tmp_path / "res" / "prolate.vtu"
    code = main([str(src), "--reduced-volume", "0.8", "-o", str(out), "--series", str(tmp_path / "series"),
                 "--series-every", "5", "--progress", "5"])
    assert code == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["status"] == "converged" and s["iterations"] > 0
    assert s["reduced_volume"] == pytest.approx(0.8, rel=1e-6)
    assert s["targets"]["reduced_volume"] == pytest.approx(0.8)
    assert s["parameters"]["reduced_volume"] == 0.8 and s["method"] == "lumped"
    assert s["e"] == pytest.approx(1.387, rel=0.02)
    lines = out.with_suffix(".history.jsonl").read_text().splitlines()
    assert len(lines) == s["iterations"] and json.loads(lines[-1])["iteration"] == s["iterations"]
    assert s["options"]["reduced_volume"] == 0.8 and s["H_estimator"] == "lumped"
    m = helfrich.read(out)
    for key in ("H", "H_minus_H0", "displacement", "vertex_area", "lowest_mode"):
        assert key in m.point_data
    # the second-order check of the converged prolate: stable, and its lowest mode is in the mesh
    assert s["stability"]["checked"] is True and s["stability"]["n_negative"] == 0
    assert len(s["stability"]["lowest"]) == 6 and s["stability"]["lowest"][0] > 0
    assert m.point_data["lowest_mode"].shape == (m.n_vertices, 3)
    assert "sigma" not in m.point_data  # the adjoint is a developer's diagnostic, not a user field
    # the stored H is the estimator the summary names, of the stored mesh
    np.testing.assert_allclose(m.point_data["H"], helfrich.mean_curvature(m, "lumped"), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m.point_data["displacement"], m.vertices - helfrich.read(src).vertices, atol=1e-12)
    assert (tmp_path / "series" / "series.pvd").exists() and list((tmp_path / "series").glob("frame_*.vtu"))
    assert src.read_bytes() == before
    text = capsys.readouterr().out
    assert "it     5" in text and "converged" in text
    assert "stability: stable, lowest eigenvalues" in text


def test_max_iterations_then_resume(tmp_path, capsys):
    out = tmp_path / "p.vtu"
    base = ["--generate", "ellipsoid", "--axes", "1,1,2", "--resolution", "2", "--reduced-volume", "0.8", "-o", str(out), "-q"]
    assert main(base + ["--max-iter", "10"]) == 1
    err = capsys.readouterr().err
    assert "max_iterations" in err and "--resume" in err and err.count("\n") == 1
    assert main(base + ["--resume", str(out.with_suffix(".checkpoint.npz"))]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["status"] == "converged" and s["iterations"] > 10


@pytest.mark.parametrize("argv, message", [
    (["--reduced-volume", "1.3"], "--reduced-volume must be in (0, 1]"),
    (["--area", "1.0", "--volume", "5.0"], "no closed surface of area 1 encloses volume 5"),
    (["--constraints", "penalty"], "needs c_A > 0"),
])
def test_relax_option_errors(argv, message, tmp_path, capsys):
    assert main(["--generate", "icosphere", "--resolution", "1", "-o", str(tmp_path / "x.vtu")] + argv) == 2
    assert message in capsys.readouterr().err


def test_refine_with_accuracy(tmp_path, capsys):
    out = tmp_path / "c2f.vtu"
    code = main(["--generate", "ellipsoid", "--axes", "1,1,2", "--resolution", "1", "--reduced-volume", "0.8",
                 "--refine", "4", "--accuracy", "1e-3", "-o", str(out)])
    assert code == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["levels"][-1]["error_estimate"] < 1e-3 and s["n_vertices"] == s["levels"][-1]["vertices"]
    printed = capsys.readouterr().out
    assert "level 1:" in printed and "(lbfgs)" in printed and "(newton)" in printed  # the levels' optimizers
    assert [x["optimizer"] for x in s["levels"]] == ["lbfgs"] + ["newton"] * (len(s["levels"]) - 1)
    assert helfrich.read(out).n_vertices == s["n_vertices"]


def test_config_repeats_a_run_from_its_summary(tmp_path):
    """A summary fed back with --config repeats the run (its input and options); flags given
    next to it override the stored options, and a bad config is one line, exit 2."""
    first = tmp_path / "a.vtu"
    assert main(["--generate", "ellipsoid", "--axes", "1,1,1.6", "--resolution", "2", "--reduced-volume", "0.9",
                 "--gtol", "1e-5", "-o", str(first), "-q"]) == 0
    a = json.loads(first.with_suffix(".json").read_text())
    again = tmp_path / "b.vtu"
    assert main(["--config", str(first.with_suffix(".json")), "-o", str(again), "-q"]) == 0
    b = json.loads(again.with_suffix(".json").read_text())
    assert b["options"] == a["options"] and b["input"]["generate"] == "ellipsoid"
    assert b["e"] == a["e"] and b["iterations"] == a["iterations"]  # deterministic: the same run
    other = tmp_path / "c.vtu"
    assert main(["--config", str(first.with_suffix(".json")), "--reduced-volume", "0.85", "-o", str(other), "-q"]) == 0
    c = json.loads(other.with_suffix(".json").read_text())
    assert c["options"]["reduced_volume"] == 0.85 and c["options"]["gtol"] == 1e-5
    assert c["reduced_volume"] == pytest.approx(0.85, rel=1e-8)


@pytest.mark.parametrize("content, message", [
    ('{"optimiser": "lbfgs"}', "unknown relax option 'optimiser' (did you mean 'optimizer'?)"),
    ('{"gtol": -1}', "gtol must be >= 0"),
    ("not json", "is not readable JSON"),
])
def test_bad_config_is_one_line(content, message, tmp_path, capsys):
    cfg = tmp_path / "run.json"
    cfg.write_text(content)
    assert main(["--generate", "icosphere", "--config", str(cfg), "-o", str(tmp_path / "x.vtu")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("helfrich-relax: error: ") and message in err and "\n" not in err


def test_every_relax_option_has_a_flag():
    """--config and the flags share one mapping, derived from RelaxOptions' fields: a new option
    without its flag would break every run, so it must fail here first."""
    from helfrich.cli.relax import OPTION_FLAGS, build_parser
    from helfrich.options import FIELDS

    args = build_parser().parse_args([])
    assert sorted(OPTION_FLAGS.values()) == sorted(FIELDS)
    assert all(hasattr(args, dest) for dest in OPTION_FLAGS)


def test_saddle_exits_1_without_escaping(tmp_path, capsys):
    """The dumbbell at H0 = 2, v = 0.75 (642 vertices) converges to a saddle: with escaping off the
    status is 'saddle', exit 1, and the summary carries the negative eigenvalue."""
    out = tmp_path / "dumbbell.vtu"
    code = main(["--generate", "ellipsoid", "--axes", "1,1,1.6", "--resolution", "3", "--reduced-volume", "0.75",
                 "--H0", "2", "--no-escape-saddles", "-o", str(out), "-q"])
    assert code == 1
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["status"] == "saddle" and s["stability"]["checked"] and s["stability"]["n_negative"] >= 1
    assert s["stability"]["lowest"][0] < 0
    assert "saddle" in capsys.readouterr().err


def test_no_stability_flag(tmp_path):
    out = tmp_path / "p.vtu"
    assert main(["--generate", "ellipsoid", "--axes", "1,1,2", "--resolution", "2", "--reduced-volume", "0.8",
                 "--no-stability", "-o", str(out), "-q"]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["stability"]["checked"] is False and "not requested" in s["stability"]["reason"]
    assert "lowest_mode" not in helfrich.read(out).point_data
