import importlib
import os

import numpy as np
import pytest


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
