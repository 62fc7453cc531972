"""Shared test plans: short octagons keep rollouts quick.

``SHORT_PLAN`` (2.7 s) for single rollouts; ``TUNING_SHORT_PLAN`` (1.1 s, the tuning plan's
shape) for objectives evaluated many times; ``SWEEP_PLAN`` (3.4 s: the 1 s approach leaves
the observer's steady window of the theorems) for sweeps. ``nominal_run``: one rollout on
``SHORT_PLAN``, shared by the modules that check a run. ``octagon_at_rest`` and
``octagon_moving_start``: the default octagon at 1 ms with and without its start from rest,
planned once per session. ``warp_by_quadrature``: the start ramp integrated numerically.
"""

import functools

import numpy as np

import ladrc_jax as lj

SHORT_PLAN = lj.OctagonPlan(approach_time=0.3, segment_time=0.3, hold_time=0.0)
TUNING_SHORT_PLAN = lj.OctagonPlan(approach_time=0.3, segment_time=0.1, hold_time=0.0)
SWEEP_PLAN = lj.OctagonPlan(approach_time=1.0, segment_time=0.3, hold_time=0.0)


@functools.lru_cache(maxsize=1)
def nominal_run():
    """(arm, ref, Table 1 LADRC gains, Trajectory) of the nominal scenario on ``SHORT_PLAN``,
    simulated once per test session and shared by the modules that check a run."""
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=SHORT_PLAN)
    lad, _ = lj.paper_gains("simulation")
    return arm, ref, lad, lj.simulate(arm, lad, ref, lj.scenario("nominal", plan=SHORT_PLAN))


@functools.lru_cache(maxsize=1)
def octagon_at_rest():
    """The default octagon reference at dt = 1 ms (it starts from rest)."""
    return lj.octagon_reference(lj.ArmParams(), dt=1e-3)


@functools.lru_cache(maxsize=1)
def octagon_moving_start():
    """The default plan without the start ramp: the escape leaves A at the paper's rate."""
    return lj.octagon_reference(lj.ArmParams(), dt=1e-3, plan=lj.OctagonPlan(start_ramp=0.0))


def warp_by_quadrature(t, T):
    """sigma(t), sigma'(t) of the start ramp from the septic step by the trapezoidal rule
    on a fine grid, independent of ``time_warp``."""
    s = np.linspace(0.0, 1.0, 200_001)
    rate = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    area = np.concatenate([[0.0], np.cumsum((rate[1:] + rate[:-1]) / 2 * np.diff(s))]) * T
    inside = t < T
    sigma = np.where(inside, np.interp(np.minimum(t, T), s * T, area), t - T + area[-1])
    return sigma, np.where(inside, np.interp(np.minimum(t, T) / T, s, rate), 1.0)
