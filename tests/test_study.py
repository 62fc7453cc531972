"""paper_study: the demo's table as data and its figures, on a short octagon."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.study import study_table

PLAN = lj.OctagonPlan(approach_time=0.5, segment_time=0.3, hold_time=0.0)


@pytest.fixture(scope="module")
def study():
    s = lj.paper_study(plan=PLAN, scenarios=("edge_steps",))
    yield s
    plt.close("all")


def test_results_are_the_rollouts_metrics(study):
    assert set(study.results) == {"edge_steps"}
    arm = lj.ArmParams()
    lad, pid = lj.paper_gains("simulation")
    ref = lj.octagon_reference(arm, plan=PLAN)
    for name, by in study.results.items():
        assert set(by) == {"LADRC", "PID"}
        for label, g in (("LADRC", lad), ("PID", pid)):
            out = lj.simulate(arm, g, ref, lj.scenario(name, plan=PLAN))
            e = np.asarray(out.x - out.x_ref, float)  # independent of metrics.py
            np.testing.assert_allclose(
                by[label]["rms_error_m"], np.sqrt(np.mean(np.sum(e**2, -1))), rtol=1e-6
            )
            assert by[label]["diverged"] is False


def test_figures_name_the_scenario_parameters_and_units(study):
    assert set(study.figures) == {"tracking_edge_steps.png", "error_edge_steps.png"}
    fig = study.figures["tracking_edge_steps.png"]
    assert "0.5 / 0.2 N m" in fig.get_suptitle() and "Fig. 6 (b, d)" in fig.get_suptitle()
    axes = fig.get_axes()
    assert len(axes) == 6  # x, y errors; two torques; two observer errors
    for ax in axes:
        assert "(" in ax.get_ylabel() and ")" in ax.get_ylabel()  # a unit on every axis
    assert all(ax.get_xlabel() == "t (s)" for ax in axes[-2:])
    assert study.config["scenarios"]["edge_steps"] == lj.describe_scenario(
        lj.scenario("edge_steps", plan=PLAN)
    )


def test_table_prints_divergence_as_json_does():
    bad = {k: float("inf") for k in lj.METRIC_KEYS}
    bad.update(diverged=True, diverged_time_s=0.04)
    good = {k: 1e-4 for k in lj.METRIC_KEYS}
    good.update(diverged=False, diverged_time_s=None)
    text = study_table({"nominal": {"LADRC": bad, "PID": good}})
    lad, pid = text.splitlines()[2:]
    assert lad.split()[2:] == ["—"] * 6 + ["true"]
    assert pid.split()[-1] == "false" and "0.1000" in pid
    assert "inf" not in text and "None" not in text and "False" not in text
