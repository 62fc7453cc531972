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

from ladrc_jax.hurwitz import (
    controller_polynomial,
    hurwitz_checks,
    observer_polynomial,
    routh_hurwitz,
)
from ladrc_jax.linear_loop import (
    OCTAGON_THETA2,
    PLANTS,
    closed_loop_eigenvalues,
    input_gain_range,
    is_stable,
    linear_closed_loop,
    spectral_abscissa,
    spectral_radius,
    stability_radius,
    true_input_gains,
)
from ladrc_jax.local_stability import loop_jacobian, loop_spectral_radius, operating_point
from ladrc_jax.run_errors import (
    disturbance_rate,
    initial_error_sum,
    inverse_dynamics_torque,
    is_first_sample,
    observer_error_at,
    observer_errors,
    reference_disturbance,
    reference_disturbance_rate,
    steady_observer_error,
    steady_tracking_error,
    tracking_error_at,
    tracking_errors,
)
from ladrc_jax.theorems import (
    SCALINGS,
    observer_constants,
    theorem1_bound,
    theorem1_restart,
    theorem1_time,
    theorem2_bound,
    theorem2_time,
    tracking_bound,
    window_bounds,
)

__all__ = [
    "OCTAGON_THETA2",
    "PLANTS",
    "SCALINGS",
    "closed_loop_eigenvalues",
    "controller_polynomial",
    "disturbance_rate",
    "hurwitz_checks",
    "initial_error_sum",
    "input_gain_range",
    "inverse_dynamics_torque",
    "is_first_sample",
    "is_stable",
    "linear_closed_loop",
    "loop_jacobian",
    "loop_spectral_radius",
    "observer_constants",
    "observer_error_at",
    "observer_errors",
    "observer_polynomial",
    "operating_point",
    "reference_disturbance",
    "reference_disturbance_rate",
    "routh_hurwitz",
    "spectral_abscissa",
    "spectral_radius",
    "stability_radius",
    "steady_observer_error",
    "steady_tracking_error",
    "theorem1_bound",
    "theorem1_restart",
    "theorem1_time",
    "theorem2_bound",
    "theorem2_time",
    "tracking_bound",
    "tracking_error_at",
    "tracking_errors",
    "true_input_gains",
    "window_bounds",
]
