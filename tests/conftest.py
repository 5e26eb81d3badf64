import importlib
import os

import numpy as np
import pytest


def regular_tetrahedron():
    """The regular tetrahedron inscribed in the cube [-1, 1]^3, outward."""
    import helfrich

    return helfrich.Mesh(np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float),
                         np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]))


def spike():
    """A 162-vertex sphere with vertex 0 pulled out to radius 3: the spike's 1-ring lies ~70
    degrees below its tangent plane, and the spike lies far off its neighbours' planes."""
    import helfrich

    m = helfrich.icosphere(2)
    V = m.vertices.copy()
    V[0] *= 3.0
    return helfrich.Mesh(V, m.faces)


def fitted_rate(h, err):
    """Slope of log(err) against log(h): the observed order of convergence."""
    return float(np.polyfit(np.log(h), np.log(np.abs(err)), 1)[0])


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# .ci/run sets this for its full run, where the viz and bench extras are installed: there a
# missing optional package is a failure, not a skip. The minimum-versions run leaves it unset.
REQUIRE_OPTIONAL = bool(os.environ.get("HELFRICH_REQUIRE_OPTIONAL"))


def need(module, hint=None):
    """Import an optional test dependency; skip without it, fail under HELFRICH_REQUIRE_OPTIONAL."""
    if REQUIRE_OPTIONAL:
        return importlib.import_module(module)
    return pytest.importorskip(module, reason=hint)
