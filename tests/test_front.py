"""The robustness front: the random designs' box, how the named designs and the reference
are scored and compared, the non-dominated set, and its figure. The scorers are replaced by
closed forms here (the command-line tune test scores the front with real rollouts)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import ladrc_jax as lj  # noqa: E402
from tuning import front as fr  # noqa: E402

LAD, PID = lj.paper_gains("simulation")


def _brute_force(track, inv):
    out = []
    for i in range(len(track)):
        beaten = any(track[j] <= track[i] and inv[j] >= inv[i]
                     and (track[j] < track[i] or inv[j] > inv[i]) for j in range(len(track)))
        out.append(np.isfinite(track[i]) and not beaten)
    return np.array(out)


def test_nondominated_matches_a_pairwise_search_ties_included():
    rng = np.random.default_rng(3)
    for _ in range(20):
        track = rng.integers(0, 5, 12).astype(float)  # many ties
        inv = rng.integers(0, 5, 12) / 4
        track[rng.integers(0, 12)] = np.inf  # diverged: never on the front
        np.testing.assert_array_equal(fr.nondominated(track, inv), _brute_force(track, inv))


@pytest.fixture
def scored(monkeypatch):
    """robustness_front with closed-form scores: RMS = 1/wc (mm, all scenarios); 1/Ms falls
    with wo/wc; PID designs score 1 mm and 1/Ms = 0.9."""
    def tracking(arm, g, options, dt, chunk):
        if isinstance(g, lj.PIDGains):
            return np.ones((np.shape(g.kp)[0], 4))
        return np.repeat(np.mean(1.0 / np.asarray(g.wc), axis=1)[:, None], 4, axis=1)

    def robustness(arm, g, dt, eso, plant):
        if isinstance(g, lj.PIDGains):
            return np.full(np.shape(g.kp)[0], 0.9), np.full(np.shape(g.kp)[0], 60.0)
        inv = 1.0 / (1.0 + np.mean(np.asarray(g.wc) / np.asarray(g.wo), axis=1))
        return inv, 90 * inv

    monkeypatch.setattr(fr, "_tracking", tracking)
    monkeypatch.setattr(fr, "_robustness", robustness)
    tuned = LAD._replace(wc=np.asarray(LAD.wc) * 2, wo=np.asarray(LAD.wo) * 3)
    return fr.robustness_front(n=64, seed=1, spread=3.0,
                               named={"Table 1 LADRC": LAD, "tuned LADRC": tuned, "PID": PID})


def test_designs_lie_in_the_box_and_named_ones_follow_the_cloud(scored):
    f = scored
    assert f.names == ("",) * 64 + ("Table 1 LADRC", "tuned LADRC", "PID")
    wc, wo, b0 = (np.asarray(x) for x in (f.gains.wc, f.gains.wo, f.gains.b0))
    for got, ref in ((wc, LAD.wc), (b0, LAD.b0)):
        ratio = got / np.asarray(ref)
        assert np.all((ratio >= 1 / 3 - 1e-12) & (ratio <= 3 + 1e-12))
    assert np.all(wo >= wc)
    assert f.rms_mm.shape == (67, 4) and f.inv_ms.shape == f.pm_deg.shape == (67,)
    np.testing.assert_allclose(f.rms_mm[65], np.mean(1 / (2 * np.asarray(LAD.wc))))
    assert f.rms_mm[66].tolist() == [1.0] * 4 and f.inv_ms[66] == 0.9


def test_beating_the_reference_means_all_four_scenarios_and_robustness(scored):
    f = scored
    ref = f.names.index("Table 1 LADRC")
    want = np.all(f.rms_mm < f.rms_mm[ref], axis=1) & (f.inv_ms > f.inv_ms[ref])
    np.testing.assert_array_equal(f.beats_reference, want)
    assert 0 < want[:64].sum() < 64  # the box holds designs on both sides
    np.testing.assert_array_equal(f.pareto, fr.nondominated(np.mean(f.rms_mm, 1), f.inv_ms))


def test_front_figure_marks_the_named_designs_and_counts_the_winners(scored):
    fig = fr.front_figure(scored)
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        for name in ("Table 1 LADRC", "tuned LADRC", "PID"):
            assert any(lab.startswith(f"{name} (PM ") for lab in labels)
        n = int(scored.beats_reference[:64].sum())
        assert any(t.get_text().startswith(f"{n} of 64 random designs beat") for t in ax.texts)
        assert ax.get_yscale() == "log"
    finally:
        plt.close(fig)

