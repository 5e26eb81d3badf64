"""Off-screen rendering for real. .ci/run installs the GL libraries and the viz extra and sets
HELFRICH_REQUIRE_OPTIONAL, so there these tests must render; elsewhere they skip with the
install hint when pyvista or a GL stack is missing."""

from pathlib import Path

import numpy as np
import pytest

import helfrich
from helfrich import viz

from conftest import REQUIRE_OPTIONAL, need

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def backend():
    need("pyvista", "pyvista is not installed (pip install 'helfrich[viz]')")
    try:
        return viz.render_backend()
    except viz.RenderError as exc:
        if REQUIRE_OPTIONAL:
            raise
        pytest.skip(str(exc))


def read_png(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path)[..., :3]  # floats in [0, 1], alpha dropped


def reference_scene(path, size=(400, 300)):
    m = helfrich.ellipsoid(1, 1.5, 0.8, resolution=3)
    return viz.snapshot(m, path, scalars=m.vertices[:, 2], views=("top",), window_size=size, clim=[-0.8, 0.8])


def test_snapshot_is_not_blank(backend, tmp_path):
    m = helfrich.relax(helfrich.ellipsoid(1, 1, 0.35, resolution=3), reduced_volume=0.6).mesh
    p = viz.snapshot(m, tmp_path / "disc.png", views=("iso", "side"), show_edges=True, title="discocyte")
    img = read_png(p)
    assert img.shape[0] >= 768 and img.shape[1] >= 2 * 1024
    background = np.all(img > 0.98, axis=2)
    assert 0.05 < 1 - background.mean() < 0.9
    reds = (img[..., 0] > img[..., 2] + 0.2).mean()
    blues = (img[..., 2] > img[..., 0] + 0.2).mean()
    assert reds > 0.005 and blues > 0.002  # a signed field: dimple (H < 0) and rim (H > 0) both shown


def _coarse_rgb(a):
    """4x-downsampled colour image: robust to GL anti-aliasing, sensitive to which colour is where."""
    h, w = (a.shape[0] // 4) * 4, (a.shape[1] // 4) * 4
    return a[:h, :w].reshape(h // 4, 4, w // 4, 4, 3).mean(axis=(1, 3))


def _colour_difference(img, ref):
    """Mean absolute RGB difference of the 4x-downsampled images over the pixels either one
    covers (background excluded, so a wrong colour on the shape cannot hide in white)."""
    a, b = _coarse_rgb(img), _coarse_rgb(ref)
    fg = np.any(a < 0.98, axis=2) | np.any(b < 0.98, axis=2)
    return float(np.abs(a - b)[fg].mean())


COLOUR_TOLERANCE = 0.06  # measured 0.000 against the reference here; a reversed map gives 0.226, -H 0.216


def test_matches_reference_image(backend, tmp_path):
    """Colour, not grey levels: the RGB image on the shape and the silhouette. The same scene
    with the colour map reversed, or the field negated, must fail the colour metric (grey
    levels change by only ~0.013 under reversal, so a grey-level test cannot see it)."""
    img = read_png(reference_scene(tmp_path / "ref.png"))
    ref = read_png(DATA / "reference_ellipsoid_top.png")
    assert img.shape == ref.shape
    assert _colour_difference(img, ref) < COLOUR_TOLERANCE
    sil, sil_ref = np.any(img < 0.98, axis=2), np.any(ref < 0.98, axis=2)
    assert (sil & sil_ref).sum() / (sil | sil_ref).sum() > 0.95
    m = helfrich.ellipsoid(1, 1.5, 0.8, resolution=3)
    for scalars, cmap in ((m.vertices[:, 2], "coolwarm_r"), (-m.vertices[:, 2], "coolwarm")):
        wrong = read_png(viz.snapshot(m, tmp_path / "wrong.png", scalars=scalars, views=("top",),
                                      window_size=(400, 300), clim=[-0.8, 0.8], cmap=cmap))
        assert _colour_difference(wrong, ref) > 2 * COLOUR_TOLERANCE


def test_positive_mean_curvature_is_warm(backend, tmp_path):
    """The sign of H on screen: a fat torus (R = 1.5, r = 1) has H < 0 on its inner equator
    (exactly (R - 2r) / (2r (R - r)) = -0.5) and H > 0 outside. Seen along its axis, the ring
    around the hole must be blue and the outer ring red; a sign-flipped H swaps them."""
    m = helfrich.torus(1.5, 1.0, 32)
    img = read_png(viz.snapshot(m, tmp_path / "t.png", views=("top",), window_size=(600, 600)))
    fg = np.any(img < 0.98, axis=2)
    ys, xs = np.nonzero(fg)
    radius = (ys.max() - ys.min()) / 2  # the outer equator, R + r = 2.5 in mesh units (the colour
    cy, cx = ys.min() + radius, xs.min() + radius  # bar is to the right: use the top, bottom and left edges)
    yy, xx = np.indices(fg.shape)
    rho = np.hypot(yy - cy, xx - cx) / radius * 2.5
    red = img[..., 0] - img[..., 2]
    inner = fg & (rho > 0.5) & (rho < 0.65)  # just outside the hole (inner equator at 0.5)
    outer = fg & (rho > 2.0) & (rho < 2.4)
    assert inner.sum() > 100 and outer.sum() > 100
    # measured medians of red - blue: -0.14 inside, +0.40 outside
    assert np.median(red[inner]) < -0.07 and np.median(red[outer]) > 0.15


def test_cut_open_shows_the_inside_of_a_cup(backend, tmp_path):
    """A stomatocyte start seen from the side: closed, the outer sheet (H > 0, red) hides the
    invagination (H < 0, blue; measured 2 % of the shape's pixels); cut open, the inner sheet
    shows (measured 24 %)."""
    from helfrich.generators import stomatocyte

    m = stomatocyte(0.55)
    blue = {}
    for cut in (False, True):
        img = read_png(viz.snapshot(m, tmp_path / f"cup{cut}.png", views=("side",), window_size=(600, 600),
                                    cut_open=cut))
        fg = np.any(img < 0.98, axis=2)
        blue[cut] = ((img[..., 2] > img[..., 0] + 0.2) & fg).sum() / fg.sum()
    assert blue[False] < 0.06 and blue[True] > 0.15


def test_missing_pyvista_is_one_line(monkeypatch):
    import sys

    monkeypatch.setattr(viz, "_BACKEND", {})
    monkeypatch.setitem(sys.modules, "pyvista", None)  # what an install without the viz extra looks like
    with pytest.raises(viz.RenderError, match=r"snapshots need pyvista: pip install 'helfrich\[viz\]'"):
        viz.render_backend()


def test_render_error_names_the_packages(monkeypatch):
    need("pyvista", "pyvista is not installed")
    monkeypatch.setattr(viz, "_BACKEND", {})
    monkeypatch.setattr(viz, "_PROBE", "import sys; sys.exit(139)")  # what a missing GL stack does
    with pytest.raises(viz.RenderError, match="apt-get install libegl1 libgl1-mesa-dri"):
        viz.render_backend()


def test_snapshot_argument_errors(tmp_path):
    m = helfrich.icosphere(1)
    with pytest.raises(ValueError, match="PNG"):
        viz.snapshot(m, tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="unknown view"):
        viz.snapshot(m, tmp_path / "x.png", views=("front",))
    with pytest.raises(ValueError, match=r"shape \(42,\)"):
        viz.snapshot(m, tmp_path / "x.png", scalars=np.zeros(3))


def test_history_chart(tmp_path):
    from helfrich.charts import history_chart

    r = helfrich.relax(helfrich.ellipsoid(1, 1, 1.6, resolution=2), reduced_volume=0.9)
    p = history_chart(r.history, tmp_path / "h.png", title="prolate", e_reference=1.192)
    img = read_png(p)
    assert img.shape[1] > 1000 and (img < 0.9).mean() > 0.01
    with pytest.raises(ValueError, match="history is empty"):
        history_chart([], tmp_path / "e.png")


def test_history_chart_shows_a_closing_neck(tmp_path):
    """A history whose checks measured a neck (``neck_radius`` every 5 iterations, as relax
    writes it) gets a fourth panel: the chart is wider than the same history's without it."""
    from helfrich.charts import history_chart

    hist = [{"iteration": i, "e": 1 - 0.01 * i, "reduced_volume": 0.75, "gradient_norm": 1.0 / i} for i in range(1, 41)]
    plain = read_png(history_chart(hist, tmp_path / "plain.png"))
    for h in hist[4::5]:
        h["neck_radius"] = 0.2 * 0.9 ** h["iteration"]
    necked = read_png(history_chart(hist, tmp_path / "neck.png"))
    assert necked.shape[0] == plain.shape[0] and necked.shape[1] > 1.25 * plain.shape[1]


def test_cli_snapshot_and_chart(backend, tmp_path):
    from helfrich.cli.relax import main

    out = tmp_path / "p.vtu"
    assert main(["--generate", "ellipsoid", "--axes", "1,1,2", "--resolution", "2", "--reduced-volume", "0.8",
                 "-o", str(out), "--snapshot", str(tmp_path / "p.png"), "--chart", str(tmp_path / "c.png"), "-q"]) == 0
    assert read_png(tmp_path / "p.png").shape[0] >= 768
    assert (tmp_path / "c.png").stat().st_size > 10_000


def test_cli_cut_open_reaches_the_snapshot(tmp_path, monkeypatch):
    from helfrich.cli import relax as cli

    seen = {}
    monkeypatch.setattr(cli, "snapshot", lambda mesh, path, **kw: seen.update(kw))
    assert cli.main(["--generate", "icosphere", "--resolution", "1", "--max-iter", "0", "-o", str(tmp_path / "s.vtu"),
                     "--snapshot", str(tmp_path / "s.png"), "--cut-open", "-q"]) == 0
    assert seen["cut_open"] is True


def test_cli_snapshot_colours_by_the_stored_H(tmp_path, monkeypatch):
    """The picture and the mesh file show the same field: the H the VTU stores (the estimator
    the summary names), not another estimator's."""
    import json

    from helfrich.cli import relax as cli

    seen = {}

    def fake_snapshot(mesh, path, scalars="mean_curvature", **kw):
        seen.update(scalars=np.asarray(scalars), label=kw.get("label"))
        return path

    monkeypatch.setattr(cli, "snapshot", fake_snapshot)
    out = tmp_path / "p.vtu"
    assert cli.main(["--generate", "irregular-ellipsoid", "--axes", "1,1,1.6", "--resolution", "2",
                     "--max-iter", "5", "-o", str(out), "--snapshot", str(tmp_path / "p.png"), "-q"]) == 1
    stored = helfrich.read(out).point_data["H"]
    np.testing.assert_array_equal(seen["scalars"], stored)
    method = json.loads(out.with_suffix(".json").read_text())["H_estimator"]
    assert seen["label"] == f"H ({method})"
    assert np.abs(stored - helfrich.mean_curvature(helfrich.read(out), "regularized")).max() > 1e-3  # a real difference


if __name__ == "__main__":  # python tests/test_viz.py: rewrite the reference image (see docs/architecture.md)
    print(reference_scene(DATA / "reference_ellipsoid_top.png"))
