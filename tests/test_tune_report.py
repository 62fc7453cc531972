"""Pieces of a tuning run's report: when the gradient first reached a value, relative drops,
the headline and the robustness front's summary (the command-line tune test checks the whole
report of a real run)."""

import numpy as np

import ladrc_jax as lj
from tuning import tune_report as tr
from tuning.front import Front


def test_first_below_and_drop():
    assert tr.first_below([5.0, 4.0, 2.0, 1.0], 2.0) == 2
    assert tr.first_below([5.0, 4.0], 1.0) is None
    assert tr.drop(4.0, 1.0) == 0.75 and tr.drop(4.0, 5.0) == -0.25
    assert tr.drop(0.0, 1.0) is None and tr.drop(np.inf, 1.0) is None
    assert tr.drop(2.0, np.nan) is None


def _design(pm, ms, rms):
    m = {"joint1": {"phase_margin_deg": pm[0], "ms": ms[0]},
         "joint2": {"phase_margin_deg": pm[1], "ms": ms[1]}}
    return {"margins": m, "paper_scenarios": {"payload": {"rms_mm": rms}}}


def test_headline_gives_the_worst_joint_and_says_unstable_or_diverged():
    h = tr.headline({"paper": _design([34.2, 32.05], [1.7, 1.81], 0.4321),
                     "final": _design([None, 50.0], [None, 1.5], None)})
    assert h == ("paper gains: payload RMS 0.432 mm, worst PM 32.0 deg, worst Ms 1.81; tuned:"
                 " payload RMS diverged, worst PM unstable, worst Ms —")


def test_front_summary_counts_designs_against_table_1():
    rms = np.array([[1.0] * 4, [2.0] * 4, [0.5, 0.5, 0.5, 3.0], [0.9] * 4, [1.5] * 4])
    inv = np.array([0.6, 0.3, 0.7, 0.4, 0.0])
    names = ("", "", "", "", "Table 1 LADRC")
    g = lj.LADRCGains(*(np.ones((5, 2)),) * 3, np.ones((5, 2, 3)))
    beats = np.all(rms < rms[4], axis=1) & (inv > inv[4])
    f = Front(g, names, rms, inv, 60 * inv, np.array([True, False, True, False, False]), beats)
    d = tr.front_dict(f)
    assert d["random_designs"] == 4 and d["stable_designs"] == 4
    # designs 0 and 3 track better in all four scenarios; 2 loses in one
    assert d["beat_table1_tracking_all_4"] == 2 and d["max_inv_ms_of_those"] == 0.6
    assert d["beat_table1_tracking_all_4_and_inv_ms"] == 2
    assert d["named"] == {"Table 1 LADRC": {"rms_mm": [1.5] * 4, "inv_ms": 0.0,
                                            "min_phase_margin_deg": 0.0}}
    assert [p["inv_ms"] for p in d["nondominated"]] == [0.6, 0.7]
