"""Outputs of an identification: the summary's fields and its printed table, and the replay
CSV's columns (measured, model, their difference), on an identification with known values
(tests/test_identify.py identifies real logs)."""

from types import SimpleNamespace

import numpy as np

import ladrc_jax as lj
from ladrc_jax import identify_report as ir
from ladrc_jax.logs import Log
from ladrc_jax.regressor import PARAM_NAMES, PARAM_UNITS

N = len(PARAM_NAMES)


def _identification():
    pi = np.linspace(0.1, 1.2, N)
    pi[3] = 0.0  # a parameter identified as zero has no relative error
    ls = SimpleNamespace(pi=pi * 1.01, se=np.full(N, 0.02), condition=123.4, rows=900,
                         residual_rms=np.array([0.011, 0.022]))
    return SimpleNamespace(pi=pi, se=np.full(N, 0.01), ls=ls, window=0.5,
                           replay_rms_ls=2e-4, replay_rms=1e-4, friction_vel=0.05)


def _log(n=5):
    t = np.arange(n) * 1e-3
    return Log(t, np.stack([t, -t], axis=1), np.zeros((n, 2)), None, 1e-3)


def test_summary_reports_each_parameter_with_its_errors_and_units():
    s = ir.summary(_identification(), _log(), lj.ArmParams())
    assert list(s["parameters"]) == list(PARAM_NAMES)
    p = s["parameters"][PARAM_NAMES[1]]
    assert p["unit"] == PARAM_UNITS[1] and p["se"] == 0.01
    assert np.isclose(p["se_percent"], 100 * 0.01 / 0.2) and np.isclose(p["least_squares"], 0.202)
    assert s["parameters"][PARAM_NAMES[3]]["se_percent"] is None
    assert s["log"] == {"samples": 5, "dt_s": 1e-3, "duration_s": 0.004}
    assert s["lengths_m"] == [float(lj.ArmParams().l1), float(lj.ArmParams().l2)]
    lines = ir.summary_lines({**s, "b_range": [[19.0, 21.0], [50.0, 60.0]]})
    assert len(lines) == 1 + N + 3
    assert lines[1 + 3].split()[3] == "—"  # the zero parameter's relative error
    assert "condition number (normalised regressor) 123;" in lines[-3]
    assert lines[-2].endswith("least squares 0.2000 mrad, final 0.1000 mrad")
    assert lines[-1].startswith("b(theta2) range: joint 1 19.00 .. 21.00")


def test_residual_csv_holds_measured_model_and_their_difference(tmp_path, monkeypatch):
    log = _log()
    model = log.q[1:] + 1e-3  # the replay of samples 1..4, 1 mrad off
    monkeypatch.setattr(ir, "_replayed", lambda res, lg, f, cutoff: (np.arange(1, 5), model,
                                                                      lg.q[1:]))
    path = ir.write_residuals(tmp_path / "r.csv", _identification(), log, None)
    head, *rows = path.read_text().splitlines()
    assert head == "t,q1,q2,q1_sim,q2_sim,e1,e2" and len(rows) == 4
    data = np.loadtxt(rows, delimiter=",")
    np.testing.assert_allclose(data[:, 0], log.t[1:])
    np.testing.assert_allclose(data[:, 1:3], log.q[1:])
    np.testing.assert_allclose(data[:, 3:5], model)
    np.testing.assert_allclose(data[:, 5:], -1e-3, rtol=1e-6)
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]
