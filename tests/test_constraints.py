"""Targets and the retraction onto {|S| = A0, |Omega| = V0}."""

import math

import numpy as np
import pytest

import helfrich
from helfrich.constraints import resolve_targets, retract
from helfrich.geometry import volume_for_reduced_volume


def test_retract_hits_both_constraints():
    """From 1 % off in area and volume (reduced volume lowered), Newton reaches the 1e-12
    tolerance. With the default Euclidean directions the first step overshoots (measured
    0.010 -> 0.032: moving up the mean-curvature vector), then the residual falls superlinearly
    (0.0064, 0.00083, 2.2e-5)."""
    m = helfrich.irregular_ellipsoid(1, 1.2, 0.9, resolution=2, seed=3)
    A0, V0 = 1.01 * m.area, 0.99 * m.volume
    out, res = retract(m, A0, V0)
    assert res <= 1e-12
    assert out.area == pytest.approx(A0, rel=1e-12) and out.volume == pytest.approx(V0, rel=1e-12)
    r = [retract(m, A0, V0, max_iter=k)[1] for k in (2, 3, 4)]
    assert r[0] > r[1] > r[2] and r[2] / r[1] < 0.1 * r[1] / r[0] * 10 and r[2] < 0.05 * r[1]
    assert np.array_equal(out.faces, m.faces)  # vertices move, connectivity stays


def test_retract_with_smooth_directions():
    """The relaxation passes H1 representers of dA, dV: the correction stays in their span."""
    m = helfrich.ellipsoid(1, 1, 1.5, resolution=2)
    D_A = m.vertices - m.vertices.mean(axis=0)  # dilation
    D_V = np.zeros_like(D_A)
    D_V[:, 2] = m.vertices[:, 2] - m.vertices[:, 2].mean()  # stretch along z
    out, res = retract(m, 1.01 * m.area, 1.005 * m.volume, directions=(D_A, D_V))
    assert res <= 1e-12
    delta = out.vertices - m.vertices
    coef, *_ = np.linalg.lstsq(np.column_stack([D_A.ravel(), D_V.ravel()]), delta.ravel(), rcond=None)
    np.testing.assert_allclose(np.column_stack([D_A.ravel(), D_V.ravel()]) @ coef, delta.ravel(), atol=1e-12)


def test_retract_reports_dependent_gradients():
    """A sphere's dA and dV are parallel when the directions are the dilation alone: no Newton step
    can fix area and volume independently, and the residual says so (inf)."""
    m = helfrich.icosphere(2)
    D = m.vertices - m.vertices.mean(axis=0)
    _, res = retract(m, 1.1 * m.area, 0.9 * m.volume, directions=(D, D))
    assert res == math.inf


def test_resolve_targets():
    m = helfrich.icosphere(2, radius=2.0)
    t = resolve_targets(m, area_fraction=2.0, reduced_volume=0.8)
    assert t.area == pytest.approx(2 * m.area) and t.reduced_volume == pytest.approx(0.8, rel=1e-14)
    assert t.volume == pytest.approx(volume_for_reduced_volume(2 * m.area, 0.8))
    assert resolve_targets(m).area == m.area and resolve_targets(m, volume_fraction=0.5).volume == 0.5 * m.volume
    with pytest.raises(ValueError, match="give area or area_fraction, not both"):
        resolve_targets(m, area=1.0, area_fraction=1.0)
    with pytest.raises(ValueError, match="unreachable targets: no closed surface of area"):
        resolve_targets(m, area=1.0, volume=1.0)
    with pytest.raises(ValueError, match="volume_fraction must be > 0"):
        resolve_targets(m, volume_fraction=-1)
