import math

import pytest

import helfrich


@pytest.fixture(scope="module")
def ell():
    return helfrich.ellipsoid(1, 1.5, 0.8, resolution=4)


def test_all_terms_in_one_call(ell):
    A0, V0 = 15.0, 5.2
    t = helfrich.energy(ell, kappa_b=2.0, H0=0.4, area=A0, volume=V0, c_A=3.0, c_V=7.0)
    assert t.area == pytest.approx(ell.area, rel=1e-14)
    assert t.volume == pytest.approx(ell.volume, rel=1e-14)
    assert t.area_penalty == pytest.approx(3.0 * (ell.area - A0) ** 2, rel=1e-14)
    assert t.volume_penalty == pytest.approx(7.0 * (ell.volume - V0) ** 2, rel=1e-14)
    assert t.total == pytest.approx(t.bending + t.area_penalty + t.volume_penalty, rel=1e-15)
    assert t.bending == pytest.approx(helfrich.bending_energy(ell, kappa_b=2.0, H0=0.4), rel=1e-14)
    assert t.e == pytest.approx(t.bending / (8 * math.pi * 2.0), rel=1e-15)
    assert t.reduced_volume == pytest.approx(6 * math.sqrt(math.pi) * ell.volume / ell.area**1.5, rel=1e-14)
    assert t.area_error == pytest.approx(ell.area / A0 - 1)
    assert set(t.as_dict()) >= {"total", "bending", "e", "area", "volume", "reduced_volume"}


def test_reference_ellipsoid_values(ell):
    t = helfrich.energy(helfrich.ellipsoid(1, 1.5, 0.8, resolution=5))
    # references.md: e = 1.16137341, v = 0.926550; 5e-4 is the core issue's structured floor
    assert t.e == pytest.approx(1.16137341, rel=5e-4)
    assert t.reduced_volume == pytest.approx(0.926550, rel=5e-4)


def test_kappa_b_is_linear_and_e_independent(ell):
    a = helfrich.energy(ell, kappa_b=1.0, H0=0.3)
    b = helfrich.energy(ell, kappa_b=4.0, H0=0.3)
    assert b.bending == pytest.approx(4 * a.bending, rel=1e-14)
    assert b.e == pytest.approx(a.e, rel=1e-14)


def test_H0_enters_through_exact_total_curvature(ell):
    """W(H0) - W(0) = 2 kappa_b (H0^2 |S| - 2 H0 sum b): quadratic in H0 with exact coefficients."""
    st = helfrich.curvature_state(ell)
    W0 = helfrich.energy(ell, state=st).bending
    for H0 in (-0.7, 0.2, 1.5):
        W = helfrich.energy(ell, H0=H0, state=st).bending
        assert W - W0 == pytest.approx(2 * (H0**2 * ell.area - 2 * H0 * st.b.sum()), rel=1e-10)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"kappa_b": -1.0}, r"kappa_b \(bending modulus\) must be > 0, got -1.0"),
        ({"kappa_b": 0}, r"kappa_b \(bending modulus\) must be > 0"),
        ({"H0": float("nan")}, r"H0 \(spontaneous mean curvature\) must be finite"),
        ({"H0": "abc"}, r"H0 \(spontaneous mean curvature\) must be a number, got 'abc'"),
        ({"c_A": -2.0, "area": 1.0}, r"c_A \(area penalty\) must be >= 0"),
        ({"c_A": 1.0}, r"c_A > 0 needs a target area"),
        ({"c_V": 1.0}, r"c_V > 0 needs a target volume"),
        ({"area": 4 * math.pi, "volume": 4.3}, r"no closed surface of area 12.5664 encloses volume 4.3.*reduced volume 1.026"),
    ],
)
def test_bad_parameters(ell, kwargs, message):
    with pytest.raises(ValueError, match=message):
        helfrich.energy(ell, **kwargs)
