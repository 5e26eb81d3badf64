"""Published reference values used by tests, charts and benchmarks.

Seifert, Berndl & Lipowsky, Phys. Rev. A 44, 1182 (1991), c0 = 0, read off the published
figure (about +-0.01-0.02 in e), as tabulated in the project's references; e = W/(8 pi kappa_b).
"""

SEIFERT_PROLATE = {0.99: 1.027, 0.95: 1.100, 0.90: 1.192, 0.85: 1.286, 0.80: 1.387, 0.75: 1.504,
                   0.70: 1.646, 0.65: 1.831, 0.60: 2.068, 0.55: 2.353}
SEIFERT_OBLATE = {0.99: 1.024, 0.95: 1.108, 0.90: 1.219, 0.85: 1.332, 0.80: 1.456, 0.75: 1.577,
                  0.70: 1.700, 0.65: 1.830, 0.60: 1.957, 0.55: 2.089, 0.50: 2.228}
STOMATOCYTE_E = 1.98  # nearly flat branch below v ~ 0.59

EXACT_INT_H2 = {"sphere": 4 * 3.141592653589793, "ellipsoid": 14.5942487477, "torus": 31.4048888984}
"""int H^2 dA of the unit sphere, the (1, 1.5, 0.8) ellipsoid and the R = 3, r = 1 torus."""
