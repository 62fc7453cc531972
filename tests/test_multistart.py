"""Multi-start tuning: the documented spread of starts, their projection into the feasible
set, and the basin summary."""

import dataclasses
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.errors import InputError
from tuning.multistart import SPREAD, project_feasible, spread_starts, summarise
from tuning.parameterization import natural, parameterization


@pytest.fixture(scope="module")
def param_start():
    lad, _ = lj.paper_gains("simulation")
    p = parameterization(lad)
    return p, p.from_gains(lad), lad


def test_starts_are_the_start_then_draws_within_the_spread(param_start):
    p, theta0, lad = param_start
    th = spread_starts(p, theta0, 16, seed=3)
    assert th.shape == (16, p.n)
    np.testing.assert_array_equal(th[0], theta0)
    nat0 = natural(lad)
    for t in th[1:]:
        nat = natural(p.to_gains(jnp.asarray(t)))  # (wc, wo/wc, b0) x joints
        ratio = nat / nat0
        assert np.all(ratio >= 1 / SPREAD * (1 - 1e-9)) and np.all(ratio <= SPREAD * (1 + 1e-9))
    assert np.ptp(th[1:], axis=0).min() > 0.1  # the draws spread out
    np.testing.assert_array_equal(th, spread_starts(p, theta0, 16, seed=3))
    assert not np.allclose(th[1:], spread_starts(p, theta0, 16, seed=4)[1:])


def test_bad_start_count_is_refused(param_start):
    p, theta0, _ = param_start
    with pytest.raises(InputError, match="starts=0"):
        spread_starts(p, theta0, 0)


@dataclasses.dataclass(frozen=True, eq=False)
class WcLimit:
    """Accepts wc < wc_max on both joints (radius wc / wc_max, rho_max 1)."""

    wc_max: float
    rho_max: float = 1.0
    kinds: tuple = ("ladrc",)

    def radius(self, gains):
        return gains.wc / self.wc_max


def test_refused_starts_move_to_the_boundary_towards_start_0(param_start):
    p, theta0, lad = param_start
    wc_max = 1.3 * float(np.max(lad.wc))  # start 0 feasible, some draws are not
    th = spread_starts(p, theta0, 24, seed=1)
    wc = np.array([np.max(np.asarray(p.to_gains(jnp.asarray(t)).wc)) for t in th])
    assert (wc >= wc_max).any() and (wc < wc_max).any()
    out, moved = project_feasible(p, WcLimit(wc_max), th)
    np.testing.assert_array_equal(moved, wc >= wc_max)
    np.testing.assert_array_equal(out[~moved], th[~moved])
    for t_in, t_out in zip(th[moved], out[moved], strict=True):
        wc_out = np.max(np.asarray(p.to_gains(jnp.asarray(t_out)).wc))
        assert wc_out < wc_max and wc_out > wc_max * (1 - 1e-6)  # the boundary, inside
        # on the segment from the draw to start 0
        d, e = t_in - theta0, t_out - theta0
        np.testing.assert_allclose(e, d * (e @ d) / (d @ d), atol=1e-12)


def test_a_refused_start_0_is_an_error(param_start):
    p, theta0, lad = param_start
    with pytest.raises(InputError, match="start 0"):
        project_feasible(p, WcLimit(0.5 * float(np.min(lad.wc))), theta0[None])


def test_summary_counts_the_starts_in_the_best_basin():
    s = summarise([2.0, 1.0005, 1.0, np.nan, 3.0], np.zeros(5, bool))
    assert s.best == 2 and s.in_best_basin == 2 and not s.default_in_best_basin
    d = s.as_dict()
    assert d["median_objective"] == pytest.approx(np.median([2.0, 1.0005, 1.0, 3.0]))
    assert d["worst_objective"] == 3.0 and d["best_objective"] == 1.0
    assert summarise([1.0, 1.0 + 1e-4], np.zeros(2, bool)).default_in_best_basin


def test_diverging_starts_move_halfway_towards_start_0(param_start):
    from tuning.fit import batch_tree, default_optimizer
    from tuning.multistart import finite_starts
    from tuning.objective import CustomObjective

    p, theta0, lad = param_start
    wc_max = 1.3 * float(np.max(lad.wc))
    obj = CustomObjective(lambda g, w: jnp.where(jnp.max(g.wc) > wc_max, jnp.inf,
                                                 jnp.sum(g.wc)), cost=0)
    th = spread_starts(p, theta0, 12, seed=1)
    wc = np.array([np.max(np.asarray(p.to_gains(jnp.asarray(t)).wc)) for t in th])
    assert (wc > wc_max).any()
    out, moved, _ = finite_starts(obj, p, th, batch_tree(obj.weights, 12, jnp.float64),
                                  default_optimizer(), "forward", None)
    np.testing.assert_array_equal(moved, wc > wc_max)
    np.testing.assert_array_equal(out[~moved], th[~moved])
    for t_in, t_out in zip(th[moved], out[moved], strict=True):
        assert np.max(np.asarray(p.to_gains(jnp.asarray(t_out)).wc)) <= wc_max
        frac = (t_out - theta0) / (t_in - theta0)  # a power of 1/2 of the way from start 0
        np.testing.assert_allclose(frac, frac[0], rtol=1e-9)
        assert np.log2(frac[0]) == pytest.approx(round(np.log2(frac[0])))


_SPLIT = """
import jax
jax.config.update("jax_num_cpu_devices", 2)
jax.config.update("jax_enable_x64", True)
import numpy as np
import ladrc_jax as lj
from tuning.fit import default_optimizer, fit
from tuning.multistart import tune_starts
from tuning.objective import TUNING_PLAN, ObjectiveConfig, make_objective
from tuning.parameterization import parameterization, stability_limit

lad, _ = lj.paper_gains("simulation")
obj = make_objective(scenarios=("nominal@0.5",),
                     plan=TUNING_PLAN._replace(approach_time=0.3, segment_time=0.1),
                     config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")))
p, lim = parameterization(lad), stability_limit(obj)
stages = []
_, summary = tune_starts(obj, p, lad, default_optimizer(), 3, 4, mode="forward", limit=lim,
                         stage=stages.append)
one = fit(obj, lad, default_optimizer(), 3, param=p, mode="forward", limit=lim)
assert summary.devices == 2 and "compiling the forward gradient (2 devices)" in stages, stages
assert summary.as_dict()["devices"] == 2
np.testing.assert_allclose(summary.final[0], one.final_objective, rtol=1e-9)
print("ok")
"""


def test_starts_split_over_two_devices_follow_the_single_run():
    """4 starts on 2 host devices (a fresh process, float64): each device runs its block of
    starts, and start 0 ends where the single-start run does."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"}
    r = subprocess.run([sys.executable, "-c", _SPLIT], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
