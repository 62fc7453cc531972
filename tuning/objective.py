"""Tuning objectives: one scalar, differentiable cost of controller gains over a scenario set.

Why not tracking error alone: Theorems 1-2 make the error fall as wc and wo rise, so minimising
it only drives the bandwidths to the discrete stability edge. What limits bandwidth on a real
arm is measurement noise amplified into the torque, torque saturation and robustness over
operating conditions, so the default objective puts all of these in one number.

For one scenario s (a rollout of n samples; e_k = x_k - x_ref_k the Cartesian error (m),
u_k the applied torque (N m), u_max the actuator limit (N m)):

    J_s = w_track      * mean_k |e_k|^2           / e0^2
        + w_effort     * mean_k |u_k|^2           / u0^2
        + w_increment  * mean_k |u_k - u_{k-1}|^2 / du0^2
        + w_saturation * mean_k sum_j relu(|u_kj| / u_max_j - rho)^2 / (1 - rho)^2

and the objective is the mean of J_s over the set (``reduce="mean"``) or a smooth worst case
``tau log(mean_s exp(J_s / tau))`` (``reduce="max"``, temperature ``tau``; it lies between the
mean and the max and tends to the max as tau -> 0). A diverged rollout gives ``inf``.

Default weights and scales (``Weights`` / ``ObjectiveConfig``; each term is 1 at its scale):

- tracking, e0 = 0.1 mm RMS Cartesian error, weight 1: the paper's simulated LADRC tracks the
  octagon to a few 0.1 mm, so 0.1 mm is the resolution at which tracking differences matter.
- control increments, du0 = 0.1 N m RMS change of torque per 1 ms sample, weight 1: the
  increment is where sensor noise amplified by a high observer bandwidth shows up (the
  torque chatter heats motors and excites gears); at the default noise the Table 1 gains
  (wo = 500 rad/s) chatter about 0.7 N m per sample, so this term makes Table 1 non-optimal.
- control effort, u0 = 1 N m RMS torque, weight 0: the torque the path and gravity need hardly
  depends on the gains, so the term mostly adds a constant; it is there for user objectives
  and is reported.
- saturation, onset rho = 0.8 of u_max, weight 1: zero while the torque stays below 80 % of the
  limit, 1 for a torque pinned at the limit (N m cancel); keeps the gains off the limiter.

Realism added to every scenario of the set (unless the scenario already sets it): Gaussian
angle noise 1e-4 rad (0.1 mrad, an encoder-grade sensor) drawn from fixed PRNG keys (common
random numbers: the objective is a deterministic function of the gains), and a smooth torque
limit u_max tanh(u / u_max) with u_max = (8, 8) N m (about twice the peak torque that the
1.5 kg payload needs on the tuning path), so gradients exist through the limiter.

Rollouts use ``TUNING_PLAN``: the default octagon geometry with 0.5 s edges and no final hold
(5.125 s with the default start from rest, 5126 samples at 1 ms; the approach leg keeps the
default 1 s because a shorter one makes the singular start's escape far more violent). It is
about half the cost of the paper's 9.5 s plan and moves twice as fast, so tracking
differences show more.

One module past 400 lines: the configuration, the scenario set, the cost and its breakdown
are read together, and ``CustomObjective`` has to keep the same interface.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

import ladrc_jax as lj
from ladrc_jax.errors import InputError, InputTypeError
from ladrc_jax.params import check_range, device_array
from ladrc_jax.program_args import arguments, values
from tuning.cache import memoised_program

TUNING_PLAN = lj.OctagonPlan(approach_time=1.0, segment_time=0.5, hold_time=0.0)

DEFAULT_NOISE_STD = 1e-4  # rad
DEFAULT_U_MAX = (8.0, 8.0)  # N m
# Scenario set tuned on: payloads 0, 0.75, 1.5 kg and the two disturbance patterns.
DEFAULT_SCENARIOS = ("nominal", "nominal@0.75", "nominal@1.5", "corner_steps", "edge_steps")
REDUCTIONS = ("mean", "max")


class Weights(NamedTuple):
    """Dimensionless multipliers of the four terms (arrays allowed: ``vmap`` over them).

    Attributes
    ----------
    track : weight of mean |e|^2 / e0^2 (Cartesian tracking).
    effort : weight of mean |u|^2 / u0^2 (torque).
    increment : weight of mean |u_k - u_{k-1}|^2 / du0^2 (torque chatter, noise).
    saturation : weight of the saturation penalty.
    """

    track: Any = 1.0
    effort: Any = 0.0
    increment: Any = 1.0
    saturation: Any = 1.0


class Terms(NamedTuple):
    """Raw per-scenario terms, each (S,) (or (..., S) under vmap).

    Attributes
    ----------
    track : mean |e|^2 (m^2).  effort : mean |u|^2 (N^2 m^2).
    increment : mean |u_k - u_{k-1}|^2 (N^2 m^2).  saturation : penalty (dimensionless).
    diverged : bool.
    """

    track: Any
    effort: Any
    increment: Any
    saturation: Any
    diverged: Any


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """Static settings of an objective (hashable).

    Attributes
    ----------
    e0 : tracking scale (m).  u0 : torque scale (N m).  du0 : increment scale (N m/sample).
    sat_onset : fraction rho of u_max where the saturation penalty starts, in [0, 1).
    reduce : "mean" or "max" (smooth worst case) over the scenario set.
    temperature : tau of the smooth max (units of J), > 0.
    loop : ``ladrc_jax.LoopOptions`` of the rollouts (integrator, substeps, observer,
        divergence threshold); the control period is the reference's.
    """

    e0: float = 1e-4
    u0: float = 1.0
    du0: float = 0.1
    sat_onset: float = 0.8
    reduce: str = "mean"
    temperature: float = 1.0
    loop: lj.LoopOptions = lj.LoopOptions()

    def __post_init__(self):
        for name in ("e0", "u0", "du0", "temperature"):
            check_range(f"ObjectiveConfig.{name}", getattr(self, name), 0.0)
        check_range("ObjectiveConfig.sat_onset", self.sat_onset, 0.0, 0.999, lo_open=False)
        if self.reduce not in REDUCTIONS:
            raise InputError(f"ObjectiveConfig.reduce={self.reduce!r} is not allowed; choose one"
                             f" of {REDUCTIONS}")
        if not isinstance(self.loop, lj.LoopOptions):
            raise InputTypeError(f"ObjectiveConfig.loop must be LoopOptions, got"
                            f" {type(self.loop).__name__}")


def parse_spec(spec: str) -> tuple[str, float | None]:
    """Split a scenario spec ``NAME`` or ``NAME@KG`` (payload override in kg)."""
    name, _, payload = str(spec).partition("@")
    if name not in lj.SCENARIOS:
        raise InputError(f"scenario {spec!r}: name {name!r} is not allowed; choose one of"
                         f" {list(lj.SCENARIOS)} (optionally NAME@PAYLOAD_KG)")
    if not payload:
        return name, None
    try:
        kg = float(payload)
    except ValueError:
        raise InputError(f"scenario {spec!r}: payload {payload!r} is not a number (kg)") from None
    if not (kg >= 0 and np.isfinite(kg)):
        raise InputError(f"scenario {spec!r}: payload {kg} is out of range; allowed [0, inf) kg")
    return name, kg


def realistic(s: lj.Scenario, noise_std: float = DEFAULT_NOISE_STD,
              u_max=DEFAULT_U_MAX) -> lj.Scenario:
    """Add the objective's noise and smooth torque limit to a scenario that has none."""
    over = {"smooth_sat": device_array(1.0, s.smooth_sat.dtype)}
    if not np.any(np.asarray(s.noise_std) > 0):
        over["noise_std"] = device_array(noise_std, s.noise_std.dtype, (2,))
    if not np.any(np.isfinite(np.asarray(s.u_max))):
        over["u_max"] = device_array(u_max, s.u_max.dtype, (2,))
    return lj.check_scenario(s._replace(**over))


def check_unique(specs: Sequence) -> None:
    """``InputError`` when a scenario spec is given more than once (the results are keyed by
    spec, so a repeat would silently collapse)."""
    texts = [s for s in specs if isinstance(s, str)]
    repeated = sorted({s for s in texts if texts.count(s) > 1})
    if repeated:
        raise InputError(f"scenarios: {repeated} given more than once; each scenario may"
                         " appear once")


def check_specs(specs: Sequence) -> None:
    """Raise ``InputError`` for an empty set, a repeated spec or a spec ``parse_spec``
    refuses: the checks of ``build_scenarios`` that need no work, for a caller to make
    before any."""
    if len(specs) == 0:
        raise InputError("scenarios: an empty set is not allowed; give at least one")
    check_unique(specs)
    for spec in specs:
        if not isinstance(spec, lj.Scenario):
            parse_spec(spec)


def build_scenarios(specs: Sequence, *, plan: lj.OctagonPlan = TUNING_PLAN, seed: int = 0,
                    noise_std: float = DEFAULT_NOISE_STD, u_max=DEFAULT_U_MAX):
    """Scenarios from specs (``NAME``, ``NAME@KG`` or ``Scenario`` objects).

    Scenario i gets the noise key ``PRNGKey(seed + i)`` (specs only; a given ``Scenario`` keeps
    its own key) and the realism of ``realistic``.

    Returns
    -------
    (names tuple, list of Scenario)
    """
    check_specs(specs)
    names, out = [], []
    for i, spec in enumerate(specs):
        if isinstance(spec, lj.Scenario):
            names.append(f"scenario{i}")
            out.append(realistic(spec, noise_std, u_max))
            continue
        name, kg = parse_spec(spec)
        over = {} if kg is None else {"payload": kg}
        names.append(str(spec))
        out.append(realistic(lj.scenario(name, plan=plan, seed=seed + i, **over),
                             noise_std, u_max))
    return tuple(names), out


def heldout_scenarios(*, plan: lj.OctagonPlan = TUNING_PLAN, seed: int = 1000,
                      noise_std: float = DEFAULT_NOISE_STD, u_max=DEFAULT_U_MAX):
    """Scenarios not used in tuning: payloads 0.3 and 1.0 kg, and the default pulses moved to
    the other corners (0, 2, 4, 6) and the other mid-edges (1, 3, 5, 7), all with noise keys
    ``PRNGKey(seed + i)`` (a seed the tuning set does not use).

    Returns
    -------
    (names tuple, list of Scenario)
    """
    corners = plan.corner_times()[[0, 2, 4, 6]]
    edges = plan.edge_times()[[1, 3, 5, 7]]
    table = [("payload@0.3", dict(payload=0.3)), ("payload@1.0", dict(payload=1.0)),
             ("corner_steps@other", lj.pulses(corners)), ("edge_steps@other", lj.pulses(edges))]
    names, out = [], []
    for i, (name, fields) in enumerate(table):
        names.append(name)
        out.append(realistic(lj.scenario("nominal", plan=plan, seed=seed + i, **fields),
                             noise_std, u_max))
    return tuple(names), out


def terms_reducer(s: lj.Scenario, sat_onset: float, n: int, dtype) -> lj.Reducer:
    """The reducer of one scenario's raw ``Terms``: the four sums of the module docstring over
    the n steps (a diverged step and the steps after it add nothing), divided by n."""
    umax = jnp.where(jnp.isfinite(s.u_max), s.u_max, 1.0)
    limited = jnp.isfinite(s.u_max)

    def update(acc, r: lj.StepRecord):
        u_prev, total = acc
        e = r.x - r.x_r
        du = jnp.where(r.k > 0, r.u - u_prev, 0.0)
        over = jnp.where(limited, jnp.maximum(jnp.abs(r.u) / umax - sat_onset, 0.0), 0.0)
        inc = jnp.stack([jnp.sum(e**2), jnp.sum(r.u**2), jnp.sum(du**2), jnp.sum(over**2)])
        return (r.u, total + jnp.where(r.diverged, 0.0, inc)), None

    def finish(acc, outs, carry):
        mean = acc[1] / n
        return Terms(mean[0], mean[1], mean[2], mean[3] / (1.0 - sat_onset) ** 2,
                     carry.diverged)

    return lj.Reducer(lambda carry0: (jnp.zeros(2, dtype), jnp.zeros(4, dtype)), update, finish)


class ObjectiveArrays(NamedTuple):
    """The arrays of an ``Objective`` that its programs take as arguments
    (``Objective.arrays``)."""

    arm: Any
    reference: Any
    scenarios: Any


@dataclasses.dataclass(frozen=True, eq=False)
class Objective:
    """A scalar objective of controller gains over a stacked scenario set.

    Call it as ``objective(gains, weights=None, remat=False)``: pure ``jnp``, so ``jit``,
    ``vmap`` (over gains and over ``weights``) and ``grad`` go through it. ``remat=True`` wraps
    the rollout step in ``jax.checkpoint`` (cheaper reverse-mode gradients).

    Attributes
    ----------
    arm : nominal ``ArmParams`` (each scenario modifies it as its plant).
    reference : tuning ``Reference`` (from ``plan``).
    scenarios : stacked ``Scenario`` with leading axis S.
    names : (S,) scenario names.
    weights : default ``Weights``.
    config : ``ObjectiveConfig``.
    plan : the ``OctagonPlan`` of the reference.
    constraint : ``tuning.constraints.MarginLimit`` or None: loop-margin constraints whose
        barrier is added to the value (``make_objective(constraints=...)``).
    arrays : ``ObjectiveArrays`` of ``arm``, ``reference`` and ``scenarios`` as
        ``ladrc_jax.program_args.Argument`` s (set from them): the stored programs take the
        arm, the reference and the scenario set as arguments, so another seed (other noise
        keys), other loads and pulses, another arm or another plan of the same shapes reuse
        the compiled programs; results kept by value still tell them apart. ``arm``,
        ``reference`` and ``scenarios`` themselves are left out of digests
        (``ladrc_jax.value_cache.feed_value``): this field stands for them. So are
        ``names`` (labels: ``--scenarios nominal@0.5`` after ``nominal@0.75`` reuses the
        programs too).
    """

    arm: lj.ArmParams = dataclasses.field(metadata={"digest": False})
    reference: lj.Reference = dataclasses.field(metadata={"digest": False})
    scenarios: lj.Scenario = dataclasses.field(metadata={"digest": False})
    names: tuple = dataclasses.field(metadata={"digest": False})  # labels only
    weights: Weights
    config: ObjectiveConfig
    plan: lj.OctagonPlan
    constraint: Any = None
    arrays: ObjectiveArrays = dataclasses.field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "arrays", arguments(
            ObjectiveArrays(self.arm, self.reference, self.scenarios)))

    @property
    def n_scenarios(self) -> int:
        return len(self.names)

    @property
    def n_steps(self) -> int:
        return int(self.reference.t.shape[0])

    def scenario(self, i: int) -> lj.Scenario:
        """Scenario i of the set (unstacked; numpy leaves, indexed on the host)."""
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[i], self.scenarios)

    @property
    def dt(self) -> float:
        """Control period (s): the reference's sampling."""
        return lj.reference_dt(self.reference)

    @property
    def options(self) -> lj.LoopOptions:
        """Loop settings of the rollouts (``config.loop``)."""
        return self.config.loop

    def _traced(self) -> "ObjectiveArrays":
        """The arm, reference and stacked scenarios in traced code: the program's arguments
        where it takes them (``arrays``), the values elsewhere."""
        return values(self.arrays)

    def _rollout_terms(self, a: "ObjectiveArrays", gains, s, remat: bool) -> Terms:
        """Raw terms of one rollout: ``gains`` on scenario ``s`` (both unbatched) with the
        arm and reference of ``a`` (``_traced()``)."""
        ref = a.reference
        reducer = terms_reducer(s, self.config.sat_onset, ref.t.shape[0], ref.x.dtype)
        return lj.run_loop(a.arm, gains, ref, s, reducer, dt=self.dt, options=self.options,
                           remat=remat)

    def terms(self, gains, remat: bool = False) -> Terms:
        """Raw terms per scenario, each (S,)."""
        gains, a = lj.as_arrays(gains), self._traced()
        return jax.vmap(lambda s: self._rollout_terms(a, gains, s, remat))(a.scenarios)

    def batched_terms(self, gains, remat: bool = False) -> Terms:
        """``terms`` of K gain sets (leading axis K), each (K, S), as one vmap over K x S
        rollouts. The same numbers as ``jax.vmap(terms)``; the rollout loop then runs over
        one lane axis instead of two nested ones, which XLA:CPU compiles into a loop about
        1.9x faster for 16 gain sets (the reverse-mode gradient 1.8x; docs/tune_time.md)."""
        gains, a = lj.as_arrays(gains), self._traced()
        k, s = jax.tree_util.tree_leaves(gains)[0].shape[0], self.n_scenarios
        lane_gains = jax.tree_util.tree_map(lambda x: jnp.repeat(x, s, axis=0), gains)
        lane_scen = jax.tree_util.tree_map(
            lambda x: jnp.tile(x, (k,) + (1,) * (jnp.ndim(x) - 1)), a.scenarios)
        t = jax.vmap(lambda g, sc: self._rollout_terms(a, g, sc, remat))(lane_gains, lane_scen)
        return jax.tree_util.tree_map(lambda x: x.reshape((k, s) + x.shape[1:]), t)

    def concrete_terms(self, gains) -> Terms:
        """``terms(gains)`` evaluated by a compiled program kept per objective value."""
        tree = jax.tree_util.tree_structure(Terms(*(0,) * len(Terms._fields)))
        fn = memoised_program("objective terms", self, lambda: self.terms, tree)
        return fn(lj.as_arrays(gains))

    def per_scenario(self, terms: Terms, weights: Weights | None = None):
        """J_s of each scenario, (S,), from raw ``terms``; ``inf`` where diverged."""
        w = self.weights if weights is None else weights
        c = self.config
        j = (w.track * terms.track / c.e0**2 + w.effort * terms.effort / c.u0**2
             + w.increment * terms.increment / c.du0**2 + w.saturation * terms.saturation)
        return jnp.where(terms.diverged, jnp.inf, j)

    def reduce(self, per_scenario):
        """Mean or smooth max over the last axis (the scenario set)."""
        if self.config.reduce == "mean":
            return jnp.mean(per_scenario, axis=-1)
        tau = self.config.temperature
        n = per_scenario.shape[-1]
        return tau * (jax.nn.logsumexp(per_scenario / tau, axis=-1) - jnp.log(n))

    def __call__(self, gains, weights: Weights | None = None, remat: bool = False,
                 barrier: bool = True, slack=None):
        """The objective; with loop constraints (``constraint``, a
        ``tuning.constraints.MarginLimit``) times (1 + their barrier) unless
        ``barrier=False``. ``slack``: the constraints' (c, 2) slacks at ``gains`` as a
        function of them (``tuning.constraints.frozen_slack``) instead of computing the
        margins here."""
        j = self.reduce(self.per_scenario(self.terms(gains, remat), weights))
        if barrier and self.constraint is not None:
            b = (self.constraint.barrier(gains) if slack is None
                 else self.constraint.barrier_of(slack))
            j = j * (1.0 + b)  # relative barrier (constraints)
        return j

    def batched(self, gains, weights: Weights, remat: bool = False, barrier: bool = True,
                slack=None):
        """``jax.vmap(self)(gains, weights)``, (K,), with the rollouts of all K gain sets on
        one lane axis (``batched_terms``); ``weights`` batched along K too; ``slack`` (K, c,
        2) as in ``__call__``."""
        terms = self.batched_terms(gains, remat)
        j = jax.vmap(lambda t, w: self.reduce(self.per_scenario(t, w)))(terms, weights)
        if barrier and self.constraint is not None:
            b = (jax.vmap(self.constraint.barrier)(lj.as_arrays(gains)) if slack is None
                 else jax.vmap(self.constraint.barrier_of)(slack))
            j = j * (1.0 + b)
        return j

    def breakdown(self, gains, weights: Weights | None = None) -> dict:
        """Concrete per-scenario figures (floats): J_s, weighted terms and RMS values.

        Returns
        -------
        {"objective": float, "scenarios": {name: {...}}} with per scenario: ``objective``,
        ``track_rms_m``, ``effort_rms_Nm``, ``increment_rms_Nm``, ``saturation``,
        ``diverged``.
        """
        t = jax.tree_util.tree_map(np.asarray, self.concrete_terms(gains))
        js = np.asarray(self.per_scenario(Terms(*map(jnp.asarray, t)), weights))
        scen = {}
        for i, name in enumerate(self.names):
            div = bool(t.diverged[i])
            scen[name] = {
                "objective": float(js[i]),
                "track_rms_m": float("inf") if div else float(np.sqrt(t.track[i])),
                "effort_rms_Nm": float("inf") if div else float(np.sqrt(t.effort[i])),
                "increment_rms_Nm": float("inf") if div else float(np.sqrt(t.increment[i])),
                "saturation": float("inf") if div else float(t.saturation[i]),
                "diverged": div,
            }
        total = float(self.reduce(jnp.asarray(js)))
        return {"objective": total, "scenarios": scen}

    def simulate(self, gains, i: int = 0) -> lj.Trajectory:
        """Full ``Trajectory`` of scenario i with ``ladrc_jax.simulate`` (figures, metrics)."""
        return lj.simulate(self.arm, gains, self.reference, self.scenario(i),
                           options=self.options)

    def metrics(self, gains) -> dict:
        """``ladrc_jax.tracking_metrics`` of every scenario, {name: dict}."""
        return {name: lj.tracking_metrics(self.simulate(gains, i))
                for i, name in enumerate(self.names)}

    def with_weights(self, weights: Weights) -> "Objective":
        return dataclasses.replace(self, weights=weights)

    def plant_arms(self) -> list:
        """The plant ``ArmParams`` of each scenario (payload, mass and armature applied)."""
        # one program, not one per operation; numpy leaves, so indexing them is no operation
        arms = jax.tree_util.tree_map(np.asarray, _plant_arms(self.arm, self.scenarios))
        return [jax.tree_util.tree_map(lambda x, i=i: x[i], arms)
                for i in range(self.n_scenarios)]


@dataclasses.dataclass(frozen=True, eq=False)
class CustomObjective:
    """Wrap a user function of the gains as an objective that ``fit`` and the baselines take.

    ``fn(gains, weights) -> scalar`` must be pure ``jnp`` (``jit`` / ``vmap`` / ``grad``); it
    may ignore ``weights``. A value that is not finite marks an inadmissible point.

    Attributes
    ----------
    fn : the function.
    weights : passed to ``fn`` when the caller gives none (any pytree of arrays).
    cost : forward rollouts one evaluation costs (for budgets), >= 1.
    names : labels of what ``fn`` evaluates.
    n_steps : rollout length (informational).
    """

    fn: Any
    weights: Any = Weights()
    cost: int = 1
    names: tuple = ("custom",)
    n_steps: int = 0

    @property
    def n_scenarios(self) -> int:
        return int(self.cost)

    def __call__(self, gains, weights=None, remat: bool = False):
        return self.fn(gains, self.weights if weights is None else weights)


@jax.jit
def _plant_arms(arm, scenarios):
    """``lj.plant_arm`` of every scenario of the stacked ``scenarios``: leaves (S, ...)."""
    return jax.vmap(lambda s: lj.plant_arm(arm, s))(scenarios)


def make_objective(arm: lj.ArmParams | None = None, scenarios: Sequence = DEFAULT_SCENARIOS, *,
                   plan: lj.OctagonPlan = TUNING_PLAN, weights: Weights = Weights(),
                   config: ObjectiveConfig = ObjectiveConfig(), dt: float = 1e-3, seed: int = 0,
                   noise_std: float = DEFAULT_NOISE_STD, u_max=DEFAULT_U_MAX,
                   reference: lj.Reference | None = None, constraints=None) -> Objective:
    """Build the tuning objective (module docstring for the terms and defaults).

    Parameters
    ----------
    arm : nominal arm; default ``ArmParams()``.
    scenarios : specs ``NAME`` / ``NAME@KG`` or ``Scenario`` objects; default
        payload 0, 0.75 and 1.5 kg, corner_steps, edge_steps.
    plan : octagon timing of the rollouts (``TUNING_PLAN``: 5 s).
    weights, config : see ``Weights`` and ``ObjectiveConfig``.
    dt : control period (s) of the reference built from ``plan`` (a given ``reference``
        sets its own).
    seed : noise keys are ``PRNGKey(seed + i)`` for scenario i.
    noise_std : angle noise std (rad) added where a scenario has none.
    u_max : (2,) smooth torque limit (N m) added where a scenario has none.
    reference : precomputed reference for ``plan`` (computed when omitted).
    constraints : ``tuning.constraints.Constraints`` over the operating envelope (minimum
        phase margin, maximum Ms, ...; ``Constraints()`` gives 45 deg and 2.0), enforced by
        the barrier method of ``tuning.constraints``; None for none.
    """
    arm = lj.ArmParams() if arm is None else arm
    lj.check_arm(arm)
    check_range("noise_std", noise_std, 0.0, lo_open=False)
    check_range("u_max", u_max, 0.0, allow_inf=True)  # inf: no limit
    names, scens = build_scenarios(scenarios, plan=plan, seed=seed, noise_std=noise_std,
                                   u_max=u_max)
    if reference is None:
        reference = lj.octagon_reference(arm, dt=dt, plan=plan)
    lj.reference_dt(reference)  # a reference the loop can run on (validated here)
    obj = Objective(lj.as_arrays(arm), reference, lj.stack_scenarios(scens), names,
                    Weights(*(float(w) for w in weights)), config, plan)
    if constraints is not None:
        from tuning.constraints import margin_limit

        obj = dataclasses.replace(obj, constraint=margin_limit(obj, constraints))
    return obj


def make_heldout(objective: Objective, seed: int = 1000) -> Objective:
    """The held-out objective of ``objective``: same weights, config, arm and plan, scenarios
    from ``heldout_scenarios`` (other payloads, other pulse times, other noise keys)."""
    s0 = objective.scenario(0)
    noise = float(np.max(np.asarray(s0.noise_std)))
    umax = np.asarray(s0.u_max)
    umax = tuple(umax) if np.all(np.isfinite(umax)) else DEFAULT_U_MAX
    names, scens = heldout_scenarios(plan=objective.plan, seed=seed, noise_std=noise,
                                     u_max=umax)
    return dataclasses.replace(objective, scenarios=lj.stack_scenarios(scens), names=names)
