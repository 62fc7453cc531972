"""Tests of ladrc_jax.linear_loop: the linear loop of one joint against the written-out
matrices, the library's own controller step and the arm's mass matrix."""

import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import linear_loop as ll
from ladrc_jax.controllers import ladrc
from ladrc_jax.loop import PlantState, integrate

BARE = lj.ArmParams(armature=(0.0, 0.0))


def _continuous_loop(wc, wo, b0, b):
    """The continuous loop written out (state q, qd, z1, z2, z3; reference 0): plant
    q'' = b u, LESO (22) with gains (3 wo, 3 wo^2, wo^3), law (23)."""
    k = np.array([0.0, 0.0, -(wc**2), -2 * wc, -1.0]) / b0  # u = k . x
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1] = b * k
    A[2, [0, 2, 3]] = 3 * wo, -3 * wo, 1.0
    A[3] = b0 * k
    A[3, [0, 2, 4]] += 3 * wo**2, -3 * wo**2, 1.0
    A[4, [0, 2]] = wo**3, -(wo**3)
    return A


@pytest.mark.parametrize("b", [525.0, 55.0, 20.0])
def test_continuous_eigenvalues_match_the_written_out_loop(b):
    ev = np.sort_complex(np.asarray(ll.closed_loop_eigenvalues(30.0, 500.0, 55.0, b)))
    ref = np.sort_complex(np.linalg.eigvals(_continuous_loop(30.0, 500.0, 55.0, b)))
    np.testing.assert_allclose(ev, ref, rtol=1e-6, atol=1e-6)
    abscissa = float(ll.spectral_abscissa(30.0, 500.0, 55.0, b))
    assert abscissa == pytest.approx(ref.real.max(), rel=1e-6, abs=1e-6)
    # b = b0: observer and controller poles only, all stable; b = 525 (bare joint 2): not
    assert (abscissa > 0) == (b == 525.0)


def test_b_equals_b0_separation_exact():
    wc, wo, b = 30.0, 500.0, 55.0
    A = np.asarray(ll.linear_closed_loop(wc, wo, b, b))
    # characteristic polynomial exactly (s + wc)^2 (s + wo)^3
    want = np.polymul(np.poly([-wc] * 2), np.poly([-wo] * 3))
    np.testing.assert_allclose(np.poly(A), want, rtol=1e-9)
    ev = np.sort(np.asarray(ll.closed_loop_eigenvalues(wc, wo, b, b)).real)
    np.testing.assert_allclose(ev, [-wo] * 3 + [-wc] * 2, rtol=1e-4)


def test_discrete_b_equals_b0_zoh_poles():
    # ZOH current observer with b = b0 and an exact plant: poles exp(-wo T) (x3) and the
    # discretised controller poles; the radius is exp(-wo T) or the controller's
    wc, wo, b, T = 20.0, 400.0, 55.0, 1e-3
    ev = np.asarray(ll.closed_loop_eigenvalues(wc, wo, b, b, T, "zoh"))
    beta = np.exp(-wo * T)
    assert np.sum(np.abs(ev - beta) < 2e-3) == 3


def _double_integrator_jacobian(wc, wo, b0, b, dt, eso, integrator):
    """Jacobian of one step of ladrc_jax.controllers.ladrc around y'' = b u (state with u)."""
    gains = lj.LADRCGains(jnp.array([wc]), jnp.array([wo]), jnp.array([b0]))
    ctrl = ladrc(dt, eso)
    params, c0 = ctrl.init(gains, jnp.zeros(1))
    act = lambda u: (u, jnp.zeros_like(u, bool))
    ref = (jnp.zeros(1), jnp.zeros(1), jnp.zeros(1))
    p0 = PlantState(jnp.zeros(1), jnp.zeros(1))
    x0, unravel = jax.flatten_util.ravel_pytree((p0, c0))

    def f(x):
        p, c = unravel(x)
        c2, u, _ = ctrl.step(params, c, p.q, ref, act)
        p2 = integrate(lambda q, qd: b * u, p, dt, integrator, 1)
        return jax.flatten_util.ravel_pytree((p2, c2))[0]

    return np.asarray(jax.jacfwd(f)(x0))


@pytest.mark.parametrize("eso", ["zoh", "euler", "euler_delayed"])
@pytest.mark.parametrize(
    "integrator, plant", [("rk4", "exact"), ("euler", "euler"), ("semi_implicit", "semi_implicit")]
)
def test_linear_loop_matches_controller_code(eso, integrator, plant):
    """Same eigenvalues as the library's own controller step (plus 0 for the stored u)."""
    args = (30.0, 500.0, 55.0, 300.0, 1e-3)
    J = _double_integrator_jacobian(*args, eso, integrator)
    ev_code = np.linalg.eigvals(J)
    ev_code = np.sort_complex(ev_code[np.argsort(np.abs(ev_code))[1:]])  # drop the 0
    assert np.min(np.abs(np.linalg.eigvals(J))) < 1e-8
    ev = np.sort_complex(np.asarray(ll.closed_loop_eigenvalues(*args, eso, plant=plant)))
    np.testing.assert_allclose(np.poly(ev_code), np.poly(ev), atol=1e-8)


def test_linear_loop_jit_vmap():
    wo = jnp.linspace(100.0, 800.0, 5)
    f = jax.jit(jax.vmap(lambda w: ll.spectral_radius(30.0, w, 55.0, 525.0, 1e-3, "zoh")))
    r = np.asarray(f(wo))
    direct = [float(ll.spectral_radius(30.0, float(w), 55.0, 525.0, 1e-3)) for w in wo]
    np.testing.assert_allclose(r, direct, rtol=1e-12)


def test_bad_arguments():
    with pytest.raises(ValueError, match="eso"):
        ll.linear_closed_loop(1.0, 2.0, 3.0, 3.0, 1e-3, eso="rk4")
    with pytest.raises(ValueError, match="plant"):
        ll.linear_closed_loop(1.0, 2.0, 3.0, 3.0, 1e-3, plant="midpoint")
    with pytest.raises(ValueError, match="dt"):
        ll.spectral_radius(1.0, 2.0, 3.0, 3.0)


def test_stability_radius_arm():
    lad, _ = lj.paper_gains("simulation")
    default = np.asarray(ll.stability_radius(lad, lj.ArmParams(), 1e-3, "zoh"))
    bare = np.asarray(ll.stability_radius(lad, BARE, 1e-3, "zoh"))
    assert default.shape == (2,) and np.all(default < 1)
    assert bare[0] < 1 < bare[1]  # joint 2 of the bare arm: b0 = 55 against b = 500-870
    assert bool(ll.is_stable(lad, lj.ArmParams(), 1e-3)) and not bool(ll.is_stable(lad, BARE, 1e-3))
    # worst case over theta2 is at least the value at any one sample
    one = np.asarray(ll.stability_radius(lad, BARE, 1e-3, "zoh", theta2=(1.0,)))
    assert np.all(one <= bare + 1e-12)


# docs/model.md, "Stability of the linear loop": joint 2 of the bare arm (b = 525), Table 1
# wc, wo, b0 = 55, T = 1 ms
@pytest.mark.parametrize(
    "eso, integrator, plant, rho",
    [
        ("zoh", "rk4", "exact", 1.106),
        ("euler", "rk4", "exact", 1.21),
        ("euler", "semi_implicit", "semi_implicit", 0.976),
    ],
)
def test_documented_radius_is_the_growth_of_the_controller_loop(eso, integrator, plant, rho):
    """A perturbation of the library's own controller step on y'' = b u (its Jacobian applied
    4000 times in NumPy) grows or decays per step by the documented radius, which is also what
    ``spectral_radius`` returns."""
    J = _double_integrator_jacobian(30.0, 500.0, 55.0, 525.0, 1e-3, eso, integrator)
    x = np.random.default_rng(0).normal(size=J.shape[0])
    logs = []
    for _ in range(4000):
        x = J @ x
        logs.append(np.log(np.linalg.norm(x)))
        x = x / np.linalg.norm(x)
    growth = np.exp(np.mean(logs[1000:]))  # per-step growth, geometric mean
    assert growth == pytest.approx(rho, abs=0.003)
    r = float(ll.spectral_radius(30.0, 500.0, 55.0, 525.0, 1e-3, eso, plant=plant))
    assert r == pytest.approx(rho, abs=0.0015)


def test_input_gains_are_the_diagonal_of_the_inverse_mass_matrix():
    """``true_input_gains`` / ``input_gain_range`` against NumPy's inverse of the mass matrix
    of eq. (1) written out here (uniform links plus armature; it depends on theta2 only)."""
    arm = lj.ArmParams()
    m1, m2, l1, l2 = arm.m1, arm.m2, arm.l1, arm.l2
    J1, J2 = arm.armature
    grid = np.linspace(-np.pi, np.pi, 61)
    c2 = np.cos(grid)
    M11 = (m1 / 3 + m2) * l1**2 + m2 * l2**2 / 3 + m2 * l1 * l2 * c2 + J1
    M12 = m2 * l2**2 / 3 + m2 * l1 * l2 * c2 / 2
    M22 = m2 * l2**2 / 3 + J2
    M = np.stack([np.stack([M11, M12], -1), np.stack([M12, np.full_like(c2, M22)], -1)], -2)
    dense = np.diagonal(np.linalg.inv(M), axis1=-2, axis2=-1)  # (61, 2)
    np.testing.assert_allclose(ll.true_input_gains(arm, grid), dense, rtol=1e-12)
    np.testing.assert_allclose(
        ll.input_gain_range(arm, samples=61), np.stack([dense.min(0), dense.max(0)], 1), rtol=1e-12
    )


def _eig_input_shapes(jaxpr):
    """Input shapes of every ``eig`` equation in ``jaxpr`` and its sub-jaxprs."""
    shapes = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "eig":
            shapes.append(tuple(eqn.invars[0].aval.shape))
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            shapes += _eig_input_shapes(sub)
    return shapes


def test_eigenvalues_are_computed_one_matrix_at_a_time_under_vmap():
    """Batched, JAX's CPU eigenvalue kernel spreads the batch over XLA's thread pool from
    inside it and waits; two at once hung a 2-core machine (32 tuning starts over two host
    devices). ``eigenvalues`` loops instead: every eig sees one matrix, same values."""
    A = np.random.default_rng(3).normal(size=(3, 4, 5, 5))
    batched = jax.vmap(jax.vmap(ll.eigenvalues))
    got = np.sort_complex(np.asarray(jax.jit(batched)(jnp.asarray(A))))
    np.testing.assert_allclose(got, np.sort_complex(np.linalg.eigvals(A)), rtol=1e-10,
                               atol=1e-12)
    assert _eig_input_shapes(jax.make_jaxpr(batched)(A).jaxpr) == [(5, 5)]
    assert _eig_input_shapes(jax.make_jaxpr(jax.vmap(jnp.linalg.eigvals))(A[0]).jaxpr) \
        == [(4, 5, 5)]  # what it replaces: one eig of the whole batch
    # forward-mode derivatives go through (the margins' barrier is differentiated that way)
    s = jnp.asarray(1.3)
    d = jax.jvp(lambda s: jnp.sum(jnp.abs(batched(A * s))), (s,), (jnp.ones(()),))[1]
    d_ref = jax.jvp(lambda s: jnp.sum(jnp.abs(jnp.linalg.eigvals(A * s))), (s,),
                    (jnp.ones(()),))[1]
    np.testing.assert_allclose(d, d_ref, rtol=1e-10)


def test_concrete_samples_and_arms_make_no_program_of_their_own():
    """``stability_radius`` of host samples compiles its own program only (the samples are
    converted on the host), and ``StabilityLimit.radius`` of concrete gains takes the
    maximum over its arms on the host; both give what the jnp forms give."""
    from helpers import compilations

    from tuning.parameterization import StabilityLimit

    lad, _ = lj.paper_gains("simulation")
    theta2 = np.linspace(-3.0, 3.0, 13)  # a sample count no other test uses
    with compilations() as seen:
        r = ll.stability_radius(lad, BARE, 1e-3, "zoh", theta2=theta2)
    assert seen == ["jit(_stability_radius)"], seen
    traced = jax.jit(lambda t: ll.stability_radius(lad, BARE, 1e-3, "zoh", theta2=t))(theta2)
    np.testing.assert_allclose(r, traced, rtol=1e-12)  # (jit rounds in its last digits)
    limit = StabilityLimit((BARE, lj.ArmParams(), BARE._replace(m2=1.3)), 1e-3, "zoh")
    gains = lj.as_arrays(lad)
    limit.radius(gains)  # its per-arm programs compiled
    with compilations() as seen:
        host = limit.radius(gains)
    assert seen == [] and host.shape == (2,)
    rs = [ll.stability_radius(gains, a, 1e-3, "zoh") for a in limit.arms]
    np.testing.assert_array_equal(host, np.max(np.stack(rs), axis=0))
    np.testing.assert_allclose(host, jax.jit(limit.radius)(gains), rtol=1e-12)
