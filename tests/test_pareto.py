"""The tracking-vs-effort front: its weight multipliers, its checks, and each member equal to
a separate run with that member's weights."""

import numpy as np
import pytest
from helpers import TUNING_SHORT_PLAN as PLAN

import ladrc_jax as lj
from tuning.fit import fit
from tuning.objective import ObjectiveConfig, make_objective
from tuning.parameterization import parameterization, stability_limit
from tuning.pareto import effort_scales, pareto_front

LAD, _ = lj.paper_gains("simulation")


def test_effort_scales_are_log_spaced_over_the_range():
    np.testing.assert_allclose(effort_scales(3), [0.1, 1.0, 10.0])
    np.testing.assert_allclose(effort_scales(5, 1.0, 16.0), [1, 2, 4, 8, 16])
    assert effort_scales(1).tolist() == [1.0]
    for k in (0, 2.5, -3):
        with pytest.raises(lj.InputError, match="pareto K="):
            effort_scales(k)


def test_pareto_members_equal_separate_runs_with_their_weights():
    obj = make_objective(scenarios=("nominal@0.5",), plan=PLAN,
                         config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")))
    p, lim = parameterization(LAD), stability_limit(obj)
    for bad in ([0.0, 1.0], [np.inf], [-1.0]):
        with pytest.raises(lj.InputError, match="pareto scales="):
            pareto_front(obj, LAD, bad, steps=1, param=p, limit=lim)
    scales = np.array([0.3, 3.0])
    front = pareto_front(obj, LAD, scales, steps=3, mode="forward", param=p, limit=lim,
                         rollouts_per_grad=1.0)
    assert front.history.objective.shape == (4, 2) and front.track_rms_m.shape == (2,)
    for k, s in enumerate(scales):
        w = obj.weights._replace(effort=obj.weights.effort * s,
                                 increment=obj.weights.increment * s)
        h = fit(obj, LAD, steps=3, mode="forward", param=p, limit=lim, weights=w,
                rollouts_per_grad=1.0)
        np.testing.assert_allclose(front.history.theta[:, k], h.theta, rtol=1e-9, atol=1e-12)
    # the member that weighs effort more ends with less torque chatter
    assert front.increment_rms_Nm[1] < front.increment_rms_Nm[0]
    np.testing.assert_array_equal(front.scale, scales)
