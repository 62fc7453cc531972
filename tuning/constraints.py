"""Loop-margin constraints over an operating envelope, for tuning that a control engineer
would deploy.

A ``Constraints`` spec (minimum phase margin, maximum peak sensitivity Ms, optional minimum
upper / lower gain margins and maximum sensor-noise -> torque gain) is bound to an objective's
operating envelope as a ``MarginLimit``: every joint's discrete loop
(``ladrc_jax.margins``) at theta2 samples along the tuning reference x the payloads 0, 0.75 and
1.5 kg of ``ladrc-jax analyze``'s envelope and those of the scenario set, each true input gain
b optionally scaled by a b/b0 uncertainty range (robust mode).

Per joint and constraint, the worst case over the envelope is a smooth surrogate that never
flatters: a soft minimum ``-tau log sum exp(-x / tau)`` (<= the true minimum) of the phase
and gain margins, and a soft maximum (>= the true maximum) of Ms and the noise gain. Each is
turned into a normalised slack

    s = (value - limit) / scale  (lower limits),   s = (limit - value) / scale  (upper),

positive when the constraint holds (``SCALES``: 5 deg, 0.2 in Ms, 1 dB, 10 % of the noise
limit). A closed loop that is unstable at any envelope point has slack -1.

How the constraints are enforced (an interior-point method in three parts):

1. **Feasible start.** ``restore`` moves an infeasible start into the feasible set by
   minimising the squared violations sum relu(0.5 - s)^2 with the same optimiser and
   accept/reject rule as ``tuning.fit`` (margins only: no rollouts). If it cannot, a
   ``ConstraintError`` names the constraint and the best value reached.
2. **Barrier.** The objective J becomes J (1 + weight * sum b(s)), with b(s) = -log s + s - 1
   for 0 < s < 1, 0 for s >= 1 and +inf for s <= 0: zero deep inside, C^1 at s = 1, infinite
   at the boundary. Multiplying makes it scale-free (the balance is between the relative
   gradient of J and the barrier's, whatever J's units and size): it keeps the optimiser off
   the boundary while the tracking terms push towards it.
3. **Hard acceptance.** ``MarginLimit`` is a drop-in ``StabilityLimit``: its ``radius`` is the
   spectral radius where every constraint holds and ``rho_max (1 + violation)`` where one
   does not, so the fit's accept rule, the search baselines' screening and ``check_start``
   refuse every infeasible point. The final gains therefore satisfy every constraint on the
   tuning envelope (by the surrogates, conservatively).

The margins of K designs are one compiled program (``MarginLimit.margins_program``: the
values, the slacks and their Jacobian with respect to wc, wo, b0): the report, the
restoration and the tuning iteration (``tuning.fit.compile_step``) read them from it, the
last two through ``frozen_slack``, so a process compiles the margins once.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax import margins as mg
from ladrc_jax.errors import InputError
from ladrc_jax.params import check_range
from ladrc_jax.program_args import Argument, arguments, values
from tuning.cache import memoised_program
from tuning.parameterization import StabilityLimit

# constraint name -> (Margins field, "min" / "max", slack scale)
CONSTRAINTS = {
    "min_phase_margin_deg": ("phase_margin_deg", "min", 5.0),
    "max_ms": ("ms", "max", 0.2),
    "min_gain_margin_up_db": ("gain_margin_up_db", "min", 1.0),
    "min_gain_margin_down_db": ("gain_margin_down_db", "min", 1.0),  # of |GM_down| (dB)
    "max_noise_to_torque": ("noise_to_torque", "max", None),  # scale: 10 % of the limit
}
TAU = {"phase_margin_deg": 0.5, "ms": 0.01, "gain_margin_up_db": 0.1,
       "gain_margin_down_db": 0.1, "noise_to_torque": None}  # None: 1 % of the limit
_CAP = {"phase_margin_deg": 180.0, "gain_margin_up_db": 60.0, "gain_margin_down_db": 60.0}
_RESTORE_CHUNK = 25  # restoration steps between feasibility checks
# the restoration gives up when two chunks lowered the least violation by under this fraction
_RESTORE_PLATEAU = 0.01
RESTORE_TARGET = 0.5  # slack the feasibility restoration aims for (2.5 deg, 0.1 in Ms)


class ConstraintError(InputError):
    """No design within the bounds meets a constraint (the CLI exits 2 with it)."""


@dataclasses.dataclass(frozen=True)
class Constraints:
    """Loop-margin requirements over the operating envelope (None: not required).

    Attributes
    ----------
    min_phase_margin_deg : phase margin of every joint's loop at every point (deg); 45.
    max_ms : peak sensitivity max |S| (1/Ms is the distance of L from -1); 2.0.
    min_gain_margin_up_db : upper gain margin (dB): tolerated rise of b over its value.
    min_gain_margin_down_db : size of the lower gain margin (dB, positive number): tolerated
        fall of b (the LADRC loop is conditionally stable).
    max_noise_to_torque : RMS torque per RMS of white sensor noise (N m per rad).
    b_uncertainty : robust mode: every envelope b is also checked at b / r and b r (r >= 1).
    barrier_weight : weight of the log barrier, relative to the objective (J (1 + w B)).
    """

    min_phase_margin_deg: float | None = 45.0
    max_ms: float | None = 2.0
    min_gain_margin_up_db: float | None = None
    min_gain_margin_down_db: float | None = None
    max_noise_to_torque: float | None = None
    b_uncertainty: float = 1.0
    barrier_weight: float = 0.05

    def __post_init__(self):
        for name in CONSTRAINTS:
            v = getattr(self, name)
            if v is not None:
                lo = 1.0 if name == "max_ms" else 0.0
                check_range(f"Constraints.{name}", v, lo, 1e12)
        check_range("Constraints.b_uncertainty", self.b_uncertainty, 1.0, 100.0, lo_open=False)
        check_range("Constraints.barrier_weight", self.barrier_weight, 0.0, 1e12)

    @property
    def active(self) -> tuple:
        """Names of the constraints that are set."""
        return tuple(n for n in CONSTRAINTS if getattr(self, n) is not None)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


NO_CONSTRAINTS = Constraints(None, None)


class MarginReport(NamedTuple):
    """Worst-case surrogate values and slacks of a design (numpy).

    Attributes
    ----------
    values : {constraint name: (2,) worst value per joint}.
    slack : {constraint name: (2,) normalised slack; > 0 holds}.
    stable : (2,) bool, stable at every envelope point.
    feasible : bool.
    """

    values: dict
    slack: dict
    stable: np.ndarray
    feasible: bool


@dataclasses.dataclass(frozen=True, eq=False)
class MarginLimit(StabilityLimit):
    """A ``StabilityLimit`` that also enforces ``Constraints`` (module docstring).

    The constraints' limits are arguments of the programs that evaluate the limit, not
    constants (``ladrc_jax.program_args``): tuning with other limits of the same
    constraints reuses the compiled programs.

    Attributes (besides those of ``StabilityLimit``)
    ----------
    active : names of the constraints that are set (``Constraints.active``).
    levels : ``Argument`` of the (len(active),) limits of ``active`` (``limit_levels``).
    b_uncertainty : ``Constraints.b_uncertainty`` (already applied to ``b``, so left out
        of digests: ``--robust 1.5`` after ``--robust 1.3`` reuses the programs).
    barrier_weight : ``Constraints.barrier_weight`` (a constant of the programs: XLA folds
        it with the objective's other constants, and the default tune keeps its rounding).
    b : (m, 2) true input gains of the envelope points (b_scale applied), per joint; an
        argument of the programs as well (another arm's envelope reuses them; digests
        count ``b_arg`` for it).
    kinds : controllers it applies to (LADRC and PID: the margins exist for both).
    """

    active: tuple = ()
    levels: Any = None
    b_uncertainty: float = dataclasses.field(default=1.0, metadata={"digest": False})
    barrier_weight: float = 0.05
    b: Any = dataclasses.field(default=None, metadata={"digest": False})
    kinds: tuple = ("ladrc", "pid")
    b_arg: Any = dataclasses.field(init=False, repr=False)

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "b_arg", arguments(self.b))  # None stays None

    @property
    def constraints(self) -> Constraints:
        """The spec these limits come from."""
        v = [] if self.levels is None else self.levels.value.tolist()
        set_ = {name: v[i] for i, name in enumerate(self.active)}
        return Constraints(**{name: set_.get(name) for name in CONSTRAINTS},
                           b_uncertainty=self.b_uncertainty,
                           barrier_weight=self.barrier_weight)

    def _level(self, i: int):
        """Entry ``i`` of ``levels`` (a program argument inside its traced programs)."""
        return self.levels.get()[i]

    def _margins(self, gains) -> mg.Margins:
        b = values(self.b_arg)  # the program's argument inside a stored program
        return _points_margins(gains, b, self.dt, self.eso, self.plant)

    def values_and_slack(self, gains):
        """({name: (2,) worst value}, {name: (2,) slack}, (2,) stable, (2,) spectral radius)."""
        m = self._margins(gains)
        stable = jnp.all(m.stable, axis=0)
        radius = jnp.max(m.radius, axis=0)
        values, slack = {}, {}
        for i, name in enumerate(self.active):
            field, how, scale = CONSTRAINTS[name]
            limit = self._level(i)
            x = getattr(m, field)
            if field == "gain_margin_down_db":
                x = -x
            tau = TAU[field] if TAU[field] is not None else 0.01 * limit
            cap = _CAP.get(field, 1e12)
            x = jnp.where(jnp.isfinite(x), x, cap)
            x = jnp.where(jnp.isnan(x), -cap if how == "min" else cap, x)
            if how == "min":
                v = mg.soft_min(x, tau, axis=0)
                s = (v - limit) / scale
            else:
                v = -mg.soft_min(-x, tau, axis=0)
                s = (limit - v) / (scale if scale is not None else 0.1 * limit)
            values[name] = v
            slack[name] = jnp.where(stable, s, -1.0)
        return values, slack, stable, radius

    def radius(self, gains):
        """(2,) feasibility index: the spectral radius where the constraints hold, else
        rho_max (1 + violation) > rho_max (module docstring)."""
        _, slack, stable, rad = self.values_and_slack(gains)
        return self._radius_of(_stacked(slack), stable, rad)

    def _radius_of(self, s, stable, rad):
        """``radius`` from the (c, 2) slacks, (2,) stable flags and (2,) spectral radii."""
        s = jnp.min(s, axis=0) if s.shape[0] else jnp.where(stable, jnp.inf, -1.0)
        viol = jnp.where(s > 0, 0.0, 1e-3 - jnp.where(s > 0, 0.0, s))
        return jnp.where(viol > 0, self.rho_max * (1.0 + viol), rad)

    def barrier(self, gains):
        """weight * sum over joints and constraints of b(s) (module docstring); inf outside."""
        return self.barrier_of(_stacked(self.values_and_slack(gains)[1]))

    def barrier_of(self, s):
        """``barrier`` from the (c, 2) slacks (``LoopSlacks.slack``)."""
        inside = s > 0
        safe = jnp.where(inside, jnp.minimum(s, 1.0), 1.0)
        b = jnp.where(inside, -jnp.log(safe) + safe - 1.0, jnp.inf)
        return self.barrier_weight * jnp.sum(b)

    def violation(self, gains):
        """Sum of relu(RESTORE_TARGET - s)^2: what ``restore`` minimises."""
        return violation_of(_stacked(self.values_and_slack(gains)[1]))

    def report(self, gains) -> MarginReport:
        from ladrc_jax.params import as_arrays

        g = jax.tree_util.tree_map(lambda x: np.asarray(x)[None], as_arrays(gains))
        m = jax.tree_util.tree_map(lambda x: np.asarray(x)[0], self.margins_program()(g))
        values = {k: np.asarray(v, float) for k, v in m.values.items()}
        slack = {k: np.asarray(m.slack[i], float) for i, k in enumerate(self.active)}
        st = np.asarray(m.stable, bool)
        feasible = bool(st.all() and all(np.all(v > 0) for v in slack.values())
                        and np.all(np.asarray(m.radius) < self.rho_max))
        return MarginReport(values, slack, st, feasible)

    def barrier_value(self, gains) -> float:
        """``barrier(gains)`` as a float, from the margins' compiled program
        (``margins_program``)."""
        s = np.array([self.report(gains).slack[n] for n in self.active]).reshape(-1, 2)
        return float(self.barrier_of(jnp.asarray(s, jnp.result_type(float))))

    def margins_program(self, shards: int = 1):
        """The compiled ``LoopSlacks`` of K designs: gains with (K, 2) fields -> fields
        (K, ...). One program per limit (its levels and envelope are arguments) and K: the
        report, the feasibility restoration and the tuning iteration all read their margins
        from it (``tuning.fit.compile_step``), so a process compiles the margins once."""
        tree = jax.tree_util.tree_structure(
            LoopSlacks({n: 0 for n in self.active}, 0, (0, 0, 0), 0, 0))
        return memoised_program("loop margins", self, lambda: jax.vmap(self.slacks), tree,
                                shards=shards)

    def slacks(self, gains) -> "LoopSlacks":
        """``LoopSlacks`` of one design: ``values_and_slack`` with the slacks' Jacobian with
        respect to the gains' first three fields (wc, wo, b0 or kp, ki, kd), by forward
        mode; the fourth (alpha, tf) is a constant of the parameterisation."""
        def stacked(first):
            values, slack, stable, radius = self.values_and_slack(
                type(gains)(*first, *tuple(gains)[3:]))
            s = _stacked(slack)
            return s, (values, s, stable, radius)

        jac, (values, s, stable, radius) = jax.jacfwd(stacked, has_aux=True)(
            tuple(gains)[:3])
        return LoopSlacks(values, s, jac, stable, radius)

    def radius_of(self, m: "LoopSlacks"):
        """``radius`` from a design's ``LoopSlacks`` (fields of one design)."""
        return self._radius_of(m.slack, m.stable, m.radius)


class LoopSlacks(NamedTuple):
    """The constraints' values and slacks of one design and the slacks' Jacobian.

    Attributes
    ----------
    values : {constraint name: (2,) worst value per joint} (``MarginLimit.active``).
    slack : (c, 2) normalised slacks, one row per active constraint (> 0 holds).
    jac : three (c, 2, 2) arrays: d slack[i, j] / d field[k] for the gains' first three
        fields (``MarginLimit.slacks``).
    stable : (2,) bool, stable at every envelope point.
    radius : (2,) worst spectral radius over the envelope.
    """

    values: Any
    slack: Any
    jac: Any
    stable: Any
    radius: Any


def _stacked(slack: dict):
    """The (c, 2) array of a {name: (2,) slack} dict, in its order ((0, 2) when empty)."""
    if not slack:
        return jnp.zeros((0, 2), jnp.result_type(float))
    return jnp.stack(list(slack.values()))


def violation_of(s):
    """``MarginLimit.violation`` from the (c, 2) slacks."""
    return jnp.sum(jnp.maximum(RESTORE_TARGET - s, 0.0) ** 2)


@jax.custom_jvp
def frozen_slack(gains, slack, jac):
    """``slack`` (c, 2), with the derivative of the slacks at ``gains`` (``jac``, a
    ``LoopSlacks.jac``): the margins computed by ``MarginLimit.margins_program`` enter a
    traced objective as a function of the gains without being computed again (its
    tangent is exact at ``gains``, so reverse and forward mode give the margins' gradient)."""
    return slack


@frozen_slack.defjvp
def _frozen_slack_jvp(primals, tangents):
    gains, slack, jac = primals
    d_gains, d_slack, _ = tangents
    d = d_slack
    for j, dg in zip(jac, tuple(d_gains)[:3], strict=True):
        d = d + jnp.einsum("...k,k->...", j, dg)
    return slack, d


@partial(jax.jit, static_argnames=("dt", "eso", "plant"))
def _points_margins(gains, b, dt, eso, plant) -> mg.Margins:
    """``Margins`` at the envelope points ``b`` (m, 2), fields (m, 2). Jitted so that the
    objective's barrier, the feasibility index and the report trace it once per process; dt,
    eso and plant are static, so its constants are folded as they were inline."""

    def at(bj, j):
        return mg.joint_margins(gains, j, bj, dt, eso, plant)

    # one program for both joints (the joint picks its gains by index): half the HLO of a
    # loop over the joints, so the programs that hold it compile and load faster
    over_points = jax.vmap(at, in_axes=(0, None))
    return jax.vmap(over_points, in_axes=(1, 0), out_axes=-1)(b, jnp.arange(2))  # (m, 2)


def margin_limit(objective, constraints: Constraints, n_theta: int = 12,
                 rho_max: float | None = None) -> MarginLimit:
    """Bind ``constraints`` to ``objective``'s envelope: theta2 along its reference, payloads
    0, 0.75, 1.5 kg (the analysis envelope of ``ladrc-jax analyze``) and those of its scenario
    set, b scaled by (1/r, 1, r) in robust mode."""
    from tuning.parameterization import stability_limit

    stab = stability_limit(objective, rho_max)
    payloads = [float(np.asarray(a.payload)) for a in objective.plant_arms()]
    env = mg.envelope(objective.arm, objective.reference,
                      payloads=np.unique(list(mg.DEFAULT_PAYLOADS) + payloads), n_theta=n_theta)
    b = np.asarray(env.b, float).reshape(-1, 2)
    r = float(constraints.b_uncertainty)
    if r > 1.0:
        b = np.concatenate([b / r, b, b * r])
    # stability from the margins' closed loops (state-scaled matrices, accurate to round-off):
    # spectral radius < 1 (PID's integral pole sits within 2e-4 of 1 and is stable)
    return MarginLimit(arms=stab.arms, dt=stab.dt, eso=stab.eso, plant=stab.plant,
                       rho_max=1.0 if rho_max is None else float(rho_max),
                       active=constraints.active, levels=limit_levels(constraints),
                       b_uncertainty=r, barrier_weight=constraints.barrier_weight, b=b)


def limit_levels(constraints: Constraints) -> Argument:
    """The ``MarginLimit.levels`` of ``constraints``: the limits of its active constraints,
    in ``CONSTRAINTS`` order."""
    return Argument([float(getattr(constraints, n)) for n in constraints.active])


def describe_failure(limit: MarginLimit, gains) -> str:
    """'constraint NAME: best LIMIT-side value V on joint J (required ...)' for the worst."""
    rep = limit.report(gains)
    if not rep.stable.all():
        j = int(np.argmin(rep.stable)) + 1
        return f"closed loop unstable at an envelope point on joint {j}"
    if rep.feasible:
        return "the best design found meets every constraint"
    worst, where = None, None
    for name, s in rep.slack.items():
        j = int(np.argmin(s))
        if worst is None or s[j] < worst[1]:
            worst, where = (name, s[j]), j
    name = worst[0]
    v = float(rep.values[name][where])
    return (f"constraint {name}={getattr(limit.constraints, name)} is not met: best value"
            f" reached {v:.4g} on joint {where + 1}")


@dataclasses.dataclass(frozen=True)
class _Violation:
    """``limit.violation`` as an objective of ``tuning.fit`` (no rollouts): its value is
    read from the margins' program of ``limit`` (``constraint``), as the tuning
    objective's barrier is, so that the restoration compiles no margins of its own."""

    limit: MarginLimit
    weights: Any = None
    names: tuple = ("margins",)
    n_steps: int = 0
    n_scenarios: int = 0

    @property
    def constraint(self) -> MarginLimit:
        return self.limit

    def __call__(self, gains, weights=None, remat: bool = False, slack=None):
        return self.limit.violation(gains) if slack is None else violation_of(slack)


def _plateau(bests: list) -> bool:
    """The restoration's least violation after each chunk (``bests``, inf first) has stalled:
    the last two chunks lowered it by less than ``_RESTORE_PLATEAU`` of its value."""
    return len(bests) > 3 and bests[-1] >= (1 - _RESTORE_PLATEAU) * bests[-3]


def restore(param, limit: MarginLimit, gains, steps: int = 300, lr: float = 0.05):
    """Move ``gains`` into the feasible set of ``limit`` (margins only, no rollouts).

    Minimises ``limit.violation`` with ``tuning.fit`` (Adam at a constant step in the
    parameterisation's coordinates, box projection, steps that lose stability rejected) and
    returns the first iterate that ``limit`` accepts. Raises ``ConstraintError`` (naming
    the constraint and the best value reached) when none is found in ``steps`` steps, or
    sooner once the least violation has stalled (``_plateau``: under 1 % lower over the last
    50 steps; a constraint out of reach levels off within about 100 steps).
    """
    from tuning.fit import default_optimizer, fit

    if limit.report(gains).feasible:
        return gains
    stab = StabilityLimit(limit.arms, limit.dt, limit.eso, limit.plant)
    if param.kind != "ladrc":
        stab = None
    obj = _Violation(limit)
    g, best, bests = gains, gains, [np.inf]  # bests: the least violation after each chunk
    for _ in range(max(1, -(-int(steps) // _RESTORE_CHUNK))):  # stop at the first feasible
        hist = fit(obj, g, default_optimizer(lr, patience=None), _RESTORE_CHUNK, param=param,
                   mode="forward", limit=stab, rollouts_per_grad=0.0, on_unstable="refuse")
        for i in range(1, hist.iterations + 1):
            if hist.accepted[i] and limit.report(hist.at(i)).feasible:
                return hist.at(i)
        if hist.best_objective < bests[-1]:
            best = hist.best_gains
        bests.append(min(bests[-1], hist.best_objective))
        if _plateau(bests):
            break
        g = hist.final_gains
    raise ConstraintError("no design within the bounds was found that meets the loop"
                          f" constraints: {describe_failure(limit, best)}")
