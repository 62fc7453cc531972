"""Closed-loop rollouts: the paper's claims, divergence reporting, gradients, vmap, caching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SHORT_PLAN

import ladrc_jax as lj
from ladrc_jax.rollout import _rollout

ARM = lj.ArmParams()
DEMO = ("nominal", "payload", "corner_steps", "edge_steps")


@pytest.fixture(scope="module")
def ref():
    return lj.octagon_reference(ARM)


@pytest.fixture(scope="module")
def short_ref():
    return lj.octagon_reference(ARM, plan=SHORT_PLAN)


def _batch_metrics(gains, ref, **kw):
    scen = lj.stack_scenarios([lj.scenario(n) for n in DEMO])
    out = jax.vmap(lambda s: lj.simulate(ARM, gains, ref, s, **kw))(scen)
    return lj.tracking_metrics(out)


@pytest.mark.parametrize("integrator", ["rk4", "euler", "semi_implicit"])
def test_ladrc_beats_pid_in_every_paper_scenario(ref, integrator):
    """Table 1 gains, default arm: LADRC beats PID in RMS and max error (the paper's claim)."""
    lad, pid = lj.paper_gains()
    m_pid = _batch_metrics(pid, ref, integrator=integrator)
    assert not m_pid["diverged"].any()
    for eso in lj.ESO_METHODS:
        m = _batch_metrics(lad, ref, integrator=integrator, eso=eso)
        assert not m["diverged"].any()
        assert np.all(m["rms_error_m"] < m_pid["rms_error_m"]), (eso, m["rms_error_m"])
        assert np.all(m["max_error_m"] < m_pid["max_error_m"]), (eso, m["max_error_m"])
        assert np.all(m["rms_error_m"] < 0.5e-3)  # sub-millimetre tracking


def test_bare_arm_with_rk4_plant_is_reported_diverged(ref):
    """Without armature, Table 1's b0_2 = 55 is ~10x too small: the loop is unstable."""
    lad, _ = lj.paper_gains()
    out = lj.simulate(lj.ArmParams(armature=(0.0, 0.0)), lad, ref, integrator="rk4")
    m = lj.tracking_metrics(out)
    assert m["diverged"] is True
    assert 0 < m["diverged_time_s"] < 1.0
    assert m["rms_error_m"] == np.inf and m["max_torque_Nm"] == np.inf
    assert not any(isinstance(v, float) and np.isnan(v) for v in m.values())
    assert all(np.all(np.isfinite(np.asarray(a))) for a in (out.q, out.qd, out.u, out.eso))
    assert float(lj.tracking_loss(out)) == np.inf
    # the semi-implicit Euler plant hides the instability (a numerical artefact)
    semi = lj.simulate(lj.ArmParams(armature=(0.0, 0.0)), lad, ref, integrator="semi_implicit")
    assert not bool(semi.diverged)


def test_disturbance_pulses_deviate_and_recover(ref):
    lad, pid = lj.paper_gains()
    t = np.asarray(ref.t)
    during, after = (t >= 2.0) & (t < 2.3), (t >= 3.0) & (t < 3.3)
    for g in (lad, pid):
        base = lj.simulate(ARM, g, ref, lj.scenario("nominal"))
        hit = lj.simulate(ARM, g, ref, lj.scenario("corner_steps"))
        dev = np.linalg.norm(np.asarray(hit.x - base.x), axis=1)
        assert dev[during].max() > 0.2e-3  # visible: > 0.2 mm
        assert dev[after].max() < 0.15 * dev[during].max()  # and recovers


@pytest.mark.parametrize("scen", ["nominal", "payload"])
def test_eso_third_state_tracks_true_total_disturbance(ref, scen):
    lad, _ = lj.paper_gains()
    out = lj.simulate(ARM, lad, ref, lj.scenario(scen))
    z3, f = np.asarray(out.eso[1000:, :, 2]), np.asarray(out.f_true[1000:])
    rms_err = np.sqrt(np.mean((z3 - f) ** 2, axis=0))
    rms_f = np.sqrt(np.mean(f**2, axis=0))
    assert np.all(rms_err < 0.02 * rms_f), (rms_err, rms_f)


def test_f_true_is_plant_acceleration_minus_b0_u(short_ref):
    lad, _ = lj.paper_gains()
    scen = lj.scenario("payload")
    out = lj.simulate(ARM, lad, short_ref, scen)
    qdd = lj.forward_dynamics(lj.plant_arm(ARM, scen), out.q, out.qd, out.u + out.d)
    np.testing.assert_allclose(out.f_true, qdd - lad.b0 * out.u, rtol=1e-10, atol=1e-8)


def test_rk4_substeps_converge(short_ref):
    lad, _ = lj.paper_gains()
    q1, q4, q16 = (np.asarray(lj.simulate(ARM, lad, short_ref, substeps=n).q) for n in (1, 4, 16))
    d1, d4 = np.abs(q1 - q16).max(), np.abs(q4 - q16).max()
    assert d1 < 1e-6  # one RK4 step per 1 ms period is already accurate
    # fourth order: 4x finer is ~256x closer, down to the float64 round-off floor (~1e-13 rad
    # over this run; with the smooth reference one step per period is already at 1e-12)
    assert d4 < max(d1 / 50, 1e-13)


def _loss(arm, ref, scen):
    def f(wc, wo, b0):
        g = lj.LADRCGains(wc=wc, wo=wo, b0=b0, alpha=jnp.array([3.0, 3.0, 1.0]))
        return lj.tracking_loss(lj.simulate(arm, g, ref, scen))
    return f


def test_gradient_matches_central_finite_differences(short_ref):
    scen = lj.scenario("corner_steps", **lj.pulses([0.9, 1.5], duration=0.2))
    f = jax.jit(_loss(ARM, short_ref, scen))
    lad, _ = lj.paper_gains()
    x = (lad.wc, lad.wo, lad.b0)
    grads = jax.grad(f, argnums=(0, 1, 2))(*x)
    for i, g in enumerate(grads):
        for j in range(2):
            h = 1e-5 * float(x[i][j])
            plus = [a.at[j].add(h) if k == i else a for k, a in enumerate(x)]
            minus = [a.at[j].add(-h) if k == i else a for k, a in enumerate(x)]
            fd = (float(f(*plus)) - float(f(*minus))) / (2 * h)
            assert abs(float(g[j]) - fd) <= 1e-4 * abs(fd), (i, j, float(g[j]), fd)


def test_vmap_over_gains_equals_loop(short_ref):
    lad, _ = lj.paper_gains()
    scales = jnp.array([0.6, 1.0, 1.4])
    batch = lad._replace(wc=lad.wc * scales[:, None], wo=jnp.tile(lad.wo, (3, 1)),
                         b0=jnp.tile(lad.b0, (3, 1)), alpha=jnp.tile(lad.alpha, (3, 1)))
    out = jax.vmap(lambda g: lj.simulate(ARM, g, short_ref))(batch)
    for i in range(3):
        single = lj.simulate(ARM, lad._replace(wc=lad.wc * scales[i]), short_ref)
        np.testing.assert_allclose(out.q[i], single.q, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(out.u[i], single.u, rtol=1e-9, atol=1e-10)


def test_changing_only_values_does_not_recompile(short_ref):
    lad, pid = lj.paper_gains()
    lj.simulate(ARM, lad, short_ref, lj.scenario("nominal"))
    size = _rollout._cache_size()
    lj.simulate(ARM._replace(payload=0.3), lad._replace(wc=lad.wc * 1.1), short_ref,
                lj.scenario("nominal", noise_std=(1e-4, 1e-4), seed=3))
    lj.simulate(ARM, lad._replace(b0=lad.b0 * 0.9), short_ref, lj.scenario("payload"))
    assert _rollout._cache_size() == size
    # a static option no other test uses (so the program cannot be cached already): compiles
    lj.simulate(ARM, lad, short_ref, lj.scenario("nominal"), diverge_threshold=2.71828)
    assert _rollout._cache_size() == size + 1


def test_noise_is_deterministic_per_key(short_ref):
    lad, _ = lj.paper_gains()
    a = lj.simulate(ARM, lad, short_ref, lj.scenario("noisy", seed=1))
    b = lj.simulate(ARM, lad, short_ref, lj.scenario("noisy", seed=1))
    c = lj.simulate(ARM, lad, short_ref, lj.scenario("noisy", seed=2))
    np.testing.assert_array_equal(a.u, b.u)
    assert np.abs(np.asarray(a.u - c.u)).max() > 1e-3
    noise = np.asarray(a.y - a.q)
    assert 1.5e-4 < noise.std() < 2.5e-4


def test_saturation_limits_applied_torque(short_ref):
    lad, pid = lj.paper_gains()
    for g in (lad, pid):
        out = lj.simulate(ARM, g, short_ref, lj.scenario("saturated", u_max=(0.8, 0.3)))
        assert np.all(np.abs(np.asarray(out.u)) <= np.array([0.8, 0.3]) + 1e-12)


@pytest.mark.parametrize("kw,pattern", [
    ({"dt": 2e-3}, "dt=0.002 is not allowed; the reference is sampled every 0.001"),
    ({"dt": 0.0}, r"dt=0.0 is out of range"),
    ({"integrator": "ode45"}, "integrator='ode45'"),
    ({"eso": "rk"}, "eso='rk'"),
    ({"substeps": 0}, "substeps=0"),
])
def test_bad_simulate_arguments(short_ref, kw, pattern):
    lad, _ = lj.paper_gains()
    with pytest.raises(ValueError, match=pattern):
        lj.simulate(ARM, lad, short_ref, **kw)


def test_zoh_requires_binomial_alpha(short_ref):
    lad, _ = lj.paper_gains()
    odd = lad._replace(alpha=jnp.array([4.0, 5.0, 1.5]))
    with pytest.raises(ValueError, match="alpha=.*eso='zoh'"):
        lj.simulate(ARM, odd, short_ref)
    assert not bool(lj.simulate(ARM, odd, short_ref, eso="euler").diverged)


def test_arm_friction_and_offset_act_like_the_scenarios(short_ref):
    """The arm's own viscous / Coulomb friction is the scenario's friction, and its torque
    offset is a disturbance held from t = 0; both add to what the scenario has."""
    lad, _ = lj.paper_gains()
    fr = dict(viscous=(0.02, 0.01), coulomb=(0.05, 0.02))
    by_scen = lj.simulate(ARM, lad, short_ref, lj.scenario("nominal", **fr))
    by_arm = lj.simulate(ARM._replace(**fr), lad, short_ref)
    np.testing.assert_allclose(by_arm.q, by_scen.q, rtol=0, atol=1e-13)
    half = {k: tuple(np.asarray(v) / 2) for k, v in fr.items()}
    both = lj.simulate(ARM._replace(**half), lad, short_ref, lj.scenario("nominal", **half))
    np.testing.assert_allclose(both.q, by_scen.q, rtol=0, atol=1e-13)
    off = (0.3, -0.1)
    held = lj.scenario("nominal", dist_t=[0.0], dist_len=[1e9], dist_amp=[off])
    by_dist = lj.simulate(ARM, lad, short_ref, held)
    by_off = lj.simulate(ARM._replace(tau_offset=off), lad, short_ref)
    np.testing.assert_allclose(by_off.q, by_dist.q, rtol=0, atol=1e-13)
    assert np.abs(np.asarray(by_off.q - lj.simulate(ARM, lad, short_ref).q)).max() > 1e-6
