import numpy as np
import pytest


def fitted_rate(h, err):
    """Slope of log(err) against log(h): the observed order of convergence."""
    return float(np.polyfit(np.log(h), np.log(np.abs(err)), 1)[0])


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
