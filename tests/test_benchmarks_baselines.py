"""The speed baselines of benchmarks/baselines.py run the same closed loop as lj.simulate.

This is what makes the comparison in benchmarks/run.py honest: a baseline that skipped part of
the loop (or integrated a different one) would fail here.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from helpers import SHORT_PLAN as PLAN

import ladrc_jax as lj

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "baselines.py"
_spec = importlib.util.spec_from_file_location("ladrc_benchmark_baselines", _PATH)
bl = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bl)

ARM = lj.ArmParams()
LADRC, _ = lj.paper_gains("simulation")


@pytest.fixture(scope="module")
def ref():
    return lj.octagon_reference(ARM, dt=1e-3, plan=PLAN)


def _args(ref, n=None):
    return [np.asarray(a)[:n] for a in (ref.q, ref.qd, ref.qdd, ref.t)]


@pytest.mark.parametrize("name", ["corner_steps", "payload", "mismatch"])
def test_python_and_numpy_loops_match_simulate(ref, name):
    s = lj.scenario(name, plan=PLAN)
    out = lj.simulate(ARM, LADRC, ref, s)
    spec = bl.make_spec(ARM, LADRC, s)
    for loop in (bl.python_loop, bl.numpy_loop):
        q, u = (np.asarray(a) for a in loop(spec, *_args(ref)))
        assert q.shape == out.q.shape and u.shape == out.u.shape
        np.testing.assert_allclose(q, out.q, rtol=0, atol=1e-11, err_msg=loop.__name__)
        np.testing.assert_allclose(u, out.u, rtol=0, atol=1e-8, err_msg=loop.__name__)
    # the disturbance and payload really enter: the loop responds to them
    nominal = np.asarray(bl.numpy_loop(bl.make_spec(ARM, LADRC, lj.scenario("nominal", plan=PLAN)),
                                       *_args(ref))[1])
    assert np.abs(nominal - np.asarray(out.u)).max() > 1e-2


def test_batched_numpy_loop_equals_single_runs(ref):
    s = lj.scenario("nominal", plan=PLAN)
    wc = np.array([[35.0, 30.0], [20.0, 25.0], [50.0, 40.0]])
    batch = LADRC._replace(wc=wc, wo=np.broadcast_to(np.asarray(LADRC.wo), wc.shape),
                           b0=np.broadcast_to(np.asarray(LADRC.b0), wc.shape))
    q, u = bl.numpy_loop(bl.make_spec(ARM, batch, s), *_args(ref, 500))
    assert q.shape == (500, 3, 2)
    for i in range(3):
        gi = LADRC._replace(wc=wc[i])
        qi, ui = bl.numpy_loop(bl.make_spec(ARM, gi, s), *_args(ref, 500))
        np.testing.assert_array_equal(q[:, i], qi)
        np.testing.assert_array_equal(u[:, i], ui)
    assert np.abs(q[:, 1] - q[:, 2]).max() > 1e-6


def test_scipy_loop_is_the_continuous_limit_of_simulate():
    """solve_ivp integrates the same ZOH loop exactly; simulate's RK4 converges to it at
    fourth order as its substeps grow. (On the paper's escape, whose acceleration step keeps
    RK4's error above round-off; on the smooth default start one RK4 step is already exact
    to about 1e-14.)"""
    ref = lj.octagon_reference(ARM, dt=1e-3, plan=PLAN, escape="paper")
    s = lj.scenario("corner_steps", plan=PLAN)
    m = 400
    q, u = bl.scipy_loop(bl.make_spec(ARM, LADRC, s), *_args(ref, m), method="DOP853",
                         rtol=1e-12, atol=1e-14)
    err = {}
    for sub in (4, 8, 16):
        out = lj.simulate(ARM, LADRC, ref, s, substeps=sub)
        err[sub] = np.abs(q - np.asarray(out.q)[:m]).max()
        np.testing.assert_allclose(u, np.asarray(out.u)[:m], rtol=0, atol=2e-5 / sub**4 * 256)
    assert err[16] < 2e-11
    for a, b in ((4, 8), (8, 16)):
        assert 10 < err[a] / err[b] < 25  # 2^4 = 16


def test_make_spec_refuses_features_it_does_not_model():
    with pytest.raises(ValueError, match="u_max"):
        bl.make_spec(ARM, LADRC, lj.scenario("saturated"))
    with pytest.raises(ValueError, match="viscous"):
        bl.make_spec(ARM, LADRC, lj.scenario("friction"))


def test_fast_paths_compute_the_same_numbers(ref):
    """The benchmark times ``rollout_loss`` (loss in the scan carry); it must reproduce
    ``tracking_loss(simulate(...))``, its value and its gradient."""
    import jax

    from ladrc_jax.rollout import rollout_loss

    scen = lj.scenario("corner_steps", plan=PLAN)
    loss = lambda g, **kw: rollout_loss(ARM, g, ref, scen, **kw)  # noqa: E731
    full = lj.tracking_loss(lj.simulate(ARM, LADRC, ref, scen))
    for kw in ({}, {"checkpoint": False}, {"segment": 7}, {"segment": 5000}):
        np.testing.assert_allclose(loss(LADRC, **kw), full, rtol=1e-12)
    g_full = jax.grad(lambda g: lj.tracking_loss(lj.simulate(ARM, g, ref, scen)))(LADRC)
    g_loss = jax.grad(loss)(LADRC)
    for a, b in zip(g_full[:3], g_loss[:3], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-14)
    bare = ARM._replace(armature=(0.0, 0.0))
    assert not np.isfinite(rollout_loss(bare, LADRC, ref, lj.scenario("nominal", plan=PLAN)))
