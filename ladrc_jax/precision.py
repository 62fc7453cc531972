"""Float64 where it is needed, and the control periods at which float32 is refused.

In float32 the state update q + dt qd of a rollout loses the increment's digits once
dt |qd| nears eps |q| (eps = 1.2e-7): round-off then grows like 1 / dt and, below
``FLOAT32_MIN_DT``, is the larger part of the tracking error (measured by
``benchmarks/bench_float32.py``; README, "Limits and errors"). The planner always
integrates its reference in float64 (``float64``), so the reference does not drift whatever
the rollout dtype.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError

# smallest control period (s) at which float32 is allowed: the default octagon's float32 RMS
# error is within 3.5 % of float64's at 1e-5 s and 57 % above it at 3e-6 s
# (benchmarks/bench_float32.py, reference planned in float64)
FLOAT32_MIN_DT = 1e-5


def float64():
    """Context in which JAX computes in float64, whatever the process default."""
    if hasattr(jax, "enable_x64"):
        return jax.enable_x64(True)
    from jax.experimental import enable_x64  # JAX < 0.8

    return enable_x64()


def check_roundoff(dt: float, dtype=None) -> None:
    """Raise ``InputError`` when ``dtype`` (default: JAX's default float) is float32 and the
    control period ``dt`` (s) is below ``FLOAT32_MIN_DT``, where round-off dominates."""
    dtype = jnp.result_type(float) if dtype is None else np.dtype(dtype)
    if np.dtype(dtype) == np.float32 and float(dt) < FLOAT32_MIN_DT:
        raise InputError(
            f"dt={float(dt):g} s is not allowed in float32; allowed dt >= {FLOAT32_MIN_DT:g} s"
            " (below it float32 round-off dominates the tracking error); compute in float64"
            " (JAX_ENABLE_X64=1, or --float64 where a command has it)"
        )
