"""Identification recovers a non-default arm from a noisy closed-loop log."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TUNING_SHORT_PLAN

import ladrc_jax as lj
from ladrc_jax import scenarios as sc
from ladrc_jax.excitation import FourierPlan, fourier_reference, rest_start
from ladrc_jax.identify import (
    _replay_jacobian,
    centred_torque,
    identified_arm,
    identify,
    least_squares,
    refine,
    replay_errors,
    replay_rms,
    windows,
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


@pytest.fixture(scope="module")
def refined(log):
    """The first 8 s of the log, its least squares and 6 evaluations of the refinement."""
    part = Log(log.t[:8001], log.q[:8001], log.tau[:8001], None, log.dt)
    ls, f = least_squares(part)
    return part, ls, f, refine(ls.pi, part, f, max_nfev=6)


def test_refinement_lowers_replay_error_and_stays_within_tolerance(refined):
    _, _, _, (pi, se, rms0, rms) = refined
    assert rms < rms0
    # closed-loop output error with actuator noise is biased (docs/identification.md): the
    # refined parameters stay near, not nearer, the truth
    err = _rel(pi)
    assert np.all(err[:6] < 0.05) and np.all(err[6:10] < 0.10), err
    assert se.shape == (12,) and np.all(se > 0)


@jax.jit
def _rk4_replay_errors(pi, q0, qd0, tau, y):
    """Independent of the loop engine: RK4 of ``plant_accelerations`` (the log simulator's
    plant) over each window, every torque row held over one 1 ms period, minus ``y``."""
    dt = 1e-3

    def f(x, u):
        return jnp.concatenate([x[2:], plant_accelerations(pi, 0.01, x[:2], x[2:], u)])

    def step(x, u):
        k1 = f(x, u)
        k2 = f(x + dt / 2 * k1, u)
        k3 = f(x + dt / 2 * k2, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + f(x + dt * k3, u))
        return x, x[:2]

    def window(q0, qd0, tau, y):
        return jax.lax.scan(step, jnp.concatenate([q0, qd0]), tau)[1] - y

    return jax.vmap(window)(q0, qd0, tau, y)


def test_engine_replay_and_refinement_equal_an_independent_rk4_replay(refined):
    # the replay runs on the loop engine (replay controller, start with velocity, reducer of
    # the simulation error); an RK4 scan of its own gives the same errors, Jacobian and
    # Levenberg-Marquardt result to round-off
    from scipy.optimize import least_squares as lsq

    part, ls, f, (pi, se, rms0, rms) = refined
    wins = windows(part, f, 0.2, 10.0)
    arrays = tuple(jnp.asarray(a) for a in (wins.q0, wins.qd0, wins.tau, wins.y))
    assert np.all(np.abs(wins.qd0).max(axis=0) > 0.1)  # windows start in motion
    kw = dict(friction_vel=0.01, dt=1e-3)
    err = replay_errors(jnp.asarray(ls.pi), *arrays, **kw)
    want = _rk4_replay_errors(jnp.asarray(ls.pi), *arrays)
    assert float(jnp.max(jnp.abs(want))) > 1e-4  # errors of the size of the noise, not zeros
    np.testing.assert_allclose(np.asarray(err), np.asarray(want), rtol=0, atol=1e-13)

    def resid(p):
        return np.asarray(_rk4_replay_errors(jnp.asarray(p), *arrays)).ravel()

    jac_ref = jax.jit(jax.jacfwd(lambda p: _rk4_replay_errors(p, *arrays).ravel()))
    np.testing.assert_allclose(
        np.asarray(_replay_jacobian(jnp.asarray(ls.pi), *arrays, **kw)),
        np.asarray(jac_ref(jnp.asarray(ls.pi))),
        rtol=1e-9,
        atol=1e-12,
    )
    sol = lsq(
        resid,
        ls.pi,
        jac=lambda p: np.asarray(jac_ref(jnp.asarray(p))),
        method="lm",
        x_scale="jac",
        max_nfev=6,
    )
    np.testing.assert_allclose(pi, sol.x, rtol=1e-10, atol=0)
    np.testing.assert_allclose(rms, np.sqrt(np.mean(sol.fun**2)), rtol=1e-10)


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


def test_gains_tuned_on_the_identified_arm_track_the_true_arm_within_5_percent(log):
    # a short gradient tune (3 iterations, 1.1 s path) on the identified arm, then the tuned
    # gains on a held-out circle (neither the excitation nor the tuning octagon)
    from tuning import ObjectiveConfig, fit, make_objective

    ls, _ = least_squares(log)
    ident = identified_arm(ls.pi, lj.ArmParams())
    true_arm = identified_arm(PI, lj.ArmParams())  # ROD with FRICTION, one compiled rollout
    plan = TUNING_SHORT_PLAN
    obj = make_objective(
        ident,
        ("nominal",),
        plan=plan,
        config=ObjectiveConfig(loop=lj.LoopOptions(integrator="euler")),
    )
    lad, _ = lj.paper_gains()
    h = fit(obj, lad, steps=3, mode="forward")
    assert h.final_objective < 0.9 * h.objective[0]
    tuned = h.final_gains
    moved = [
        np.abs(np.log(np.asarray(getattr(tuned, k)) / getattr(lad, k))) for k in "wc wo b0".split()
    ]
    assert np.max(moved) > 0.05  # the gains left Table 1 (by more than 5 %)
    circle = lj.CirclePlan(period=1.5, approach_time=0.5, hold_time=0.0)
    ref = lj.circle_reference(true_arm, 1e-3, circle)
    default = identified_arm(true_parameters(lj.ArmParams()), lj.ArmParams())  # frictionless
    arms = (true_arm, ident, default)
    rms = [lj.tracking_metrics(lj.simulate(a, tuned, ref))["rms_error_m"] for a in arms]
    assert abs(rms[1] / rms[0] - 1) <= 0.05, rms
    # and it says something about the arm: the default (Table 2) arm in place of the
    # identified one predicts the true arm's tracking at least 5 times worse
    assert abs(rms[1] / rms[0] - 1) < 0.2 * abs(rms[2] / rms[0] - 1), rms


@pytest.mark.slow  # ~2-3 min; the test above covers the same chain by library calls
def test_identify_and_tune_cli_gains_track_the_true_arm_within_5_percent(log, tmp_path):
    # the files' path: log.csv -> ladrc-jax identify -> tune --arm DIR/arm.toml -> gains.toml
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_identify.py"
    spec = importlib.util.spec_from_file_location("ladrc_benchmark_identify", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    tiny = "--approach-time 0.3 --segment-time 0.1 --scenarios nominal --integrator euler"
    chk = bench.tune_on_identified(
        log, identified_arm(PI, lj.ArmParams()), tmp_path, 3, tiny.split()
    )
    assert chk.objective[1] < chk.objective[0]
    assert chk.moved() > 0.05
    assert abs(chk.ratio("tuned") - 1) <= 0.05, chk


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
