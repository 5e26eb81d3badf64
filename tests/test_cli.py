import json
import math

import numpy as np
import pytest

import helfrich
from helfrich.cli import main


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
    np.testing.assert_allclose(back.point_data["H"], helfrich.mean_curvature(back), rtol=1e-12)
    assert src.read_bytes() == before
    assert "e = " in capsys.readouterr().out


def test_generate(tmp_path):
    out = tmp_path / "t.vtu"
    assert main(["--generate", "torus", "--radii", "3,1", "--resolution", "24", "--max-iter", "0", "-o", str(out), "-q"]) == 0
    s = json.loads(out.with_suffix(".json").read_text())
    assert s["e"] == pytest.approx(31.4048888984 / (4 * math.pi), rel=3e-3)
    assert s["input"]["generate"] == "torus"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--generate", "icosphere", "--kappa-b", "-1"], "kappa_b (bending modulus) must be > 0"),
        ([], "no input: give a mesh file or --generate"),
        (["missing.vtu"], "no such file"),
        (["--generate", "torus", "--radii", "1,3"], "0 < r < R"),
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
