"""Local stability of the full nonlinear discrete loop at points of the reference.

``loop_jacobian`` is the Jacobian of one closed-loop step (plant + observer + controller of
``ladrc_jax.loop.closed_loop``) with respect to its flattened state, at an operating point on
the reference (``operating_point``: perfect tracking); ``loop_spectral_radius`` takes its
spectral radius at a set of reference samples (frozen-time local stability). Unlike
``ladrc_jax.linear_loop`` it includes the coupling between the joints and gravity.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ladrc_jax.errors import InputTypeError
from ladrc_jax.linear_loop import eigenvalues
from ladrc_jax.params import LADRCGains
from ladrc_jax.run_errors import inverse_dynamics_torque

__all__ = ["operating_point", "loop_jacobian", "loop_spectral_radius"]


def operating_point(arm, gains: LADRCGains, ref, k, scenario):
    """Plant and controller state on the reference at sample k (perfect tracking).

    q = q_r, qd = qd_r; the torque is the inverse dynamics of the scenario's plant,
    u* = M(q_r) qdd_r + N + G + friction(qd_r) - d(t_k); the observer holds the exact
    extended state z* = (q_r, qd_r, qdd_r - b0 u*), for which law (23) returns u*.

    Returns
    -------
    (PlantState, LADRCState, StepInput)
    """
    from ladrc_jax.controllers import LADRCState
    from ladrc_jax.loop import PlantState, StepInput, plant_arm

    true_arm = plant_arm(arm, scenario)
    q, qd, qdd, t = ref.q[k], ref.qd[k], ref.qdd[k], ref.t[k]
    u = inverse_dynamics_torque(true_arm, scenario, q, qd, qdd, t)
    z = jnp.stack([q, qd, qdd - jnp.asarray(gains.b0, u.dtype) * u], axis=-1)
    inp = StepInput(jnp.asarray(k), t, q, qd, qdd, jnp.zeros_like(q))
    return PlantState(q, qd), LADRCState(z, u), inp


def loop_jacobian(
    arm, gains: LADRCGains, ref, k, scenario=None, *, dt, integrator="rk4", substeps=1, eso="zoh"
):
    """Jacobian of one closed-loop step at the reference sample k, shape (n_x, n_x).

    The state is (plant, controller) of ``ladrc_jax.loop.closed_loop`` flattened with
    ``jax.flatten_util.ravel_pytree``: (q, qd, z (2, 3), u_prev) = 12 entries, linearised at
    ``operating_point`` with forward-mode ``jax.jacfwd``. ``k`` may be traced (vmappable).
    Jitted (``dt``, ``integrator``, ``substeps``, ``eso`` static).
    """
    from ladrc_jax import scenarios as sc
    from ladrc_jax.params import as_arrays

    if not isinstance(gains, LADRCGains):
        raise InputTypeError(f"gains must be LADRCGains, got {type(gains).__name__}")
    scenario = sc.scenario("nominal") if scenario is None else scenario
    return _jacobian_program(as_arrays(arm), as_arrays(gains), ref, k, scenario, dt=float(dt),
                             integrator=integrator, substeps=substeps, eso=eso)


def _jacobian(arm, gains, ref, k, scenario, *, dt, integrator, substeps, eso):
    """``loop_jacobian``'s computation (traceable; arm and gains as arrays)."""
    from ladrc_jax.loop import LoopOptions, closed_loop

    init, step = closed_loop(
        arm, gains, scenario, dt=dt, options=LoopOptions(integrator, substeps, eso)
    )
    plant, ctrl, inp = operating_point(arm, gains, ref, k, scenario)
    params, _, _ = init(plant.q, inp.noise)
    x0, unravel = ravel_pytree((plant, ctrl))

    def f(x):
        p, c = unravel(x)
        p2, c2, _ = step(params, p, c, inp)
        return ravel_pytree((p2, c2))[0]

    return jax.jacfwd(f)(x0)


_jacobian_program = jax.jit(_jacobian, static_argnames=("dt", "integrator", "substeps", "eso"))


def loop_spectral_radius(
    arm,
    gains: LADRCGains,
    ref,
    samples=None,
    scenario=None,
    *,
    dt,
    integrator="rk4",
    substeps=1,
    eso="zoh",
):
    """Spectral radius of ``loop_jacobian`` at each reference sample in ``samples``, (m,).

    ``samples`` defaults to 16 indices spread evenly over the reference. The maximum is the
    frozen-time local stability indicator of the nonlinear loop (< 1: locally stable).
    Jitted (``dt``, ``integrator``, ``substeps``, ``eso`` static); vmappable over gains.
    """
    from ladrc_jax import scenarios as sc

    n = ref.t.shape[0]
    samples = np.linspace(0, n - 1, 16).astype(int) if samples is None else samples
    scenario = sc.scenario("nominal") if scenario is None else scenario
    return _loop_radius(
        arm,
        gains,
        ref,
        jnp.asarray(samples),
        scenario,
        dt=float(dt),
        integrator=integrator,
        substeps=substeps,
        eso=eso,
    )


@partial(jax.jit, static_argnames=("dt", "integrator", "substeps", "eso"))
def _loop_radius(arm, gains, ref, samples, scenario, *, dt, integrator, substeps, eso):
    from ladrc_jax.params import as_arrays

    arm, gains = as_arrays(arm), as_arrays(gains)

    def one(k):
        J = _jacobian(
            arm, gains, ref, k, scenario, dt=dt, integrator=integrator, substeps=substeps, eso=eso
        )
        return jnp.max(jnp.abs(eigenvalues(J)))

    return jax.vmap(one)(samples)
