"""A tuning run's figures and report.json, and the printed lines of a design summary, on a
run history with known values (the command-line tune test writes them from a real run)."""

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ladrc_jax as lj  # noqa: E402
from tuning import report as rp  # noqa: E402
from tuning.baselines import SearchResult  # noqa: E402
from tuning.fit import History  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def _history(n=5, rpg=7.0):
    it = np.arange(n + 1, dtype=float)
    wc = np.stack([35.0 * 1.1**it, 30.0 * 1.05**it], axis=-1)
    gains = lj.LADRCGains(wc, 4 * wc, np.full((n + 1, 2), 20.0), np.ones((n + 1, 2, 3)))
    return History(10.0 / (1 + it), gains, np.ones(n + 1), np.zeros((n + 1, 6)),
                   np.ones(n + 1, bool), np.ones(n + 1), np.zeros(n + 1), 3.0 + rpg * it,
                   it, "forward", rpg, "steps", ("wc1",))


def test_objective_figure_puts_the_baseline_on_the_rollout_axis_and_iterations_on_top():
    h = _history()
    base = SearchResult("random", None, 2.0, np.zeros((4, 6)), np.array([9.0, 3.0, 5.0, 2.0]),
                        np.array([9.0, 3.0, 3.0, 2.0]), np.array([7.0, 14.0, 21.0, 28.0]),
                        38.0, 0)
    fig = rp.objective_figure(h, base, "t")
    try:
        ax = fig.axes[0]
        grad, best, search = ax.lines[:3]
        np.testing.assert_array_equal(grad.get_xdata(), h.rollouts)
        np.testing.assert_array_equal(best.get_ydata(), np.minimum.accumulate(h.objective))
        np.testing.assert_array_equal(search.get_ydata(), base.best_so_far)
        assert [t.get_text() for t in ax.get_legend().get_texts()] == [
            "gradient (forward mode)", "gradient, best so far", "random search, best so far"]
        fig.canvas.draw()
        top = ax.child_axes[0]  # the secondary axis: iteration i at 3 + 7 i rollouts
        assert top.get_xlabel() == "iteration"
        np.testing.assert_allclose(top.get_xlim(), (np.array(ax.get_xlim()) - 3.0) / 7.0)
    finally:
        plt.close(fig)


def test_gains_figure_has_one_panel_per_tuned_field_and_both_joints():
    h = _history()
    fig = rp.gains_figure(h)
    try:
        assert [ax.get_ylabel() for ax in fig.axes] == [rp.FIELD_LABELS[f]
                                                        for f in ("wc", "wo", "b0")]
        wc = fig.axes[0].lines
        assert len(wc) == 2
        np.testing.assert_array_equal(wc[1].get_ydata(), h.gains.wc[:, 1])
    finally:
        plt.close(fig)


def test_figures_and_report_are_written_whole(tmp_path):
    h = _history()
    names = rp.write_figures(tmp_path, {"objective.png": rp.objective_figure(h),
                                        "gains.png": rp.gains_figure(h)})
    assert names == ["objective.png", "gains.png"]
    assert all((tmp_path / n).read_bytes()[:8] == PNG for n in names)
    p = rp.write_report(tmp_path, {"objective": np.float32(0.5), "gains": np.arange(2.0),
                                   "worst": float("inf")})
    assert json.loads(p.read_text()) == {"objective": 0.5, "gains": [0.0, 1.0], "worst": None}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["gains.png", "objective.png",
                                                          "report.json"]


def test_design_lines_print_every_scenario_and_margin_with_dashes_for_missing_values():
    margins = {"phase_margin_deg": 47.25, "ms": 1.93, "gain_margin_up_db": 8.0,
               "gain_margin_down_db": None, "delay_margin_s": 0.0021, "noise_to_torque": 812.0}
    d = {"paper_scenarios": {"nominal": {"rms_mm": 0.0512, "max_mm": 0.25},
                             "payload": {"rms_mm": None, "max_mm": None}},
         "margins": {"joint1": margins, "joint2": {**margins, "delay_margin_s": None}},
         "b_range": [[19.0, 21.5], [50.0, 60.0]], "wo_over_wc": [4.0, 4.5]}
    lines = rp.design_lines("tuned", d)
    assert lines[0] == "tuned: tracking RMS/max (mm) nominal 0.051/0.25, payload —/—"
    assert lines[1] == ("  joint1: PM 47.2 deg, Ms 1.93, GM 8.0 / — dB, delay margin 2.10 ms,"
                        " noise->torque 812 N m/rad")
    assert "delay margin — ms" in lines[2]
    assert lines[3].endswith("joint 1 19.00 .. 21.50, joint 2 50.00 .. 60.00 rad/s^2/(N m)")
    assert lines[4] == "  wo/wc 4.0, 4.5"


def test_the_design_envelope_program_serves_another_arm_with_its_own_margins():
    """The envelope's input gains are the design-envelope program's argument: a second arm
    builds no program, and its margins are those of the envelope computed for it."""
    import jax

    from ladrc_jax import margins as mg
    from tuning import cache

    cache.clear()
    built = []
    real = cache._taking_arguments

    def counting(*a):
        built.append(a[0])
        return real(*a)

    cache._taking_arguments = counting
    try:
        lad = lj.as_arrays(lj.paper_gains("simulation")[0])
        arms = [lj.ArmParams(), lj.ArmParams()._replace(armature=(0.012, 0.006))]
        got = [rp._envelope_fn(a, 1e-3, "zoh", "exact")[1](lad) for a in arms]
    finally:
        cache._taking_arguments = real
        cache.clear()
    assert built == ["design envelope"]
    env = mg.envelope(arms[1])  # folded into a program of its own
    want = jax.jit(lambda g: mg.envelope_margins(g, env, 1e-3))(lad)
    for f in ("phase_margin_deg", "ms", "noise_to_torque"):
        np.testing.assert_allclose(np.asarray(getattr(got[1], f)), np.asarray(getattr(want, f)),
                                   rtol=1e-9, err_msg=f)
        assert not np.allclose(np.asarray(getattr(got[0], f)), np.asarray(getattr(got[1], f)),
                               rtol=1e-4), f
