"""ladrc-jax excite and identify: files written, loadable, and bad logs exit 2 naming why."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.cli import main
from ladrc_jax.excitation import fourier_samples, rest_start
from ladrc_jax.files import load_arm, load_plan
from ladrc_jax.logs import Log, write_log
from ladrc_jax.regressor import PARAM_NAMES, regressor, true_parameters

PI = true_parameters(lj.ArmParams(m1=1.0, m2=0.2), (0.03, 0.01), (0.05, 0.02), (0.02, 0.01))


def _exact_log(q2_moves=True, seconds=6.0):
    """Torques from the regressor along a smooth trajectory (no noise); row k holds the
    torque at t_k + T/2, the middle of the period it is held over."""
    rng = np.random.default_rng(0)
    a, b = rest_start(
        jnp.asarray(rng.normal(0, 0.5, (2, 4))), jnp.asarray(rng.normal(0, 0.5, (2, 4)))
    )
    t = jnp.arange(0.0, seconds, 1e-3)

    def at(times):
        q, qd, qdd = (np.array(v) for v in fourier_samples(3.0, jnp.array([0.1, 0.9]), a, b, times))
        if not q2_moves:
            q[:, 1], qd[:, 1], qdd[:, 1] = 0.9, 0.0, 0.0
        return q, qd, qdd

    tau = np.asarray(regressor(*at(t + 0.5e-3))) @ PI
    return Log(np.asarray(t), at(t)[0], tau, None, 1e-3)


def test_identify_writes_a_loadable_arm_and_its_summary(tmp_path, capsys):
    log = write_log(tmp_path / "log.csv", _exact_log())
    assert main(["identify", str(log), "--out", str(tmp_path / "out")]) == 0
    out = tmp_path / "out"
    arm = load_arm(out / "arm.toml")
    np.testing.assert_allclose(arm.base, PI[:6], rtol=5e-3)
    np.testing.assert_allclose(arm.viscous, PI[6:8], rtol=0.05)
    np.testing.assert_allclose(arm.coulomb, PI[8:10], rtol=0.05)
    s = json.loads((out / "summary.json").read_text())
    assert list(s["parameters"]) == list(PARAM_NAMES)
    assert s["parameters"]["m11"]["value"] == pytest.approx(float(arm.base[0]))
    assert 1.0 <= s["condition_number"] < 1e3
    # b = diag M(theta2)^-1 from the written base coefficients, by NumPy matrix inversion
    m11, m11_c, m12, m22 = np.asarray(arm.base)[:4]
    c2 = np.cos(np.linspace(-np.pi, np.pi, 721))
    M = np.stack(
        [
            [m11 + m11_c * c2, m12 + 0.5 * m11_c * c2],
            [m12 + 0.5 * m11_c * c2, np.full_like(c2, m22)],
        ]
    ).transpose(2, 0, 1)
    b = np.diagonal(np.linalg.inv(M), axis1=1, axis2=2)
    np.testing.assert_allclose(s["b_range"], np.stack([b.min(0), b.max(0)], -1), rtol=1e-9)
    res = np.loadtxt(out / "residuals.csv", delimiter=",", skiprows=1)
    assert res.shape[1] == 7 and np.sqrt(np.mean(res[:, 5:] ** 2)) < 1e-3
    assert (out / "identify.png").stat().st_size > 10_000
    assert "condition number" in capsys.readouterr().out
    from outputs_doc import undocumented

    assert undocumented("identify", out) == []
    assert main(["identify", str(log), "--out", str(out)]) == 2  # not replaced without --force


def test_rank_deficient_log_exits_2_naming_parameters(tmp_path, capsys):
    log = write_log(tmp_path / "still.csv", _exact_log(q2_moves=False))
    assert main(["identify", str(log), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not identifiable" in err and "m22" in err and "viscous2" in err
    assert not (tmp_path / "o" / "arm.toml").exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ("t,q1,q2,tau1\n0,0,0,0\n", "missing column(s) tau2"),
        ("t,q1,q2,tau1,tau2\n0,0,0,0,0\n1,0,0,0,0\n0.5,0,0,0,0\n", "not strictly increasing"),
        ("t,q1,q2,tau1,tau2\n0,0,0,0,0\n0.001,nan,0,0,0\n", "NaN"),
        ("t,q1,q2,tau1,tau2\n" + "".join(f"{i / 1000},0,0,0,0\n" for i in range(300)), "too short"),
    ],
)
def test_bad_logs_exit_2(tmp_path, capsys, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    assert main(["identify", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_excite_writes_a_plan_that_loads(tmp_path, capsys):
    out = tmp_path / "plan.toml"
    # period and harmonics as in test_excitation.py: the compiled cost is shared
    argv = "excite --harmonics 4 --cycles 2 --period 4 --restarts 1 --out".split()
    assert main([*argv, str(out)]) == 0
    ref = load_plan(out, lj.ArmParams(), 1e-3)
    assert ref.t.shape == (8001,)
    assert np.all(np.abs(np.asarray(ref.qd)) <= 3.0) and np.all(np.abs(ref.q) <= 2.6)
    np.testing.assert_allclose(ref.qd[0], 0.0, atol=1e-12)
    assert "condition number" in capsys.readouterr().out
    from outputs_doc import undocumented

    assert undocumented("excite", tmp_path) == []
    assert main([*argv, str(out)]) == 2  # an existing plan is not replaced without --force
