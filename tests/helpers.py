"""Shared test plans: short octagons keep rollouts quick.

``SHORT_PLAN`` (2.8 s) for single rollouts; ``TUNING_SHORT_PLAN`` (1.2 s, the tuning plan's
shape) for objectives evaluated many times; ``TINY_PLAN`` (1.0 s) for checks of the
planner and of limits; ``SWEEP_PLAN`` (3.5 s: the 1 s approach leaves
the observer's steady window of the theorems) for sweeps. ``nominal_run``: one rollout on
``SHORT_PLAN``, shared by the modules that check a run. ``octagon_at_rest`` and
``octagon_moving_start``: the default octagon at 1 ms with and without its start from rest,
planned once per session. ``warp_by_quadrature``: the start ramp integrated numerically.
``synthetic_sweep``: a sweep result with known values, for the analysis, file and figure tests.
``compilations``: the XLA compilations (and compilation-cache reads) JAX makes in a block.
"""

import contextlib
import functools

import numpy as np

import ladrc_jax as lj

SHORT_PLAN = lj.OctagonPlan(approach_time=0.3, segment_time=0.3, hold_time=0.0)
TUNING_SHORT_PLAN = lj.OctagonPlan(approach_time=0.3, segment_time=0.1, hold_time=0.0)
SWEEP_PLAN = lj.OctagonPlan(approach_time=1.0, segment_time=0.3, hold_time=0.0)
TINY_PLAN = lj.OctagonPlan(approach_time=0.1, segment_time=0.1, hold_time=0.0)


@functools.lru_cache(maxsize=1)
def nominal_run():
    """(arm, ref, Table 1 LADRC gains, Trajectory) of the nominal scenario on ``SHORT_PLAN``,
    simulated once per test session and shared by the modules that check a run."""
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm, dt=1e-3, plan=SHORT_PLAN)
    lad, _ = lj.paper_gains("simulation")
    return arm, ref, lad, lj.simulate(arm, lad, ref, lj.scenario("nominal", plan=SHORT_PLAN))


@functools.lru_cache(maxsize=1)
def octagon_at_rest():
    """The default octagon reference at dt = 1 ms (it starts from rest)."""
    return lj.octagon_reference(lj.ArmParams(), dt=1e-3)


@functools.lru_cache(maxsize=1)
def octagon_moving_start():
    """The default plan without the start ramp: the escape leaves A at the paper's rate."""
    return lj.octagon_reference(lj.ArmParams(), dt=1e-3, plan=lj.OctagonPlan(start_ramp=0.0))


def warp_by_quadrature(t, T):
    """sigma(t), sigma'(t) of the start ramp from the septic step by the trapezoidal rule
    on a fine grid, independent of ``time_warp``."""
    s = np.linspace(0.0, 1.0, 200_001)
    rate = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    area = np.concatenate([[0.0], np.cumsum((rate[1:] + rate[:-1]) / 2 * np.diff(s))]) * T
    inside = t < T
    sigma = np.where(inside, np.interp(np.minimum(t, T), s * T, area), t - T + area[-1])
    return sigma, np.where(inside, np.interp(np.minimum(t, T) / T, s, rate), 1.0)


def synthetic_sweep(coords, attrs=None, **data):
    """A ``tuning.sweep_io.SweepResult`` on the grid ``coords`` ({axis: values}) with known
    values: observer errors ``C / wo^(3 - i)`` under a bound twice as large, tracking errors
    ``1 / wc`` under ``2 / wc``, the linear spectral radius crossing 1 at wo = 1000 rad/s (the
    points beyond it diverged); fields in ``data`` replace these, the others are zero."""
    from tuning.sweep_io import FIELDS, SweepResult, field_shape

    dims = tuple(coords)
    mesh = np.meshgrid(*[np.asarray(coords[d], float) for d in dims], indexing="ij")
    grid = dict(zip(dims, mesh, strict=True))
    shape = mesh[0].shape
    wo = grid.get("wo", np.full(shape, 300.0))
    wc = grid.get("wc", np.full(shape, 20.0))
    two = np.stack([wo, wo], axis=-1)
    i = np.arange(3)
    obs = 1e3 * two[..., None] ** -(3.0 - i)
    rho = np.stack([wo / 1000.0] * 2, axis=-1)
    out = {k: np.zeros(shape + field_shape(k)) for k in FIELDS}
    out.update(
        wo_eff=two, wc_eff=np.stack([wc, wc], axis=-1),
        b0_eff=np.broadcast_to([20.0, 55.0], shape + (2,)).copy(),
        b_range=np.broadcast_to([[19.0, 21.0], [50.0, 60.0]], shape + (2, 2)).copy(),
        obs_err_max=obs, sigma=2 * obs, sigma_apriori=2 * obs,
        track_err_max=np.broadcast_to((1 / wc)[..., None, None], shape + (2, 2)).copy(),
        rho_linear=rho, rho_loop=np.max(rho, axis=-1), diverged=(wo >= 1000.0).astype(float),
        rms_error_m=np.where(wo >= 1000.0, np.inf, 1e-2 / wc + 1.0 / wo),
        max_error_m=np.where(wo >= 1000.0, np.inf, 3e-2 / wc),
    )
    out["lambda_steady"] = out["lambda_paper"] = 2 * out["track_err_max"]
    out.update({k: np.asarray(v, float) for k, v in data.items()})
    base = {"eso": "zoh", "dtype": "float64", "dt": 1e-3, "scenario": "nominal",
            "steady_start": 1.0, "noise_std": [0.0, 0.0], "u_max": [None, None]}
    return SweepResult(dims, {d: np.asarray(coords[d], float) for d in dims}, out,
                       dict(FIELDS), {**base, **(attrs or {})})


@contextlib.contextmanager
def compilations():
    """Within the block, the list of the programs (``fun_name``) that JAX compiles or reads
    back from the compilation cache (its ``backend_compile`` events)."""
    import jax
    from jax._src import monitoring

    seen = []

    def listen(event, secs, **kw):
        if "backend_compile" in event:
            seen.append(kw.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield seen
    finally:
        monitoring.unregister_event_duration_listener(listen)
