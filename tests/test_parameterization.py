"""Parameterisation: round trips, wo >= wc, frozen entries, box, stability limit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from tuning.parameterization import (
    DEFAULT_BOUNDS,
    StabilityLimit,
    check_start,
    natural,
    parameterization,
    project_stable,
)

LAD, PID = lj.paper_gains("simulation")


def test_round_trip_ladrc_and_pid():
    for g in (LAD, PID, *lj.paper_gains("experiment")):
        p = parameterization(g)
        theta = p.from_gains(g)
        assert theta.shape == (6,)
        back = p.to_gains(jnp.asarray(theta))
        for a, b in zip(back[:3], g[:3], strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)
        np.testing.assert_array_equal(np.asarray(back[3]), np.asarray(g[3]))  # alpha / tf


def test_any_theta_gives_admissible_gains_with_wo_at_least_wc():
    p = parameterization(LAD)
    theta = jax.random.normal(jax.random.PRNGKey(0), (2000, 6)) * 20.0  # far outside the box
    g = jax.vmap(p.to_gains)(theta)
    wc, wo, b0 = (np.asarray(x) for x in g[:3])
    assert np.all(np.isfinite(wc)) and np.all(wc > 0) and np.all(b0 > 0)
    finite = np.isfinite(wo)
    assert np.all(wo[finite] >= wc[finite] * (1 - 1e-12))
    # after the box projection everything is finite and inside the box
    gc = jax.vmap(p.to_gains)(p.clip(theta))
    nat = np.stack([natural(type(gc)(*(np.asarray(f)[i] for f in gc))) for i in range(50)])
    lo, hi = p.lower, p.upper
    assert np.all(nat >= lo * (1 - 1e-9)) and np.all(nat <= hi * (1 + 1e-9))


def test_gradient_through_the_map_matches_differences_at_the_ratio_floor():
    """Where the softplus of wo/wc has flattened out (wo/wc -> 1), the Jacobian of the map is
    still the derivative: it agrees with central differences (no NaN, no spurious zero)."""
    p = parameterization(LAD)
    th = jnp.asarray(p.from_gains(LAD)).at[2].set(-40.0)  # wo/wc -> 1
    f = jax.jit(lambda t: jnp.stack(p.to_gains(t)[:3]).ravel())
    jac = np.asarray(jax.jit(jax.jacfwd(f))(th))
    h = 1e-6
    step = lambda i, s: np.asarray(f(th.at[i].add(s * h)))
    fd = np.stack([(step(i, 1) - step(i, -1)) / (2 * h) for i in range(th.shape[0])], axis=1)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    assert np.abs(jac).max() > 0


def test_frozen_entries_never_change():
    p = parameterization(LAD, freeze=("b0", "wc[1]"))
    assert p.n == 3 and p.names == ("wc[0]", "wo/wc[0]", "wo/wc[1]")
    for seed in range(3):
        g = p.to_gains(jax.random.normal(jax.random.PRNGKey(seed), (3,)))
        np.testing.assert_allclose(np.asarray(g.b0), np.asarray(LAD.b0), rtol=1e-12)
        np.testing.assert_allclose(float(g.wc[1]), float(LAD.wc[1]), rtol=1e-12)
    with pytest.raises(ValueError, match="freeze"):
        parameterization(LAD, freeze=("kp",))
    with pytest.raises(ValueError, match="nothing left"):
        parameterization(PID, freeze=("kp", "ki", "kd"))


def test_box_checks_and_log_uniform_sampling():
    with pytest.raises(ValueError, match=r"wc\[0\]=1000 is out of range"):
        parameterization(LAD._replace(wc=jnp.asarray([1000.0, 30.0])))
    with pytest.raises(ValueError, match="wo/wc"):
        parameterization(LAD._replace(wo=jnp.asarray([10.0, 500.0])))  # wo < wc
    p = parameterization(LAD)
    theta = p.sample(jax.random.PRNGKey(1), 4000)
    nat = np.stack([natural(p.to_gains(jnp.asarray(t))) for t in theta[:400]])
    assert np.all(nat >= p.lower * (1 - 1e-9)) and np.all(nat <= p.upper * (1 + 1e-9))
    # log-uniform: the mean of log wc sits mid-box
    logs = theta[:, :2]  # log wc per joint
    lo, hi = np.log(DEFAULT_BOUNDS["ladrc"]["wc"])
    np.testing.assert_allclose(logs.mean(), 0.5 * (lo + hi), atol=0.1)
    grid = p.grid(2)
    assert grid.shape == (64, 6)
    corners = np.stack([natural(p.to_gains(jnp.asarray(t))) for t in grid[[0, -1]]])
    np.testing.assert_allclose(corners[0, [0, 2]], p.lower[[0, 2]], rtol=1e-9)
    np.testing.assert_allclose(corners[1], p.upper, rtol=1e-9)


@pytest.fixture(scope="module")
def bare_limit():
    bare = lj.ArmParams(armature=(0.0, 0.0))
    return StabilityLimit((bare,), 1e-3, "zoh")


def test_unstable_start_is_refused_with_the_radii(bare_limit):
    p = parameterization(LAD)
    rep = bare_limit.report(LAD)
    assert not rep.stable and rep.radius[1] > 1.2  # 1.106 at theta2 = 90 deg, 1.251 worst case
    # (docs/model.md, "Stability of the linear loop")
    with pytest.raises(ValueError, match="outside the discrete stability region"):
        check_start(p, bare_limit, LAD)


def test_a_checked_start_is_only_checked_against_the_box(bare_limit):
    """"checked": the caller already ran check_start (feasible_start did), so not again."""
    p = parameterization(LAD)
    assert check_start(p, bare_limit, LAD, on_unstable="checked") is LAD
    with pytest.raises(ValueError, match="wc"):
        check_start(p, bare_limit, LAD._replace(wc=LAD.wc * 1e3), on_unstable="checked")
    with pytest.raises(ValueError, match="'refuse', 'project' or 'checked'"):
        check_start(p, bare_limit, LAD, on_unstable="ignore")


def test_unstable_start_is_projected_back_inside(bare_limit):
    p = parameterization(LAD)
    g = check_start(p, bare_limit, LAD, on_unstable="project")
    r = bare_limit.report(g).radius
    assert np.all(r < 1.0) and r.max() > 0.99  # just inside: moved as little as needed
    p.check_box(g)
    # joint 2's b0 rose towards the bare arm's true input gain; joint 1 was already stable
    assert float(g.b0[1]) > float(LAD.b0[1])
    assert np.all(np.isfinite(np.asarray(natural(g))))
    # a stable start comes back unchanged
    armed = StabilityLimit((lj.ArmParams(),), 1e-3, "zoh")
    same = project_stable(p, armed, LAD)
    np.testing.assert_allclose(np.asarray(same.wo), np.asarray(LAD.wo), rtol=1e-12)
