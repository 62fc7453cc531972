"""Tests of ladrc_jax.hurwitz: Routh's criterion against NumPy's polynomial roots."""

import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import hurwitz as hz


def test_routh_hurwitz():
    assert bool(hz.routh_hurwitz([1.0, 3.0, 3.0, 1.0]))
    assert not bool(hz.routh_hurwitz([1.0, 1.0, 1.0, 2.0]))  # a1 a2 < a3
    assert not bool(hz.routh_hurwitz([1.0, -1.0, 2.0]))
    rng = np.random.default_rng(0)
    c = np.concatenate([np.ones((200, 1)), rng.uniform(-0.5, 3, (200, 4))], axis=1)
    want = [bool(np.all(np.roots(ci).real < 0)) for ci in c]
    assert np.asarray(hz.routh_hurwitz(c)).tolist() == want
    assert 10 < sum(want) < 190
    lad, _ = lj.paper_gains("simulation")
    h = hz.hurwitz_checks(lad)
    assert np.all(h["observer"]) and np.all(h["controller"]) and bool(h["alpha"])


@pytest.mark.parametrize("alpha", [(3.0, 3.0, 1.0), (1.0, 1.0, 2.0), (2.0, 2.0, 0.5)])
def test_hurwitz_checks_agree_with_the_roots(alpha):
    """Each verdict of ``hurwitz_checks`` is whether NumPy's roots of the written-out
    polynomial all have negative real parts (a1 a2 > a3 decides the alpha polynomial)."""
    wo, wc = np.array([400.0, 50.0]), np.array([30.0, 8.0])
    g = lj.LADRCGains(wc=wc, wo=wo, b0=np.array([20.0, 55.0]), alpha=alpha)
    h = hz.hurwitz_checks(g)
    a1, a2, a3 = alpha
    hurwitz = lambda c: bool(np.all(np.roots(c).real < 0))
    assert [bool(x) for x in h["observer"]] == [
        hurwitz([1, a1 * w, a2 * w**2, a3 * w**3]) for w in wo
    ]
    assert bool(h["alpha"]) == hurwitz([1, a1, a2, a3]) == (a1 * a2 > a3)
    assert [bool(x) for x in h["controller"]] == [hurwitz([1, 2 * w, w**2]) for w in wc]
