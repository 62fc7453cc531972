"""Stability analysis and the error bounds of Theorems 1 and 2 (paper section 4), in one place.

This module gathers the public names of four modules, one per concept, so that
``from ladrc_jax import theory`` (or ``ladrc_jax.theory.spectral_radius``) reaches all of them:

- ``ladrc_jax.linear_loop``: the linear loop of one joint around a double integrator,
  continuous or discrete, its eigenvalues and spectral radius, and the worst case over the
  arm's true input gains (``stability_radius``, ``is_stable``);
- ``ladrc_jax.hurwitz``: Routh-Hurwitz checks of the observer (22) and controller (23)
  polynomials;
- ``ladrc_jax.theorems``: the bounds of Theorem 1 (eq. 38) and Theorem 2 (eq. 55-58), the times
  T1 and T4 they hold from, and both applied to a window of a run (``window_bounds``);
- ``ladrc_jax.run_errors``: the observer and tracking errors and the disturbance rate delta
  measured on a ``Trajectory``, and f* and delta a priori from the planned reference;
- ``ladrc_jax.local_stability``: the Jacobian of one step of the nonlinear discrete loop at a
  point of the reference and its spectral radius (frozen-time local stability).
"""

from ladrc_jax import hurwitz, linear_loop, local_stability, run_errors, theorems
from ladrc_jax.hurwitz import *  # noqa: F403
from ladrc_jax.linear_loop import *  # noqa: F403
from ladrc_jax.local_stability import *  # noqa: F403
from ladrc_jax.run_errors import *  # noqa: F403
from ladrc_jax.theorems import *  # noqa: F403

__all__ = [
    *linear_loop.__all__,
    *hurwitz.__all__,
    *theorems.__all__,
    *run_errors.__all__,
    *local_stability.__all__,
]
