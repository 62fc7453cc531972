"""Tests of ladrc_jax.local_stability: the Jacobian of one step of the nonlinear loop, its
operating point, and its radius against the linear loop of one joint."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SHORT_PLAN as SHORT
from helpers import nominal_run

import ladrc_jax as lj
from ladrc_jax import linear_loop as ll
from ladrc_jax import local_stability as ls

BARE = lj.ArmParams(armature=(0.0, 0.0))


def test_loop_jacobian_shape():
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=SHORT)
    lad, _ = lj.paper_gains("simulation")
    J = np.asarray(ls.loop_jacobian(arm, lad, ref, 400, dt=1e-3, eso="zoh"))
    assert J.shape == (12, 12) and np.all(np.isfinite(J))
    # d q_{k+1} / d q_k is the identity to O(T^2 b K) and d q_{k+1} / d qd_k = T I
    np.testing.assert_allclose(J[0:2, 2:4], 1e-3 * np.eye(2), atol=2e-5)


def test_loop_jacobian_is_one_compiled_program():
    """A setting not seen before compiles the Jacobian as one program, not op by op."""
    from helpers import compilations

    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=SHORT)
    lad, _ = lj.paper_gains("simulation")
    with compilations() as seen:
        J = ls.loop_jacobian(arm, lad, ref, 300, dt=1e-3, eso="euler", substeps=3)
    assert seen == ["jit(_jacobian)"]
    assert np.shape(J) == (12, 12) and np.all(np.isfinite(np.asarray(J)))


def test_loop_jacobian_agrees_with_linear_theory():
    arm, ref, lad, _ = nominal_run()
    samples = jnp.array([100, 400, 900])
    good = np.asarray(ls.loop_spectral_radius(arm, lad, ref, samples, dt=1e-3, eso="zoh"))
    bad = np.asarray(ls.loop_spectral_radius(BARE, lad, ref, samples, dt=1e-3, eso="zoh"))
    assert np.all(good < 1) and np.all(bad > 1)
    # the joint-2 linear loop at the sample's theta2 predicts the bare arm's radius to ~5 %
    lin = float(ll.stability_radius(lad, BARE, 1e-3, "zoh", theta2=(float(ref.q[400, 1]),))[1])
    assert bad[1] == pytest.approx(lin, rel=0.05)


def test_operating_point_holds_the_reference():
    """On the reference with perfect tracking: the observer's z3 is qdd_r - b0 u*, and law (23)
    (written out in NumPy) returns the inverse-dynamics torque u* from that state."""
    arm, ref, lad, _ = nominal_run()
    plant, ctrl, _ = ls.operating_point(arm, lad, ref, 400, lj.scenario("nominal"))
    q, qd, qdd = (np.asarray(x[400]) for x in (ref.q, ref.qd, ref.qdd))
    u = np.asarray(lj.mass_matrix(arm, q)) @ qdd + np.asarray(lj.bias_forces(arm, q, qd))
    np.testing.assert_allclose(np.asarray(ctrl.u), u, rtol=1e-12)
    z = np.asarray(ctrl.z)
    wc, b0 = np.asarray(lad.wc), np.asarray(lad.b0)
    law = (qdd + wc**2 * (q - z[:, 0]) + 2 * wc * (qd - z[:, 1]) - z[:, 2]) / b0
    np.testing.assert_allclose(law, u, rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(plant.q), q)
