"""The estimator protocol: every registered estimator is a complete, consistent object."""

import numpy as np
import pytest

import helfrich
from helfrich.estimators import ESTIMATORS, Estimator, Regularized, get_estimator
from helfrich.testing import taylor_test


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_registered_estimators_follow_the_protocol(name):
    est = get_estimator(name)
    assert isinstance(est, Estimator) and est.name == name
    m = helfrich.irregular_icosphere(2, seed=5)
    st = est.state(m)
    assert st.estimator is est and st.method == name and st.kappa.shape == (m.n_vertices,)
    # the public functions are the estimator's own numbers
    assert helfrich.bending_energy(m, H0=0.3, method=name) == est.bending(st, 1.0, 0.3)
    np.testing.assert_array_equal(helfrich.mean_curvature(m, name), st.kappa)


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_estimator_instances_are_accepted_everywhere(name):
    m = helfrich.irregular_icosphere(2, seed=6)
    est = get_estimator(name, smoothing=0.2)
    assert get_estimator(est) is est
    assert helfrich.energy(m, method=est).bending == helfrich.energy(m, method=name, smoothing=0.2).bending
    r = taylor_test(m, method=est, verbose=False)
    assert abs(r.slope - 2) < 0.2


def test_a_new_estimator_needs_only_the_protocol():
    """A user's estimator (here: the regularized one at double smoothing, under a new name)
    works with energy, gradient and relaxation without touching the library."""

    class Smoother(Regularized):
        name = "smoother"

        def __init__(self):
            super().__init__(0.2)

    m = helfrich.irregular_icosphere(2, seed=7)
    J, G = helfrich.energy_and_gradient(m, method=Smoother())
    J_ref, G_ref = helfrich.energy_and_gradient(m, smoothing=0.2)
    assert J == J_ref
    np.testing.assert_array_equal(G, G_ref)
    assert abs(taylor_test(m, method=Smoother(), verbose=False).slope - 2) < 0.2


def test_unknown_names():
    with pytest.raises(ValueError, match="unknown curvature method 'voronoi'; choose one of regularized"):
        get_estimator("voronoi")
    with pytest.raises(ValueError, match="method must be one of"):
        get_estimator(42)
