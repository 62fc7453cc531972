"""The start-from-rest time warp (``ladrc_jax.time_warp``) against the septic step
integrated by quadrature, independent of the closed form."""

import numpy as np
import pytest
from helpers import warp_by_quadrature

import ladrc_jax as lj
from ladrc_jax.time_warp import warp_lag


def test_time_warp_against_quadrature_and_its_lag():
    T = 0.25
    t = np.linspace(0.0, 0.6, 6001)
    sigma, rate, d2 = (np.asarray(a) for a in lj.time_warp(t, T))
    want, want_rate = warp_by_quadrature(t, T)
    np.testing.assert_allclose(sigma, want, atol=1e-12)
    np.testing.assert_allclose(rate, want_rate, atol=1e-12)
    np.testing.assert_allclose(d2[1:-1], np.gradient(rate, t)[1:-1], atol=2e-4)
    assert sigma[0] == rate[0] == d2[0] == 0.0
    np.testing.assert_allclose(t[-1] - sigma[-1], warp_lag(T), atol=1e-12)  # the lag
    with pytest.raises(ValueError, match="start_ramp=-0.1"):
        lj.time_warp(t, -0.1)
