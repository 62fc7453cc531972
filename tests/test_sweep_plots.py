"""Figures of a sweep result: which figures a grid gets, and what each shows (the measured
slopes, the bounds, the stability contour and the note of the fixed axes)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from helpers import synthetic_sweep  # noqa: E402

from tuning import sweep_plots as sp  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"
WO = np.geomspace(125.0, 2000.0, 5)  # rho = wo / 1000 crosses 1; wo >= 1000 diverged
WC = np.array([10.0, 20.0, 40.0])


def test_a_grid_of_wo_and_wc_gets_all_three_figures_and_a_wc_line_one(tmp_path):
    names = sp.write_figures(synthetic_sweep({"wo": WO, "wc": WC}), tmp_path)
    assert names == ["heatmap.png", "observer_error.png", "tracking_error.png"]
    for n in names:
        assert (tmp_path / n).read_bytes()[:8] == PNG
    line = tmp_path / "line"
    line.mkdir()
    assert sp.write_figures(synthetic_sweep({"wc": WC, "payload": [0.5]}), line) == [
        "tracking_error.png"]
    assert sorted(p.name for p in line.iterdir()) == ["tracking_error.png"]


def test_observer_figure_shows_the_measured_slopes_and_the_bound():
    fig = sp.observer_figure(synthetic_sweep({"wo": WO, "wc": WC}))
    try:
        axes = fig.axes
        assert len(axes) == 3 and all(ax.get_xscale() == "log" for ax in axes)
        for i, ax in enumerate(axes):
            labels = [t.get_text() for t in ax.get_legend().get_texts()]
            assert f"joint 1 measured (slope {-(3 - i):.2f})" in labels
            measured, bound = ax.lines[0], ax.lines[1]
            assert len(measured.get_xdata()) == 3  # the diverged points are left out
            np.testing.assert_allclose(bound.get_ydata(), 2 * measured.get_ydata())
        title = fig.get_suptitle()  # the line's fixed wc, and the departure from Theorem 1
        assert r"$\omega_c$ = 20" in title and "outside its assumptions: wo T up to 2" in title
    finally:
        plt.close(fig)


def test_heatmap_draws_the_stability_contour_and_names_the_fixed_axes():
    fig = sp.heatmap_figure(synthetic_sweep({"wo": WO, "payload": [0.5], "wc": WC}))
    try:
        ax = fig.axes[0]
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        legend = [t.get_text() for t in fig.legends[0].get_texts()]
        assert "diverged" in legend and any("rho = 1" in t for t in legend)
        assert "payload" in ax.get_title() and "0.5" in ax.get_title()
        mesh = ax.collections[0].get_array()
        assert np.ma.count_masked(mesh) == 6  # the diverged cells are grey (no colour)
    finally:
        plt.close(fig)
