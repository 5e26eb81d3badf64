"""Off-screen rendering for real. In CI (CI=true) the GL libraries are installed by .ci/run,
so these tests must render; elsewhere they skip with the install hint when no GL works."""

import os
from pathlib import Path

import numpy as np
import pytest

import helfrich
from helfrich import viz

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def backend():
    try:
        return viz.render_backend()
    except viz.RenderError as exc:
        if os.environ.get("CI"):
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


def test_matches_reference_image(backend, tmp_path):
    """Robust to GL differences: compare 4x-downsampled grey levels and the silhouette."""
    img = read_png(reference_scene(tmp_path / "ref.png"))
    ref = read_png(DATA / "reference_ellipsoid_top.png")
    assert img.shape == ref.shape

    def coarse(a):
        g = a.mean(axis=2)
        h, w = (g.shape[0] // 4) * 4, (g.shape[1] // 4) * 4
        return g[:h, :w].reshape(h // 4, 4, w // 4, 4).mean(axis=(1, 3))

    assert np.abs(coarse(img) - coarse(ref)).mean() < 0.03
    sil, sil_ref = np.any(img < 0.98, axis=2), np.any(ref < 0.98, axis=2)
    assert (sil & sil_ref).sum() / (sil | sil_ref).sum() > 0.95


def test_render_error_names_the_packages(monkeypatch):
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


def test_cli_snapshot_and_chart(backend, tmp_path):
    from helfrich.cli import main

    out = tmp_path / "p.vtu"
    assert main(["--generate", "ellipsoid", "--axes", "1,1,2", "--resolution", "2", "--reduced-volume", "0.8",
                 "-o", str(out), "--snapshot", str(tmp_path / "p.png"), "--chart", str(tmp_path / "c.png"), "-q"]) == 0
    assert read_png(tmp_path / "p.png").shape[0] >= 768
    assert (tmp_path / "c.png").stat().st_size > 10_000
