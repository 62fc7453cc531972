"""The LADRC controller's step with hand-written adjoints (reverse-mode derivatives).

``eso_update(mats, z, u, y)`` and ``ladrc_law(wc, b0, z, ref)`` compute exactly what
``ladrc_jax.observer.eso_update`` and ``ladrc_jax.controllers.ladrc_law`` compute (they call
them), and carry a ``jax.custom_vjp`` written out elementwise. XLA's transpose of the
observer's affine update, whose rows are indexed out of the (J, 3) estimate and stacked
back, builds every cotangent from padded slices; in the vmapped backward pass of a rollout
that was a quarter of the gradient's time (``benchmarks/bench_throughput.py``).

Observer, z' = Phi z + Gamma_u u + Gamma_y y with z_bar the cotangent of z':

    Phi_bar = z_bar z^T,  z_bar_in = Phi^T z_bar,  Gamma_u_bar = z_bar u,
    u_bar = Gamma_u . z_bar,  Gamma_y_bar = z_bar y,  y_bar = Gamma_y . z_bar.

Control law (23), u = (qdd_r + wc^2 (q_r - z1) + 2 wc (qd_r - z2) - z3) / b0, with
n = u_bar / b0:

    z_bar = -(wc^2 n, 2 wc n, n),  wc_bar = n (2 wc (q_r - z1) + 2 (qd_r - z2)),
    b0_bar = -n u,  (q_r, qd_r, qdd_r)_bar = (wc^2 n, 2 wc n, n).

Where an input was broadcast against the others (one matrix for every joint, say), its
cotangent is summed back to its shape. Reverse mode only: ``jax.jvp`` of these raises
JAX's TypeError, as for ``ladrc_jax.rk4_adjoint``; ``controllers.ladrc(adjoint=True)`` uses
them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ladrc_jax import controllers, observer

__all__ = ["eso_update", "ladrc_law"]


def _sum_to(x, like):
    """``x`` summed over the axes that broadcasting added to or stretched in ``like``."""
    shape = jnp.shape(like)
    lead = x.ndim - len(shape)
    x = jnp.sum(x, axis=tuple(range(lead))) if lead else x
    stretched = tuple(i for i, n in enumerate(shape) if n == 1 and x.shape[i] != 1)
    return jnp.sum(x, axis=stretched, keepdims=True) if stretched else x


def _dot3(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


@jax.custom_vjp
def eso_update(mats, z, u, y):
    """``observer.eso_update`` with the adjoint of the module docstring."""
    return observer.eso_update(mats, z, u, y)


def _eso_fwd(mats, z, u, y):
    return observer.eso_update(mats, z, u, y), (mats, z, u, y)


def _eso_bwd(res, zb):
    (phi, gu, gy), z, u, y = res
    phi_b = zb[..., :, None] * z[..., None, :]
    z_b = jnp.stack([_dot3(phi[..., :, j], zb) for j in range(3)], axis=-1)
    u_b, y_b = _dot3(gu, zb), _dot3(gy, zb)
    mats_b = (_sum_to(phi_b, phi), _sum_to(zb * u[..., None], gu), _sum_to(zb * y[..., None], gy))
    return mats_b, _sum_to(z_b, z), _sum_to(u_b, u), _sum_to(y_b, y)


eso_update.defvjp(_eso_fwd, _eso_bwd)


@jax.custom_vjp
def ladrc_law(wc, b0, z, ref):
    """``controllers.ladrc_law`` of (wc, b0) with the adjoint of the module docstring."""
    return controllers._law(wc, b0, z, ref)


def _law_fwd(wc, b0, z, ref):
    u = controllers._law(wc, b0, z, ref)
    return u, (wc, b0, z, ref, u)


def _law_bwd(res, ub):
    wc, b0, z, (q_r, qd_r, qdd_r), u = res
    n = ub / b0
    z_b = jnp.stack([-wc * wc * n, -2 * wc * n, -n], axis=-1)
    wc_b = n * (2 * wc * (q_r - z[..., 0]) + 2 * (qd_r - z[..., 1]))
    ref_b = (_sum_to(wc * wc * n, q_r), _sum_to(2 * wc * n, qd_r), _sum_to(n, qdd_r))
    return _sum_to(wc_b, wc), _sum_to(-n * u, b0), _sum_to(z_b, z), ref_b


ladrc_law.defvjp(_law_fwd, _law_bwd)
