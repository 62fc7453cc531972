"""Tests of ladrc_jax.theory, the one namespace of the stability analysis and the bounds: it
holds every public name of its five modules, and every entry point returns with Python ints what
it returns with floats. The modules' behaviour is tested in test_linear_loop.py,
test_hurwitz.py, test_theorems.py, test_run_errors.py and test_local_stability.py."""

import importlib

import jax
import numpy as np
import pytest
from helpers import SHORT_PLAN as SHORT

import ladrc_jax as lj
from ladrc_jax import theory as th

MODULES = ("linear_loop", "hurwitz", "theorems", "run_errors", "local_stability")


def test_theory_holds_every_public_name_of_its_modules():
    seen = set()
    for name in MODULES:
        mod = importlib.import_module(f"ladrc_jax.{name}")
        for key in mod.__all__:
            assert getattr(th, key) is getattr(mod, key), (name, key)
        seen |= set(mod.__all__)
    assert seen == set(th.__all__)
    # the package namespace re-exports the same objects
    for key in set(th.__all__) & set(dir(lj)):
        assert getattr(lj, key) is getattr(th, key)


BARE = lj.ArmParams(armature=(0.0, 0.0))


def _int_gains(x):
    return lj.LADRCGains(
        wc=(x(35), x(30)), wo=(x(500), x(500)), b0=(x(20), x(55)), alpha=(x(3), x(3), x(1))
    )


def _int_run(x, ref):
    """A rollout with ``x``-typed gains (ints give the float run: test ``simulate``)."""
    return lj.simulate(lj.ArmParams(), _int_gains(x), ref, lj.scenario("nominal", plan=SHORT))


INT_CASES = {
    "linear_closed_loop-continuous": lambda x, ref: th.linear_closed_loop(
        x(30), x(500), x(55), x(525)
    ),
    "linear_closed_loop-zoh": lambda x, ref: th.linear_closed_loop(
        x(30), x(500), x(55), x(525), 1e-3, "zoh"
    ),
    "linear_closed_loop-euler": lambda x, ref: th.linear_closed_loop(
        x(30), x(500), x(55), x(525), 1e-3, "euler", plant="semi_implicit"
    ),
    "linear_closed_loop-euler_delayed": lambda x, ref: th.linear_closed_loop(
        x(30), x(500), x(55), x(525), 1e-3, "euler_delayed", plant="euler"
    ),
    "closed_loop_eigenvalues": lambda x, ref: th.closed_loop_eigenvalues(
        x(30), x(500), x(55), x(525), 1e-3
    ),
    "spectral_radius": lambda x, ref: th.spectral_radius(x(30), x(500), x(55), x(525), 1e-3),
    "spectral_abscissa": lambda x, ref: th.spectral_abscissa(
        x(30), x(500), x(55), x(525), (x(3), x(3), x(1))
    ),
    "observer_polynomial": lambda x, ref: th.observer_polynomial(x(500), (x(3), x(3), x(1))),
    "controller_polynomial": lambda x, ref: th.controller_polynomial(x(30)),
    "routh_hurwitz": lambda x, ref: th.routh_hurwitz([x(1), x(3), x(3), x(1)]),
    "observer_constants": lambda x, ref: th.observer_constants((x(3), x(3), x(1))),
    "theorem1_bound": lambda x, ref: th.theorem1_bound(x(500), x(2000), x(3), (x(3), x(3), x(1))),
    "theorem2_bound": lambda x, ref: th.theorem2_bound(x(30), [x(1), x(2), x(3)], x(1)),
    "tracking_bound": lambda x, ref: th.tracking_bound(
        x(30), [x(1), x(2), x(3)], [x(1), x(2)], x(1)
    ),
    "true_input_gains": lambda x, ref: th.true_input_gains(lj.ArmParams(), [x(0), x(1), x(2)]),
    "stability_radius": lambda x, ref: th.stability_radius(_int_gains(x), lj.ArmParams(), 1e-3),
    "is_stable": lambda x, ref: th.is_stable(_int_gains(x), BARE, 1e-3, "euler"),
    "hurwitz_checks": lambda x, ref: th.hurwitz_checks(_int_gains(x)),
    "loop_jacobian": lambda x, ref: th.loop_jacobian(
        lj.ArmParams(), _int_gains(x), ref, 100, dt=1e-3
    ),
    "theorem1_time": lambda x, ref: th.theorem1_time(x(500), (x(3), x(3), x(1))),
    "theorem2_time": lambda x, ref: th.theorem2_time(x(30)),
    "theorem1_restart": lambda x, ref: th.theorem1_restart(x(1), [x(50), x(500)]),
    "theorem1_bound-printed": lambda x, ref: th.theorem1_bound(
        x(500), x(2000), [x(1), x(2), x(3)], scaling="printed"
    ),
    "window_bounds": lambda x, ref: th.window_bounds(
        [x(500), x(300)],
        [x(30), x(20)],
        [x(20), x(10)],
        [x(19), x(9)],
        [[x(0), x(1), x(3)], [x(1), x(0), x(2)]],
        [[x(0), x(1)], [x(1), x(0)]],
    ),
    "reference_disturbance_rate": lambda x, ref: th.reference_disturbance_rate(
        lj.ArmParams(), [x(20), x(55)], ref, t_start=x(1)
    ),
    "is_first_sample": lambda x, ref: th.is_first_sample(x(2), x(2), x(1), x(2)),
    "reference_disturbance": lambda x, ref: th.reference_disturbance(
        lj.ArmParams(), [x(20), x(55)], ref
    ),
    # sample indices stay ints: only the gains change type
    "operating_point": lambda x, ref: th.operating_point(
        lj.ArmParams(), _int_gains(x), ref, 100, lj.scenario("nominal")
    ),
    "loop_spectral_radius": lambda x, ref: th.loop_spectral_radius(
        lj.ArmParams(), _int_gains(x), ref, [100, 400], dt=1e-3
    ),
    **{
        name: (lambda x, ref, f=f: f(_int_run(x, ref), x(1)))
        for name, f in (
            ("observer_error_at", th.observer_error_at),
            ("tracking_error_at", th.tracking_error_at),
            ("disturbance_rate", th.disturbance_rate),
            ("steady_observer_error", th.steady_observer_error),
            ("steady_tracking_error", th.steady_tracking_error),
        )
    },
    **{
        name: (lambda x, ref, f=f: f(_int_run(x, ref)))
        for name, f in (
            ("observer_errors", th.observer_errors),
            ("initial_error_sum", th.initial_error_sum),
            ("tracking_errors", th.tracking_errors),
        )
    },
    "simulate": lambda x, ref: lj.simulate(
        lj.ArmParams(), _int_gains(x), ref, lj.scenario("nominal", plan=SHORT)
    ),
    "simulate-pid": lambda x, ref: lj.simulate(
        lj.ArmParams(),
        lj.PIDGains(kp=(x(300), x(150)), ki=(x(50), x(40)), kd=(x(1), x(1))),
        ref,
        lj.scenario("nominal", plan=SHORT),
    ),
}


@pytest.fixture(scope="module")
def short_ref():
    return lj.octagon_reference(lj.ArmParams(), dt=1e-3, plan=SHORT)


@pytest.mark.parametrize("name", sorted(INT_CASES))
def test_int_arguments_give_the_float_result(name, short_ref):
    """Every theory entry point (and simulate) returns with ints what it returns with floats."""
    call = INT_CASES[name]
    got = jax.tree_util.tree_leaves(call(int, short_ref))
    want = jax.tree_util.tree_leaves(call(float, short_ref))
    for g, w in zip(got, want, strict=True):
        g, w = np.asarray(g), np.asarray(w)
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


def test_window_bounds_are_one_compiled_program():
    """Both theorems' bounds for a batch of points as one program (a batch size no other
    test uses, so that it compiles here), equal to the bounds of each point alone."""
    from helpers import compilations

    r = np.random.default_rng(7)
    n = 13
    args = (r.uniform(100, 900, (n, 2)), r.uniform(10, 60, (n, 2)), r.uniform(1, 30, (n, 2)),
            r.uniform(1, 30, (n, 2)), r.uniform(0, 1, (n, 2, 3)), r.uniform(0, 1e-3, (n, 2, 2)))
    with compilations() as seen:
        batch = th.window_bounds(*args)
    assert seen == ["jit(window_bounds)"]
    one = th.window_bounds(*(a[4] for a in args))
    for k, v in one.items():
        np.testing.assert_allclose(np.asarray(batch[k])[4], np.asarray(v), rtol=1e-6)
