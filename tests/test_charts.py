import json

import pytest

from helfrich import charts, studies
from helfrich.cli import chart as chart_cli


def png_size(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path).shape[:2]


def test_convergence_study_and_chart(tmp_path):
    rows = studies.convergence_study("sphere", irregular=True, methods=("regularized", "lumped"), sizes=(642, 2562))
    assert len(rows) == 4 and {r["method"] for r in rows} == {"regularized", "lumped"}
    reg = sorted((r["h"], abs(r["rel_error"])) for r in rows if r["method"] == "regularized")
    assert reg[0][1] < reg[1][1]  # finer mesh, smaller error
    p = charts.convergence_chart(rows, tmp_path / "c.png")
    assert png_size(p)[1] > 600
    assert png_size(charts.pareto_chart(rows, tmp_path / "p.png"))[1] > 600
    with pytest.raises(ValueError, match="family must be one of"):
        studies.convergence_study("cube")


def test_phase_diagram_points_follow_seifert(tmp_path):
    from helfrich.reference_data import SEIFERT_OBLATE, SEIFERT_PROLATE

    pts = studies.phase_diagram_points(volumes=(0.8,), resolution=3)
    e = {b: e for _, e, b, _ in pts}
    assert abs(e["prolate"] / SEIFERT_PROLATE[0.8] - 1) < 0.015 and abs(e["oblate"] / SEIFERT_OBLATE[0.8] - 1) < 0.015
    # the oblate stationary shape at v = 0.8 is a saddle (a pair of negative eigenvalues, -2.53 and
    # -2.52 kappa_b / R0^4 at 642 vertices: its unstable mode is not axisymmetric); the prolate is stable
    assert {b: u for _, _, b, u in pts} == {"prolate": False, "oblate": True}
    assert png_size(charts.phase_diagram_chart(pts, tmp_path / "ph.png"))[1] > 600


@pytest.mark.parametrize("argv", [["convergence", "--family", "torus", "--max-vertices", "2600"],
                                  ["pareto", "--structured", "--max-vertices", "2600"],
                                  ["phase", "--volumes", "0.9", "--resolution", "2"]])
def test_chart_cli(argv, tmp_path, capsys):
    out = tmp_path / "x.png"
    assert chart_cli.main(argv + ["-o", str(out)]) == 0
    assert out.exists() and "wrote" in capsys.readouterr().out


def test_history_cli(tmp_path):
    from helfrich.cli.relax import main

    run = tmp_path / "r.vtu"
    assert main(["--generate", "ellipsoid", "--axes", "1,1,1.6", "--resolution", "2", "--reduced-volume", "0.9",
                 "-o", str(run), "-q"]) == 0
    hist = run.with_suffix(".history.jsonl")
    assert json.loads(hist.read_text().splitlines()[0])["iteration"] == 1
    assert chart_cli.main(["history", str(hist), "-o", str(tmp_path / "h.png")]) == 0
    assert chart_cli.main(["history", str(tmp_path / "missing.jsonl"), "-o", str(tmp_path / "m.png")]) == 2


@pytest.mark.slow
def test_relaxation_study(tmp_path):
    rows = studies.relaxation_study(resolutions=(2, 3), reference_resolution=3, max_iter=400)
    assert {r["method"] for r in rows} == {"lbfgs", "gradient", "lbfgs coarse-to-fine"}
    lb = {r["n_vertices"]: r for r in rows if r["method"] == "lbfgs"}
    assert abs(lb[642]["rel_error"]) < abs(lb[162]["rel_error"]) < 0.01
    assert chart_cli.main(["relax-pareto", "--max-resolution", "2", "-o", str(tmp_path / "rp.png")]) == 0


def test_faceted_results_are_drawn_apart_from_their_branch():
    """A faceted result is no point of the branch its shape was classified as: the branch series
    holds only the smooth results, the faceted one is its own series of crosses."""
    plt = pytest.importorskip("matplotlib.pyplot")
    fig, ax = plt.subplots()
    try:
        charts._plot_points(ax, [(0.9, 1.19, "prolate", False, False), (0.95, 1.064, "prolate", False, True),
                                 (0.8, 1.39, "prolate", False)], {"prolate": "o"}, {})
        series = {line.get_label(): line for line in ax.lines}
        assert set(series) == {"helfrich prolate", charts.FACETED_LABEL}
        assert list(series["helfrich prolate"].get_xdata()) == [0.9, 0.8]
        assert list(series[charts.FACETED_LABEL].get_xdata()) == [0.95]
        assert series[charts.FACETED_LABEL].get_marker() == "x"
    finally:
        plt.close(fig)
