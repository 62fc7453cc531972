"""Sine and cosine from elementwise arithmetic, for the inner loops of rollouts.

XLA:CPU lowers ``jnp.sin`` / ``jnp.cos`` to one scalar libm call per element, which does not
vectorise and dominated the cost of a closed-loop step; ``sincos`` evaluates the same
functions with multiplies and adds (to 1 ulp), so XLA fuses and vectorises it with the rest of
the step.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

# Minimax coefficients of sin(r) = r + r^3 S(r^2) and cos(r) = 1 - r^2/2 + r^4 C(r^2) on
# |r| <= pi/4 (fdlibm's __kernel_sin/__kernel_cos in float64, Cephes' sinf/cosf in float32),
# and pi/2 split into parts whose products with the quadrant number are exact.
_SIN = {8: (-1.66666666666666324348e-01, 8.33333333332248946124e-03,
            -1.98412698298579493134e-04, 2.75573137070700676789e-06,
            -2.50507602534068634195e-08, 1.58969099521155010221e-10),
        4: (-1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4)}
_COS = {8: (4.16666666666666019037e-02, -1.38888888888741095749e-03,
            2.48015872894767294178e-05, -2.75573143513906633035e-07,
            2.08757232129817482790e-09, -1.13596475577881948265e-11),
        4: (4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5)}
_PIO2 = {8: (1.57079632673412561417e+00, 6.07710050630396597660e-11, 2.02226624871116645580e-21),
         4: (1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8)}


def _horner(z, coef):
    acc = coef[-1]
    for c in coef[-2::-1]:
        acc = acc * z + c
    return acc


# Adding 1.5 * 2^m (m = mantissa bits) rounds to an integer held in the low mantissa bits.
_ROUNDER = {8: (1.5 * 2.0**52, jnp.int64), 4: (1.5 * 2.0**23, jnp.int32)}


@jax.custom_jvp
def _sincos(x):
    """(sin x, cos x) from elementwise arithmetic only (vectorises on CPU).

    Quadrant reduction r = x - k pi/2 (three-part Cody-Waite), then minimax polynomials on
    |r| <= pi/4. Error <= 1 ulp of 1 (float32 and float64) for |x| up to 1e3 rad; it grows
    slowly with |x| beyond that (valid to |x| ~ 1e6 rad in float32). The derivative is exact:
    (cos x, -sin x).

    Parameters
    ----------
    x : (...) angles (rad), float32 or float64.

    Returns
    -------
    (sin x, cos x), each shaped like ``x``.
    """
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    size = 8 if x.dtype.itemsize >= 8 else 4
    p1, p2, p3 = _PIO2[size]
    rounder, int_type = _ROUNDER[size]
    # n = round(2 x / pi), read from the bits (a float subtraction would be folded away)
    bits = partial(jax.lax.bitcast_convert_type, new_dtype=int_type)
    n = bits(x * (2 / np.pi) + rounder) - bits(jnp.asarray(rounder, x.dtype))
    k = n.astype(x.dtype)
    r = ((x - k * p1) - k * p2) - k * p3
    z = r * r
    s = r + r * z * _horner(z, _SIN[size])
    c = 1 - 0.5 * z + z * z * _horner(z, _COS[size])
    odd = (n & 1) == 1
    sin = jnp.where(odd, c, s)
    cos = jnp.where(odd, s, c)
    return jnp.where((n & 2) == 2, -sin, sin), jnp.where(((n + 1) & 2) == 2, -cos, cos)


@_sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = _sincos(x)
    return (s, c), (c * dx, -s * dx)


# Jitted so that its traced program is cached by argument type: the JVP and batching passes of a
# rollout scan then reuse it at each of its calls instead of tracing the custom rule again.
sincos = jax.jit(_sincos)
