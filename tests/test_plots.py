"""Rollout figures: pulses found in d(t), the log-error axis, the observer row."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import ladrc_jax as lj
from ladrc_jax.plots import error_figure, pulse_spans, tracking_figure

PLAN = lj.OctagonPlan(approach_time=0.5, segment_time=0.3, hold_time=0.0)


def test_pulse_spans_match_the_scenario_table():
    dt = 1e-3
    scen = lj.scenario("corner_steps", plan=PLAN)
    t = np.arange(0, PLAN.duration(), dt)
    d = np.stack([np.asarray(lj.disturbance(scen, tk)) for tk in t])
    spans = pulse_spans(t, d)
    np.testing.assert_allclose([a for a, _ in spans], scen.dist_t, atol=dt)
    np.testing.assert_allclose([b - a for a, b in spans], scen.dist_len, atol=2 * dt)
    assert pulse_spans(t, np.zeros_like(d)) == []


def test_figures_of_pid_only_runs_and_the_log_error_floor():
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, plan=PLAN)
    out = lj.simulate(arm, lj.paper_gains()[1], ref)
    fig = tracking_figure({"PID": out})
    assert len(fig.get_axes()) == 4  # no observer row without an observer
    fig2 = error_figure({"PID": out})
    err = np.linalg.norm(np.asarray(out.x - out.x_ref), axis=-1) * 1e3
    assert err[0] < 1e-6  # the run starts on the reference ...
    lo = fig2.get_axes()[0].get_ylim()[0]
    assert lo > 1e-3 * np.median(err)  # ... and that zero does not set the axis bottom
    assert lo < np.percentile(err[err > 0], 5)
    plt.close("all")
