"""ladrc_jax.export: the exported controllers reproduce simulate's torque; the python-control
systems are the loops ladrc_jax.margins analyses."""

import json
import sys

import jax
import numpy as np
import pytest
from helpers import SHORT_PLAN as SHORT

import ladrc_jax as lj
from ladrc_jax import export as ex
from ladrc_jax import margins as mg
from ladrc_jax.io import json_safe

ARM = lj.ArmParams()
DT = 1e-3
LAD, PID = lj.paper_gains("simulation")


@pytest.fixture(scope="module")
def ref():
    return lj.octagon_reference(ARM, dt=DT, plan=SHORT)


_runs = {}


def run(ref, gains, eso="zoh", name="nominal"):
    key = (type(gains).__name__, eso, name)
    if key not in _runs:
        out = lj.simulate(ARM, gains, ref, lj.scenario(name, plan=SHORT), dt=DT, eso=eso)
        assert not bool(out.diverged)
        _runs[key] = out
    return _runs[key]


def signals(ref, out):
    return np.asarray(out.y), np.asarray(ref.q), np.asarray(ref.qd), np.asarray(ref.qdd)


# ------------------------------------------------------------------ difference equations


@pytest.mark.parametrize("eso", lj.ESO_METHODS)
def test_difference_equations_reproduce_simulate(ref, eso):
    out = run(ref, LAD, eso)
    u_sim = np.asarray(out.u)
    c = ex.difference_equations(LAD, DT, eso)
    y, r, rd, rdd = signals(ref, out)
    np.testing.assert_allclose(ex.run_difference_equations(c, y, r, rd, rdd), u_sim,
                               rtol=0, atol=1e-9)
    # the transfer-function form has the controller's integrator (a pole at z = 1) and
    # coefficients ~3e3 acting on angles ~1 rad: rounding accumulates to ~1e-8 N m over 2700
    # samples, whatever the torque's size (5e-8 N m bounds it)
    scale = 500.0
    np.testing.assert_allclose(ex.run_transfer_functions(c, y, r, rd, rdd), u_sim,
                               rtol=0, atol=1e-10 * scale)
    # the start at rest at y_0: shifting y and r by a constant changes no torque
    np.testing.assert_allclose(ex.run_difference_equations(c, y + 0.3, r + 0.3, rd, rdd),
                               u_sim, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ex.run_transfer_functions(c, y + 0.3, r + 0.3, rd, rdd), u_sim,
                               rtol=0, atol=1e-10 * scale)


def test_difference_equations_feed_the_applied_torque_to_the_observer(ref):
    out = run(ref, LAD, "zoh", "saturated")  # hard limits 3 / 1 N m
    u_sim = np.asarray(out.u)
    umax = np.array([3.0, 1.0])
    assert np.any(np.abs(u_sim) >= umax - 1e-12)  # it does saturate
    c = ex.difference_equations(LAD, DT, "zoh")
    law = ex.run_difference_equations(c, *signals(ref, out), u_applied=u_sim)
    np.testing.assert_allclose(np.clip(law, -umax, umax), u_sim, rtol=0, atol=1e-9)
    free = ex.run_difference_equations(c, *signals(ref, out))  # the unsaturated assumption
    assert np.abs(np.clip(free, -umax, umax) - u_sim).max() > 1e-3


def test_difference_equations_are_plain_float64_numbers():
    c = ex.difference_equations(LAD, DT, "euler")
    assert c["order"] == "current" and c["dt"] == DT and c["eso"] == "euler"
    assert {"Phi", "Gamma_u", "Gamma_y", "Kz", "Kr", "tf.den", "tf.num.y"} <= set(c["units"])
    assert len(c["joints"]) == 2
    for j, jc in enumerate(c["joints"]):
        assert jc["Phi"].shape == (3, 3) and jc["Phi"].dtype == np.float64
        for k in ("Gamma_u", "Gamma_y", "Kz", "Kr"):
            assert jc[k].shape == (3,) and jc[k].dtype == np.float64
        wc, b0 = float(LAD.wc[j]), float(LAD.b0[j])
        np.testing.assert_allclose(jc["Kr"], [wc**2 / b0, 2 * wc / b0, 1 / b0])
        np.testing.assert_allclose(jc["Kz"], -jc["Kr"])
        tf = jc["tf"]
        assert tf["den"][0] == 1.0 and len(tf["den"]) == 4
        assert set(tf["num"]) == {"y", "r", "rd", "rdd"}
        assert all(isinstance(v, float) for v in tf["den"] + tf["num"]["y"])
        # u/y has the integrator: den(1) = 0, and the law's static gain to r cancels y's
        assert abs(sum(tf["den"])) < 1e-12
        assert sum(tf["num"]["y"]) == pytest.approx(-sum(tf["num"]["r"]), rel=1e-9)
    json.dumps(json_safe(c), allow_nan=False)
    assert ex.difference_equations(LAD, DT, "euler_delayed")["order"] == "delayed"


def test_difference_equations_refuse_pid_and_bad_eso():
    with pytest.raises(TypeError, match="LADRCGains"):
        ex.difference_equations(PID, DT)
    with pytest.raises(ValueError, match="eso"):
        ex.difference_equations(LAD, DT, "rk4")


# ------------------------------------------------------------------ python-control

try:
    import control as ct
except ImportError:  # the difference-equation tests above run without it
    ct = None
needs_control = pytest.mark.skipif(ct is None, reason="python-control is not installed")


@needs_control
@pytest.mark.parametrize("gains,eso", [(LAD, "zoh"), (LAD, "euler_delayed"), (PID, "zoh")],
                         ids=["ladrc_zoh", "ladrc_euler_delayed", "pid"])
def test_two_dof_controller_reproduces_simulate(ref, gains, eso):
    out = run(ref, gains, eso)
    y, r, rd, rdd = signals(ref, out)
    for j in range(2):
        sys_c = ex.controller_to_control(gains, j, DT, eso)
        assert sys_c.input_labels == ["y", "r", "rd", "rdd"] and sys_c.output_labels == ["u"]
        U = np.stack([y[:, j], r[:, j], rd[:, j], rdd[:, j]])
        resp = ct.forced_response(sys_c, T=np.asarray(ref.t), U=U)
        np.testing.assert_allclose(np.squeeze(resp.outputs), np.asarray(out.u)[:, j], rtol=0,
                                   atol=1e-9)


@needs_control
@pytest.mark.parametrize("gains,eso", [(LAD, "zoh"), (LAD, "euler"), (LAD, "euler_delayed"),
                                       (PID, "zoh")],
                         ids=["ladrc_zoh", "ladrc_euler", "ladrc_euler_delayed", "pid"])
def test_feedback_plant_and_loop_are_the_margins_loop(gains, eso):
    j, b = 1, 40.0
    sys = ex.to_control(gains, j, b, DT, eso)
    assert set(sys) == {"controller", "feedback", "plant", "loop"}
    assert all(s.dt == DT for s in sys.values())
    loop = mg.joint_loop(gains, j, b, DT, eso)
    omega = np.geomspace(1.0, np.pi / DT * 0.999, 40)
    resp = {k: np.asarray(v) for k, v in jax.jit(mg.frequency_response)(loop, omega).items()}
    z = np.exp(1j * omega * DT)
    for name, key in (("feedback", "C"), ("plant", "P"), ("loop", "L")):
        np.testing.assert_allclose(sys[name](z), resp[key], rtol=1e-8, err_msg=name)
    # the feedback part is the controller's y column
    np.testing.assert_allclose(sys["controller"][0, 0](z), resp["C"], rtol=1e-8)
    # negative unity feedback around the loop is the closed loop of margins
    m = jax.jit(mg.joint_margins, static_argnums=(1, 3, 4))(gains, j, b, DT, eso)
    radius = np.max(np.abs(ct.feedback(sys["loop"], 1).poles()))
    assert radius == pytest.approx(float(m.radius), rel=1e-6)


def test_python_control_is_optional(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ImportError
    for call in (lambda: ex.to_control(LAD, 0, 20.0, DT),
                 lambda: ex.controller_to_control(PID, 1, DT),
                 lambda: ex.plant_to_control(20.0, DT)):
        with pytest.raises(ImportError, match=r'pip install "ladrc-jax\[control\]"'):
            call()
    # the numbers need no python-control
    A, B, C, D = ex.controller_matrices(LAD, 0, DT)
    assert B.shape == (3, 4) and D.shape == (1, 4)
    assert ex.difference_equations(LAD, DT)["joints"][0]["Phi"].shape == (3, 3)


def test_bad_joint_and_plant_are_refused():
    with pytest.raises(ValueError, match="joint"):
        ex.controller_matrices(LAD, 2, DT)
    with pytest.raises(ValueError, match="plant"):
        ex.plant_matrices(20.0, DT, "rk4")


def test_numbers_are_float64_when_jax_runs_in_float32():
    want = ex.difference_equations(LAD, DT, "zoh")
    with jax.enable_x64(False):
        assert jax.numpy.asarray(1.0).dtype == np.float32
        got = ex.difference_equations(LAD, DT, "zoh")
    for jw, jg in zip(want["joints"], got["joints"], strict=True):
        for k in ("Phi", "Gamma_u", "Gamma_y", "Kz", "Kr"):
            assert jg[k].dtype == np.float64
            np.testing.assert_array_equal(jg[k], jw[k])
        assert jg["tf"] == jw["tf"]
