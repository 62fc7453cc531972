import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import scenarios as sc


def test_named_scenarios_switch_on_one_thing_each():
    nom = lj.scenario("nominal")
    assert float(nom.payload) == 0 and nom.dist_t.shape == (0,)
    assert float(lj.scenario("payload").payload) == 1.5
    assert float(lj.scenario("payload", payload=0.75).payload) == 0.75
    plan = lj.OctagonPlan()
    corners = plan.corner_times()[[1, 3, 5, 7]]
    np.testing.assert_allclose(lj.scenario("corner_steps").dist_t, corners)
    np.testing.assert_allclose(lj.scenario("edge_steps").dist_t, plan.edge_times()[[0, 2, 4, 6]])


def test_disturbance_pulses():
    s = lj.scenario("nominal", **lj.pulses([1.0, 2.0], amplitude=(0.5, -0.2), duration=0.3))
    np.testing.assert_allclose(sc.disturbance(s, 0.99), 0.0)
    np.testing.assert_allclose(sc.disturbance(s, 1.0), [0.5, -0.2])
    np.testing.assert_allclose(sc.disturbance(s, 1.29), [0.5, -0.2])
    np.testing.assert_allclose(sc.disturbance(s, 1.3), 0.0)
    np.testing.assert_allclose(sc.disturbance(s, 2.1), [0.5, -0.2])


def test_actuator_hard_and_smooth_saturation():
    u = jnp.array([5.0, -0.1])
    hard = sc.actuator(lj.scenario("nominal", u_max=(1.0, 1.0)))
    np.testing.assert_allclose(hard(u)[0], [1.0, -0.1])
    np.testing.assert_array_equal(hard(u)[1], [True, False])
    smooth = sc.actuator(lj.scenario("nominal", u_max=(1.0, 1.0), smooth_sat=1.0))
    np.testing.assert_allclose(smooth(u)[0], np.tanh([5.0, -0.1]))
    free = sc.actuator(lj.scenario("nominal"))
    np.testing.assert_allclose(free(u)[0], u)
    g = jax.grad(lambda v: free(v)[0].sum())(u)
    np.testing.assert_allclose(g, 1.0)  # no NaN from the inf limit


def test_quantisation_has_straight_through_gradient():
    s = lj.scenario("nominal", quant=(1e-3, 0.0))
    q = jnp.array([0.01234, 0.01234])
    y = sc.measure(s, q, jnp.zeros(2))
    np.testing.assert_allclose(y, [0.012, 0.01234], atol=1e-12)
    np.testing.assert_allclose(jax.jacfwd(lambda v: sc.measure(s, v, jnp.zeros(2)))(q), np.eye(2))


def test_friction_opposes_motion():
    s = lj.scenario("friction")
    f = sc.friction(s, jnp.array([1.0, -1.0]))
    assert f[0] > 0 and f[1] < 0
    np.testing.assert_allclose(sc.friction(s, jnp.zeros(2)), 0.0)


def test_stack_scenarios_pads_pulse_tables():
    st = lj.stack_scenarios([lj.scenario("nominal"), lj.scenario("corner_steps")])
    assert st.dist_t.shape == (2, 4) and st.dist_amp.shape == (2, 4, 2)
    np.testing.assert_allclose(st.dist_amp[0], 0.0)


@pytest.mark.parametrize("kw,pattern", [({"payload": -1.0}, "Scenario.payload"),
                                        ({"noise_std": (-1e-3, 0.0)}, "Scenario.noise_std"),
                                        ({"u_max": (0.0, 1.0)}, "Scenario.u_max"),
                                        ({"mass_scale": (0.0, 1.0)}, "Scenario.mass_scale")])
def test_bad_scenarios_are_refused(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        lj.scenario("nominal", **kw)
    with pytest.raises(ValueError, match="name='octagon'"):
        lj.scenario("octagon")
    with pytest.raises(ValueError, match="unknown field"):
        lj.scenario("nominal", mass=1.0)


@pytest.mark.parametrize("kw,pattern", [
    ({"noise_std": (1e-3, 1e-3, 1e-3)}, r"Scenario\.noise_std: shape \(3,\).*expected \(2,\)"),
    ({"u_max": 3.0}, r"Scenario\.u_max: shape \(\).*expected \(2,\)"),
    ({"noise_key": np.zeros(3, np.uint32)}, r"Scenario\.noise_key: shape \(3,\)"),
    ({"dist_t": [1.0], "dist_len": [0.3, 0.3], "dist_amp": [[0.1, 0.1]]},
     r"Scenario\.dist_len: shape \(2,\).*expected \(1,\)"),
    ({"dist_t": [np.nan], "dist_len": [0.3], "dist_amp": [[0.1, 0.1]]}, r"Scenario\.dist_t="),
    ({"dist_t": [1.0], "dist_len": [0.3], "dist_amp": [[np.inf, 0.1]]}, r"Scenario\.dist_amp="),
    ({"payload": np.inf}, r"Scenario\.payload=inf"),
    ({"coulomb": (np.inf, 0.0)}, r"Scenario\.coulomb=\[inf\]"),
    ({"mass_scale": (np.inf, 1.0)}, r"Scenario\.mass_scale=\[inf\]"),
    ({"u_max": (np.nan, 1.0)}, r"Scenario\.u_max=\[nan\]"),
])
def test_bad_scenario_shapes_and_non_finite_values_are_refused(kw, pattern):
    with pytest.raises(lj.InputError, match=pattern):
        lj.scenario("nominal", **kw)


def test_infinite_torque_limit_means_off_and_batches_are_checked():
    s = lj.scenario("nominal", u_max=(np.inf, 2.0))
    assert np.isinf(s.u_max[0])
    batch = lj.stack_scenarios([lj.scenario("nominal"), lj.scenario("edge_steps")])
    assert lj.check_scenario(batch) is batch
    with pytest.raises(lj.InputError, match=r"Scenario\.noise_std: shape \(2, 3\)"):
        lj.check_scenario(batch._replace(noise_std=jnp.zeros((2, 3))))


def test_describe_names_what_each_scenario_switches_on():
    text = sc.descriptions()
    assert set(text) == set(lj.SCENARIOS) and len(set(text.values())) == len(text)
    assert text["payload"] == "payload 1.5 kg"
    assert lj.describe_scenario(lj.scenario("payload", payload=0.75)) == "payload 0.75 kg"
    times = ", ".join(f"{t:g}" for t in lj.OctagonPlan().corner_times()[[1, 3, 5, 7]])
    assert f"at t = {times} s" in text["corner_steps"] and "0.3 s" in text["corner_steps"]
    assert "3 / 1 N m" in text["saturated"] and "0.2 mrad" in text["noisy"]
    assert lj.describe_scenario(lj.scenario("nominal", u_max=(2.0, 2.0), smooth_sat=1.0)) \
        == "torque limit 2 N m (smooth tanh)"


@pytest.mark.parametrize("plan", [lj.OctagonPlan(), lj.OctagonPlan(segment_time=0.7)])
def test_descriptions_describe_the_scenarios_themselves(plan):
    """The --help texts, built without JAX arrays, are what the scenarios' own arrays say."""
    assert sc.descriptions(plan) == {
        name: lj.describe_scenario(lj.scenario(name, plan=plan)) for name in lj.SCENARIOS}


@pytest.mark.parametrize("start_ramp", [0.25, 0.0])
def test_pulses_fall_where_the_reference_is_at_the_vertices_and_mid_edges(start_ramp):
    """The pulse times follow the plan's start ramp: at each corner pulse the reference rests
    at vertex 1, 3, 5, 7, at each edge pulse it is at the middle of edge 0, 2, 4, 6."""
    plan = lj.OctagonPlan(start_ramp=start_ramp)
    ref = lj.octagon_reference(lj.ArmParams(), dt=5e-3, plan=plan)
    t, x, xd = (np.asarray(a) for a in (ref.t, ref.x, ref.xd))
    v = plan.vertices()
    at = {"corner_steps": v[[1, 3, 5, 7]], "edge_steps": (v[[0, 2, 4, 6]] + v[[1, 3, 5, 7]]) / 2}
    for name, want in at.items():
        k = np.rint(np.asarray(lj.scenario(name, plan=plan).dist_t) / 5e-3).astype(int)
        np.testing.assert_allclose(t[k], np.asarray(lj.scenario(name, plan=plan).dist_t))
        np.testing.assert_allclose(x[k], want, atol=1e-12)
    np.testing.assert_allclose(xd[np.rint(plan.corner_times() / 5e-3).astype(int)], 0.0,
                               atol=1e-12)


@pytest.mark.parametrize("x64", [True, False])
def test_the_host_key_is_jax_random_prngkey(x64):
    """``prng_key`` gives ``jax.random.PRNGKey``'s key, with and without 64-bit mode (where
    a seed past 32 bits, or a negative one, has its high word), and compiles nothing."""
    from helpers import compilations

    seeds = [0, 1, 7, 2**31 - 1, 2**31, 2**32 - 1, 2**32 + 5, -1, -5, 12345678901,
             np.int64(9), np.uint32(4)]
    with jax.enable_x64(x64):
        for seed in seeds:
            with compilations() as seen:
                got = sc.prng_key(seed)
            assert seen == []
            want = jax.random.PRNGKey(seed)
            assert got.dtype == want.dtype == jnp.uint32 and got.shape == (2,)
            np.testing.assert_array_equal(got, want, err_msg=f"seed {seed!r}")
    np.testing.assert_array_equal(lj.scenario("noisy", seed=11).noise_key,
                                  jax.random.PRNGKey(11))
    np.testing.assert_array_equal(lj.scenario("nominal").noise_key, jax.random.PRNGKey(0))
