"""Shared test plans: short octagons keep rollouts quick.

``SHORT_PLAN`` (2.7 s) for single rollouts; ``TUNING_SHORT_PLAN`` (1.1 s, the tuning plan's
shape) for objectives evaluated many times; ``SWEEP_PLAN`` (3.4 s: the 1 s approach leaves
the observer's steady window of the theorems) for sweeps. ``nominal_run``: one rollout on
``SHORT_PLAN``, shared by the modules that check a run.
"""

import functools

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
