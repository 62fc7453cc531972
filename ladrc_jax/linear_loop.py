"""The linear loop of one joint and its stability (paper section 4).

``linear_closed_loop`` builds the state matrix of LADRC around a double integrator
``y'' = b u`` (true input gain ``b``, nominal ``b0``), homogeneous (r = 0):

- continuous (``dt=None``): state ``(y, y', z1, z2, z3)``, the continuous LESO (22) and law
  (23); with ``b = b0`` its eigenvalues are exactly ``-wc`` (x2) and ``-wo`` (x3);
- discrete (``dt`` given): state ``x_k = (q_k, qd_k, z_k)`` where ``z_k`` is the estimate the
  law uses at step k, with exactly the update order of ``ladrc_jax.controllers`` /
  ``ladrc_jax.observer`` for each ``eso``:

  * ``"zoh"``, ``"euler"`` (current observers): ``u_k = K z_k``, plant step, then
    ``z_{k+1} = Phi z_k + Gamma_u u_k + Gamma_y q_{k+1}``;
  * ``"euler_delayed"``: ``u_k = K z_k``, plant step, ``z_{k+1} = Phi z_k + Gamma_u u_k +
    Gamma_y q_k`` (the estimate is one sample old when the law uses it);

  with ``K = -(wc^2, 2 wc, 1) / b0`` and the plant ``p = (q, qd)`` advanced over one period
  with ``u`` held by ``plant="exact"`` (ZOH; RK4 is exact on a double integrator),
  ``"euler"`` (explicit) or ``"semi_implicit"`` (qd first, then q with the new qd), matching
  ``simulate(integrator="rk4" | "euler" | "semi_implicit")``.
  The controller also stores the previous torque, ``u_{k-1} = K z_{k-1}``; that extra state
  only adds an eigenvalue 0, so it is left out.

Eigenvalues are computed by ``eigenvalues``: ``jnp.linalg.eigvals`` of one matrix, which under
``vmap`` runs once per matrix instead of once on the batch. On CPU, JAX's batched LAPACK
eigenvalue kernel spreads a large batch over XLA's intra-op thread pool from inside a worker
of that pool and waits for it; two such kernels running at once can hold every worker of a
2-core machine while they wait, and the process then hangs at 0 % CPU (seen with 32 tuning
starts sharded over two host devices; two threads, or XLA scheduling independent kernels
concurrently, can run two at once too). One matrix at a time costs about 2 µs more per
matrix (2048 5 x 5 matrices: 11 ms against 7 ms).

``closed_loop_eigenvalues`` and ``spectral_radius`` take the same arguments (pure ``jnp``:
``jit`` and ``vmap`` go through ``wc, wo, b0, b`` and ``dt``). ``stability_radius`` applies
them to the arm: per joint it uses the true input gain ``b = diag(M(q)^-1)``
(``ladrc_jax.dynamics.input_gains``), which depends on q only through theta2, and takes the
worst case over theta2 samples spanning the range the default octagon reference visits
(``OCTAGON_THETA2``; the arm hangs straight at the start, theta2 = 0, and the octagon reaches
2.42 rad).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.dynamics import input_gains
from ladrc_jax.errors import InputError
from ladrc_jax.observer import ESO_METHODS, continuous_eso, discrete_eso
from ladrc_jax.params import LADRCGains, device_array, is_concrete

__all__ = [
    "PLANTS",
    "OCTAGON_THETA2",
    "linear_closed_loop",
    "eigenvalues",
    "closed_loop_eigenvalues",
    "spectral_radius",
    "spectral_abscissa",
    "true_input_gains",
    "input_gain_range",
    "stability_radius",
    "is_stable",
]

PLANTS = ("exact", "euler", "semi_implicit")
# theta2 samples (rad) spanning what the default octagon reference visits (0 at the hanging
# start, 2.42 rad at most); used for the worst case in ``stability_radius``.
OCTAGON_THETA2 = tuple(float(x) for x in np.linspace(0.0, 2.45, 12))


def _check_eso(eso: str, plant: str) -> None:
    if eso not in ESO_METHODS:
        raise InputError(f"eso={eso!r} is not allowed; choose one of {ESO_METHODS}")
    if plant not in PLANTS:
        raise InputError(f"plant={plant!r} is not allowed; choose one of {PLANTS}")


def _float(*xs):
    dtype = jnp.result_type(*[jnp.asarray(x) for x in xs], float)
    return [jnp.asarray(x, dtype) for x in xs]


def _continuous_matrix(wc, wo, b0, b, alpha):
    A_LC, Bu, L = continuous_eso(wo, b0, alpha)
    K = -jnp.stack([wc**2, 2 * wc, jnp.ones_like(wc)], -1) / b0  # u = K z
    zero = jnp.zeros_like(wc)
    one = jnp.ones_like(wc)
    # plant rows: y' = y', y'' = b u = b K z
    top = jnp.stack([zero, one, zero, zero, zero])
    mid = jnp.concatenate([jnp.stack([zero, zero]), b * K])
    # observer rows: z' = (A - L C) z + B b0 u + L y, with u = K z
    obs_z = A_LC + Bu[:, None] * K[None, :]
    obs = jnp.concatenate([L[:, None], jnp.zeros((3, 1), wc.dtype), obs_z], axis=1)
    return jnp.concatenate([top[None], mid[None], obs], axis=0)


def _discrete_matrix(wc, wo, b0, b, dt, eso, alpha, plant):
    Phi, Gu, Gy = discrete_eso(wo, b0, dt, eso, alpha)
    K = -jnp.stack([wc**2, 2 * wc, jnp.ones_like(wc)], -1) / b0
    T = dt + jnp.zeros_like(wc)
    one, zero = jnp.ones_like(wc), jnp.zeros_like(wc)
    Ap = jnp.stack([jnp.stack([one, T]), jnp.stack([zero, one])])
    Bp = {
        "exact": jnp.stack([T * T / 2, T]),
        "euler": jnp.stack([zero, T]),
        "semi_implicit": jnp.stack([T * T, T]),
    }[plant] * b
    # p_{k+1} = Ap p_k + Bp K z_k
    p_row = jnp.concatenate([Ap, Bp[:, None] * K[None, :]], axis=1)  # (2, 5)
    # z_{k+1} = Phi z_k + Gu K z_k + Gy * (q_{k+1} or q_k)
    z_from_z = Phi + Gu[:, None] * K[None, :]
    if eso == "euler_delayed":
        z_from_p = jnp.concatenate([Gy[:, None], jnp.zeros((3, 1), wc.dtype)], axis=1)
        z_row = jnp.concatenate([z_from_p, z_from_z], axis=1)
    else:
        z_row = z_from_z + Gy[:, None] * p_row[0][None, 2:]
        z_row = jnp.concatenate([Gy[:, None] * p_row[0][None, :2], z_row], axis=1)
    return jnp.concatenate([p_row, z_row], axis=0)


def linear_closed_loop(wc, wo, b0, b, dt=None, eso="zoh", alpha=(3.0, 3.0, 1.0), plant="exact"):
    """State matrix of the linear closed loop of one joint (module docstring).

    Parameters
    ----------
    wc, wo : () controller and observer bandwidths (rad/s).
    b0 : () nominal input gain used by the observer and the law (rad/s^2 per N m).
    b : () true input gain of the double integrator y'' = b u.
    dt : float or None
        Sample period T (s); ``None`` gives the continuous loop (observer (22), law (23)).
    eso : "zoh", "euler" or "euler_delayed" (ignored when ``dt`` is None).
    alpha : (3,) observer polynomial; "zoh" places all poles at exp(-wo T) whatever alpha.
    plant : "exact" (ZOH / RK4), "euler" (explicit) or "semi_implicit" plant integration.

    Returns
    -------
    (5, 5) matrix: continuous A (x' = A x) or discrete F (x_{k+1} = F x_k).
    """
    _check_eso(eso, plant)
    if dt is None:
        wc, wo, b0, b = _float(wc, wo, b0, b)
        return _continuous_matrix(wc, wo, b0, b, alpha)
    wc, wo, b0, b, dt = _float(wc, wo, b0, b, dt)
    return _discrete_matrix(wc, wo, b0, b, dt, eso, alpha, plant)


@jax.custom_batching.sequential_vmap
def eigenvalues(A):
    """``jnp.linalg.eigvals(A)`` of one (n, n) matrix, complex (n,); batched by ``vmap`` as a
    loop over the matrices (module docstring: the batched CPU kernel can deadlock)."""
    return jnp.linalg.eigvals(A)


def closed_loop_eigenvalues(
    wc, wo, b0, b, dt=None, eso="zoh", alpha=(3.0, 3.0, 1.0), plant="exact"
):
    """Eigenvalues (5,) complex of ``linear_closed_loop`` with the same arguments.

    Continuous (``dt=None``): poles in the s-plane (1/s); discrete: in the z-plane.
    """
    return eigenvalues(linear_closed_loop(wc, wo, b0, b, dt, eso, alpha, plant))


def spectral_radius(wc, wo, b0, b, dt=None, eso="zoh", alpha=(3.0, 3.0, 1.0), plant="exact"):
    """max |z| over the discrete closed-loop eigenvalues; the loop is stable iff it is < 1.

    ``dt=None`` (the continuous loop) has no spectral-radius criterion: it raises
    ``ValueError``; use ``spectral_abscissa`` instead.
    """
    if dt is None:
        raise InputError(
            "spectral_radius: dt=None is not allowed; allowed dt > 0 (s)"
            " (use spectral_abscissa for the continuous loop)"
        )
    return jnp.max(jnp.abs(closed_loop_eigenvalues(wc, wo, b0, b, dt, eso, alpha, plant)))


def spectral_abscissa(wc, wo, b0, b, alpha=(3.0, 3.0, 1.0)):
    """max Re(s) over the continuous closed-loop poles (1/s); stable iff it is < 0."""
    return jnp.max(jnp.real(closed_loop_eigenvalues(wc, wo, b0, b, None, "zoh", alpha)))


def true_input_gains(arm, theta2=OCTAGON_THETA2):
    """diag(M^-1) at the given theta2 samples, shape (n, 2) (rad/s^2 per N m).

    M(q) depends on q only through theta2, so theta1 is irrelevant.
    """
    th2 = jnp.atleast_1d(jnp.asarray(theta2, dtype=jnp.result_type(float)))
    q = jnp.stack([jnp.zeros_like(th2), th2], axis=-1)
    return input_gains(arm, q)


def input_gain_range(arm, samples: int = 721) -> list:
    """[[min, max] joint 1, [min, max] joint 2] of b = diag(M^-1) over theta2 in [-pi, pi]
    (rad/s^2 per N m, the arm's payload included)."""
    b = np.asarray(true_input_gains(arm, np.linspace(-np.pi, np.pi, samples)))
    return [[float(b[:, j].min()), float(b[:, j].max())] for j in range(2)]


def stability_radius(gains: LADRCGains, arm, dt, eso="zoh", theta2=OCTAGON_THETA2, plant="exact"):
    """Worst-case spectral radius of each joint's discrete linear loop, shape (2,).

    Joint j uses ``wc[j], wo[j], b0[j]`` of ``gains`` and its true gain
    b_j = (M(q)^-1)_jj from ``arm`` (include the scenario's payload etc. with
    ``ladrc_jax.loop.plant_arm``), evaluated at every ``theta2`` sample (rad); the maximum
    over the samples is returned. Coupling between the joints (off-diagonal M^-1) and gravity
    are ignored: ``loop_spectral_radius`` includes them. Pure ``jnp`` (vmappable over gains);
    jitted (``eso`` and ``plant`` static).
    """
    _check_eso(eso, plant)
    dtype = jnp.result_type(float)
    if isinstance(theta2, jax.Array) or not is_concrete(theta2):
        th2 = jnp.atleast_1d(jnp.asarray(theta2, dtype))
    else:  # samples from the host, converted there: no program of their own
        th2 = device_array(np.atleast_1d(theta2), dtype)
    return _stability_radius(gains, arm, dt, th2, eso=eso, plant=plant)


@partial(jax.jit, static_argnames=("eso", "plant"))
def _stability_radius(gains, arm, dt, theta2, *, eso, plant):
    b = true_input_gains(arm, theta2)  # (n, 2)
    wc, wo, b0 = (
        jnp.broadcast_to(jnp.asarray(x, b.dtype), (2,)) for x in (gains.wc, gains.wo, gains.b0)
    )
    f = partial(spectral_radius, dt=dt, eso=eso, alpha=gains.alpha, plant=plant)
    per_theta = jax.vmap(jax.vmap(f), in_axes=(None, None, None, 0))(wc, wo, b0, b)  # (n, 2)
    return jnp.max(per_theta, axis=0)


def is_stable(gains: LADRCGains, arm, dt, eso="zoh", theta2=OCTAGON_THETA2, plant="exact"):
    """True where every joint's worst-case linear spectral radius is below 1 (bool array)."""
    return jnp.all(stability_radius(gains, arm, dt, eso, theta2, plant) < 1.0, axis=-1)
