"""Published reference values used by tests, charts and benchmarks.

Seifert, Berndl & Lipowsky, Phys. Rev. A 44, 1182 (1991), c0 = 0, read off the published
figure (about +-0.01-0.02 in e), as tabulated in docs/references.md; e = W/(8 pi kappa_b).
"""

import numpy as np


SEIFERT_PROLATE = {0.99: 1.027, 0.95: 1.100, 0.90: 1.192, 0.85: 1.286, 0.80: 1.387, 0.75: 1.504,
                   0.70: 1.646, 0.65: 1.831, 0.60: 2.068, 0.55: 2.353}
SEIFERT_OBLATE = {0.99: 1.024, 0.95: 1.108, 0.90: 1.219, 0.85: 1.332, 0.80: 1.456, 0.75: 1.577,
                  0.70: 1.700, 0.65: 1.830, 0.60: 1.957, 0.55: 2.089, 0.50: 2.228}
STOMATOCYTE_E = 1.98  # nearly flat branch below v ~ 0.59

EXACT_INT_H2 = {"sphere": 4 * 3.141592653589793, "ellipsoid": 14.5942487477, "torus": 31.4048888984}
"""int H^2 dA of the unit sphere, the (1, 1.5, 0.8) ellipsoid and the R = 3, r = 1 torus."""

REFERENCE_GEOMETRY = {"sphere": {"radius": 1.0}, "ellipsoid": {"axes": (1.0, 1.5, 0.8)}, "torus": {"R": 3.0, "r": 1.0}}
"""Parameters of the surfaces behind :data:`EXACT_INT_H2` (as built by
:func:`helfrich.generators.reference_surface`)."""


def exact_mean_curvature(family: str, points):
    """Exact H = (k1 + k2)/2 (outward normal, H = 1/R on a sphere) at ``points`` (n, 3) lying on
    one of the reference surfaces of :data:`REFERENCE_GEOMETRY`.

    Ellipsoid x²/a² + y²/b² + z²/c² = 1: from the implicit form, H = (|g|² tr D − gᵀDg) / (2|g|³)
    with D = diag(2/a², 2/b², 2/c²), g = D x. Torus (axis z, radii R, r): H = (R + 2 r cos φ) /
    (2 r (R + r cos φ)), cos φ = (ρ − R)/r, negative on the inner equator when R < 2r.

    Examples
    --------
    >>> import numpy as np
    >>> float(exact_mean_curvature("torus", np.array([[4.0, 0.0, 0.0]]))[0])  # outer equator: (1/r + 1/(R+r))/2
    0.625
    """
    X = np.asarray(points, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {X.shape}")
    if family == "sphere":
        return np.full(len(X), 1.0 / REFERENCE_GEOMETRY["sphere"]["radius"])
    if family == "ellipsoid":
        d = 2.0 / np.asarray(REFERENCE_GEOMETRY["ellipsoid"]["axes"]) ** 2
        g = X * d
        gn = np.linalg.norm(g, axis=1)
        return (gn**2 * d.sum() - np.einsum("ij,j,ij->i", g, d, g)) / (2 * gn**3)
    if family == "torus":
        R, r = REFERENCE_GEOMETRY["torus"]["R"], REFERENCE_GEOMETRY["torus"]["r"]
        cos_phi = (np.hypot(X[:, 0], X[:, 1]) - R) / r
        return (R + 2 * r * cos_phi) / (2 * r * (R + r * cos_phi))
    raise ValueError(f"family must be one of {', '.join(REFERENCE_GEOMETRY)}, got {family!r}")


def two_sphere_limit(x, inside: bool = False):
    """(v, Delta a) of the limit shapes of the bilayer-coupling phase diagram: two spheres of radii
    1 and x (0 < x <= 1) joined by an infinitesimal neck, the small one outside (budding, line
    L_ves) or inside (stomatocytes, L_sto) with its normal reversed. Exact:
    A = 4 pi (1 + x^2), V = 4/3 pi (1 +- x^3), M = 4 pi (1 +- x), so
    v = (1 +- x^3) / (1 + x^2)^(3/2) and Delta a = (1 +- x) / sqrt(1 + x^2).

    Examples
    --------
    >>> v, da = two_sphere_limit(1.0)  # two equal spheres: v = 1/sqrt(2), Delta a = sqrt(2)
    >>> round(float(v), 6), round(float(da), 6)
    (0.707107, 1.414214)
    """
    x = np.asarray(x, dtype=np.float64)
    s = -1.0 if inside else 1.0
    return (1 + s * x**3) / (1 + x**2) ** 1.5, (1 + s * x) / np.sqrt(1 + x**2)
