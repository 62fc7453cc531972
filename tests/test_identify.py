"""Identification recovers a non-default arm from a noisy closed-loop log."""

import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import scenarios as sc
from ladrc_jax.excitation import FourierPlan, fourier_reference, rest_start
from ladrc_jax.identify import (
    centred_torque,
    identified_arm,
    identify,
    least_squares,
    refine,
    replay_rms,
)
from ladrc_jax.logs import Log, LogError, TrueArm, plant_accelerations, simulated_log
from ladrc_jax.regressor import regressor, true_parameters

ROD = lj.ArmParams(m1=1.1, m2=0.22, armature=(0.012, 0.011))
FRICTION = dict(viscous=(0.04, 0.02), coulomb=(0.10, 0.04), tau_offset=(0.05, -0.03))
PI = true_parameters(ROD, **FRICTION)


@pytest.fixture(scope="module")
def log():
    plan = FourierPlan(
        5.0,
        12,
        np.array([0.0, 0.6]),
        np.array([[-1.44, 0.12, 0.1, 0.61, 0.62], [-0.57, 0.41, 0.11, -0.24, 0.28]]),
        np.array([[-0.14, 0.59, -0.17, 0.37, -0.41], [1.0, -0.57, -0.86, 0.64, 0.03]]),
    )
    a, b = rest_start(jnp.asarray(plan.a), jnp.asarray(plan.b))
    plan = plan._replace(a=np.asarray(a), b=np.asarray(b))
    ref = fourier_reference(plan, dt=1e-3)
    _, pid = lj.paper_gains()
    return simulated_log(TrueArm(PI), pid, ref, noise_std=1e-4, torque_noise=0.02, seed=1)


def _rel(est):
    return np.abs(est - PI) / np.abs(PI)


def test_least_squares_recovers_base_within_2_and_friction_within_10_percent(log):
    ls, _ = least_squares(log)
    err = _rel(ls.pi)
    assert np.all(err[:6] < 0.02), err[:6]
    assert np.all(err[6:10] < 0.10), err[6:10]
    assert np.all(np.abs(ls.pi[10:] - PI[10:]) < 0.005)  # offsets within 5 mN m
    # the standard errors are of the size of the actual errors, not orders smaller
    assert np.median(np.abs(ls.pi - PI) / ls.se) < 3


def test_short_windows_replay_near_noise_while_open_loop_replay_drifts(log):
    _, f = least_squares(log)
    short = replay_rms(PI, log, f, window=0.2)
    long = replay_rms(PI, log, f, window=8.0)
    assert short < 2e-3
    assert long > 3 * short


def test_refinement_lowers_replay_error_and_stays_within_tolerance(log):
    part = Log(log.t[:8001], log.q[:8001], log.tau[:8001], None, log.dt)
    ls, f = least_squares(part)
    pi, se, rms0, rms = refine(ls.pi, part, f, max_nfev=6)
    assert rms < rms0
    # closed-loop output error with actuator noise is biased (docs/identification.md): the
    # refined parameters stay near, not nearer, the truth
    err = _rel(pi)
    assert np.all(err[:6] < 0.05) and np.all(err[6:10] < 0.10), err
    assert se.shape == (12,) and np.all(se > 0)


def test_rank_deficient_log_names_the_parameters():
    t = np.arange(0, 6, 1e-3)
    q = np.stack([0.8 * np.sin(2 * t) + 0.3 * np.sin(5 * t), np.full_like(t, 0.7)], -1)
    qd = np.gradient(q, 1e-3, axis=0)
    qdd = np.gradient(qd, 1e-3, axis=0)
    tau = np.asarray(regressor(q, qd, qdd)) @ PI
    with pytest.raises(LogError, match="not identifiable") as exc:
        identify(Log(t, q, tau, None, 1e-3))
    named = str(exc.value).split("not identifiable: ")[1]
    for name in ("m22", "viscous2", "coulomb2"):
        assert name in named
    assert "a4" not in named


def test_identified_arm_is_the_plant_of_the_rollout():
    arm = identified_arm(PI, lj.ArmParams())
    rng = np.random.default_rng(0)
    q, qd, u = (rng.uniform(-2, 2, (30, 2)) for _ in range(3))
    fric = sc.friction_model(sc.scenario("nominal"), arm)
    want = lj.forward_dynamics(arm, q, qd, u - fric(qd))
    rod_arm = lj.as_arrays(ROD._replace(**FRICTION))
    rod = lj.forward_dynamics(
        rod_arm, q, qd, u - sc.friction_model(sc.scenario("nominal"), rod_arm)(qd)
    )
    np.testing.assert_allclose(want, rod, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        plant_accelerations(jnp.asarray(PI), 0.01, q, qd, u), want, rtol=1e-12, atol=1e-12
    )


def test_identified_arm_predicts_true_arm_tracking_within_5_percent(log):
    ls, _ = least_squares(log)
    true_arm = identified_arm(PI, lj.ArmParams())  # ROD with FRICTION, one compiled rollout
    ident = identified_arm(ls.pi, lj.ArmParams())
    plan = lj.OctagonPlan(approach_time=0.5, segment_time=0.5, hold_time=0.0)
    ref = lj.octagon_reference(true_arm, plan=plan)
    lad, _ = lj.paper_gains()
    rms = [lj.tracking_metrics(lj.simulate(a, lad, ref))["rms_error_m"] for a in (true_arm, ident)]
    assert abs(rms[1] - rms[0]) < 0.05 * rms[0], rms


def test_centred_torque_is_what_the_second_difference_of_a_held_input_sees():
    # double integrator under a zero-order-held input: exact samples, independent of the model
    rng = np.random.default_rng(5)
    T, u = 1e-3, rng.normal(size=(400, 2))
    q, v = np.zeros((401, 2)), np.zeros((401, 2))
    for k in range(400):
        q[k + 1] = q[k] + T * v[k] + 0.5 * T**2 * u[k]
        v[k + 1] = v[k] + T * u[k]
    second = (q[2:] - 2 * q[1:-1] + q[:-2]) / T**2  # at t_1 .. t_399
    np.testing.assert_allclose(second, centred_torque(u)[1:400], rtol=1e-8, atol=1e-8)
