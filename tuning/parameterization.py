"""Unconstrained coordinates <-> controller gains, box bounds, frozen entries, stability limit.

LADRC, per joint j (6 coordinates for two joints)::

    theta = (log wc_j,  softplus^-1(log(wo_j / wc_j)),  log b0_j)
    wc = exp(theta_wc),  wo = wc exp(softplus(theta_ratio)) >= wc,  b0 = exp(theta_b0)

so every theta gives admissible gains with wo >= wc (Gao's observer-faster-than-controller
rule) and positive bandwidths and b0. PID, per joint: theta = (log kp, log ki, log kd); the
derivative filter ``tf`` stays fixed.

The box is given in natural coordinates: (wc, wo/wc, b0) or (kp, ki, kd), each a (lo, hi)
range (rad/s, -, rad/s^2/(N m); N m/rad, N m/(rad s), N m s/rad). Because every map is
monotone per coordinate, the box is a box in theta too and clipping theta is the exact
projection. Random search samples log-uniformly in the same box.

The stability limit (``StabilityLimit``) is the worst-case spectral radius of each joint's
linearised discrete loop (``ladrc_jax.theory.stability_radius``) for the chosen ESO
discretisation and plant integrator, over the plant arms of the scenario set (payload etc.),
required to stay below ``rho_max``. A start outside is refused with a message giving the
radii, or projected back (``project_stable``) onto the segment towards a stable anchor.

One module past 400 lines: the coordinates, their box, the stability limit and the
projection into it are together the tuner's search space, and each is defined by the others.
"""

from __future__ import annotations

import dataclasses
from typing import Iterable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import ladrc_jax as lj
from ladrc_jax.errors import InputError, InputTypeError
from ladrc_jax.params import is_concrete
from ladrc_jax.program_args import arguments, values

CONTROLLERS = ("ladrc", "pid")
FIELDS = {"ladrc": ("wc", "ratio", "b0"), "pid": ("kp", "ki", "kd")}
# Default boxes in natural coordinates (lo, hi): two to three decades around Table 1; they
# contain the Table 1 and Table 3 gains.
DEFAULT_BOUNDS = {
    "ladrc": {"wc": (2.0, 500.0), "ratio": (1.0, 30.0), "b0": (2.0, 2000.0)},
    "pid": {"kp": (1.0, 1e4), "ki": (0.1, 1e4), "kd": (1e-3, 200.0)},
}
_RATIO_FLOOR = 1e-6  # smallest log(wo/wc) reached by sampling (softplus^-1(0) = -inf)


def _softplus_inv(y):
    y = np.asarray(y, dtype=float)
    return np.where(y > 30, y, np.log(np.expm1(np.maximum(y, 1e-300))))


def controller_kind(gains) -> str:
    if isinstance(gains, lj.LADRCGains):
        return "ladrc"
    if isinstance(gains, lj.PIDGains):
        return "pid"
    raise InputTypeError(f"gains must be LADRCGains or PIDGains, got {type(gains).__name__}")


def natural(gains) -> np.ndarray:
    """Natural coordinates (3, 2): (wc, wo/wc, b0) or (kp, ki, kd), rows by field."""
    if controller_kind(gains) == "ladrc":
        wc, wo, b0 = (np.broadcast_to(np.asarray(x, float), (2,)) for x in gains[:3])
        return np.stack([wc, wo / wc, b0])
    return np.stack([np.broadcast_to(np.asarray(x, float), (2,)) for x in gains[:3]])


def _parse_freeze(kind: str, freeze) -> np.ndarray:
    """Mask (3, 2), True where frozen, from names like "b0", "wo", "kd" or "wc[1]"."""
    mask = np.zeros((3, 2), bool)
    fields = FIELDS[kind]
    for item in freeze or ():
        name, _, rest = str(item).partition("[")
        name = "ratio" if name == "wo" else name
        if name not in fields:
            allowed = ["wc", "wo", "b0"] if kind == "ladrc" else list(fields)
            raise InputError(f"freeze={item!r} is not allowed; choose from {allowed},"
                             " optionally with [0] or [1]")
        row = fields.index(name)
        if rest:
            try:
                j = int(rest.rstrip("]"))
            except ValueError:
                raise InputError(f"freeze={item!r}: joint index is not an integer") from None
            if j not in (0, 1):
                raise InputError(f"freeze={item!r}: joint {j} is out of range; allowed 0 or 1")
            mask[row, j] = True
        else:
            mask[row, :] = True
    return mask


@dataclasses.dataclass(frozen=True, eq=False)
class Parameterization:
    """Map between free unconstrained coordinates theta (n,) and a gains NamedTuple.

    Build with ``parameterization(gains, freeze=..., bounds=...)``.

    Attributes
    ----------
    kind : "ladrc" or "pid".
    template : gains giving the frozen entries and the fixed fields (alpha / tf).
    free : (3, 2) bool mask of free entries (rows: fields, columns: joints).
    lower, upper : (3, 2) box in natural coordinates.
    """

    kind: str
    template: tuple
    free: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    # ---- coordinates
    @property
    def n(self) -> int:
        return int(self.free.sum())

    @property
    def names(self) -> tuple:
        """Names of the free coordinates, e.g. ("wc[0]", "wc[1]", "wo/wc[0]", ...)."""
        label = {"ratio": "wo/wc"}
        return tuple(f"{label.get(f, f)}[{j}]" for i, f in enumerate(FIELDS[self.kind])
                     for j in range(2) if self.free[i, j])

    def _theta_of_natural(self, nat: np.ndarray) -> np.ndarray:
        logs = np.log(nat)
        if self.kind == "ladrc":
            logs = logs.copy()
            logs[1] = _softplus_inv(logs[1])
        return logs

    def full_theta(self, gains) -> np.ndarray:
        """Unconstrained coordinates (3, 2) of all entries of ``gains``."""
        return self._theta_of_natural(natural(gains))

    @property
    def base(self) -> np.ndarray:
        return self.full_theta(self.template)

    @property
    def theta_lower(self) -> np.ndarray:
        lo = self.lower.copy()
        if self.kind == "ladrc":
            lo[1] = np.maximum(lo[1], 1.0)
        with np.errstate(divide="ignore"):
            t = np.log(lo)
            if self.kind == "ladrc":
                t[1] = np.where(t[1] > 0, _softplus_inv(t[1]), -np.inf)
        return t[self.free]

    @property
    def theta_upper(self) -> np.ndarray:
        return self._theta_of_natural(self.upper)[self.free]

    @property
    def mapping(self) -> "Parameterization":
        """This parameterisation without its box (``lower`` and ``upper`` None): what
        ``to_gains`` reads, so the key of a program that maps theta to gains and does not
        clip (``tuning.baselines``: the search box around each start shares one program)."""
        return dataclasses.replace(self, lower=None, upper=None)

    def clip(self, theta):
        """Project theta onto the box (works on jnp arrays with any leading axes)."""
        return jnp.clip(theta, jnp.asarray(self.theta_lower, theta.dtype),
                        jnp.asarray(self.theta_upper, theta.dtype))

    def to_gains(self, theta):
        """Gains from free coordinates theta (n,) (pure jnp: traceable, differentiable)."""
        theta = jnp.asarray(theta)
        full = jnp.asarray(self.base, theta.dtype)
        idx = np.nonzero(self.free)
        full = full.at[idx].set(theta)
        t = self.template
        if self.kind == "ladrc":
            wc = jnp.exp(full[0])
            wo = wc * jnp.exp(jax.nn.softplus(full[1]))
            return lj.LADRCGains(wc, wo, jnp.exp(full[2]), jnp.asarray(t.alpha, theta.dtype))
        return lj.PIDGains(jnp.exp(full[0]), jnp.exp(full[1]), jnp.exp(full[2]),
                           jnp.asarray(t.tf, theta.dtype))

    def from_gains(self, gains) -> np.ndarray:
        """Free coordinates (n,) of ``gains``; ValueError if outside the box or wo < wc."""
        if controller_kind(gains) != self.kind:
            raise InputError(f"gains are {type(gains).__name__}; this parameterisation is for"
                             f" {self.kind}")
        self.check_box(gains)
        return self.full_theta(gains)[self.free]

    def check_box(self, gains) -> None:
        """Raise ValueError naming the entry when ``gains`` lie outside the box."""
        nat = natural(gains)
        if not np.all(np.isfinite(nat)) or np.any(nat <= 0):
            raise InputError(f"gains {_fmt(gains)} are not allowed; every entry must be"
                             " positive and finite (tuning works in log coordinates)")
        label = {"ratio": "wo/wc"}
        for i, f in enumerate(FIELDS[self.kind]):
            for j in range(2):
                v, lo, hi = nat[i, j], self.lower[i, j], self.upper[i, j]
                if not (lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9)):
                    raise InputError(f"{label.get(f, f)}[{j}]={v:.6g} is out of range; allowed"
                                     f" [{lo:.6g}, {hi:.6g}]")

    # ---- log-uniform coordinates (for search baselines)
    def log_lower(self) -> np.ndarray:
        lo = np.log(self.lower)
        if self.kind == "ladrc":
            lo[1] = np.maximum(lo[1], _RATIO_FLOOR)
        return lo[self.free]

    def log_upper(self) -> np.ndarray:
        return np.log(self.upper)[self.free]

    def theta_from_log(self, logs) -> np.ndarray:
        """theta (..., n) from log natural coordinates (..., n) of the free entries."""
        logs = np.array(logs, dtype=float)
        if self.kind == "ladrc":
            rows = np.nonzero(self.free)[0]
            r = rows == 1
            logs[..., r] = _softplus_inv(np.maximum(logs[..., r], _RATIO_FLOOR))
        return logs

    def sample(self, key, n: int) -> np.ndarray:
        """n points log-uniform in the box, as theta (n, self.n)."""
        u = np.asarray(jax.random.uniform(key, (n, self.n), dtype=jnp.float64
                                          if jax.config.jax_enable_x64 else jnp.float32))
        lo, hi = self.log_lower(), self.log_upper()
        return self.theta_from_log(lo + u.astype(float) * (hi - lo))

    def grid(self, points: int) -> np.ndarray:
        """Full log-spaced grid with ``points`` values per free coordinate, (points**n, n)."""
        lo, hi = self.log_lower(), self.log_upper()
        axes = [np.linspace(a, b, points) for a, b in zip(lo, hi, strict=True)]
        mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.n)
        return self.theta_from_log(mesh)

    def around(self, gains, factor: float) -> "Parameterization":
        """The same map with the box narrowed to [g / factor, g * factor] around ``gains``
        (natural coordinates; wo/wc kept >= 1), intersected with this box. Used to give a
        random search a region where feasible designs are not vanishingly rare."""
        nat = natural(gains)
        lower = np.maximum(self.lower, nat / factor)
        upper = np.minimum(self.upper, nat * factor)
        if self.kind == "ladrc":
            lower[1] = np.maximum(lower[1], 1.0)
        return dataclasses.replace(self, lower=lower, upper=np.maximum(upper, lower))

    def gains_dict(self, gains) -> dict:
        """Plain dict of (2,) lists for reports (``alpha`` / ``tf`` included)."""
        return {k: np.asarray(v, float).tolist() for k, v in gains._asdict().items()}


def _fmt(gains) -> str:
    return ", ".join(f"{k}={np.round(np.asarray(v, float), 4).tolist()}"
                     for k, v in gains._asdict().items() if k not in ("alpha", "tf"))


def parameterization(gains, freeze: Iterable[str] = (), bounds: dict | None = None
                     ) -> Parameterization:
    """Parameterisation around ``gains`` (the template: frozen entries keep its values).

    Parameters
    ----------
    gains : LADRCGains or PIDGains, (2,) fields.
    freeze : entries held fixed: field names ("wc", "wo", "b0" / "kp", "ki", "kd"), for one
        joint "b0[1]". ("wo" freezes the ratio wo/wc.)
    bounds : {field: (lo, hi)} overriding ``DEFAULT_BOUNDS`` (natural coordinates; LADRC
        fields "wc", "ratio" (wo/wc, lo >= 1), "b0"); lo, hi scalars or (2,) per joint.
    """
    kind = controller_kind(gains)
    box = dict(DEFAULT_BOUNDS[kind])
    for k, v in (bounds or {}).items():
        if k not in box:
            raise InputError(f"bounds: field {k!r} is not allowed; choose from {list(box)}")
        box[k] = v
    lower = np.stack([np.broadcast_to(np.asarray(box[f][0], float), (2,))
                      for f in FIELDS[kind]]).copy()
    upper = np.stack([np.broadcast_to(np.asarray(box[f][1], float), (2,))
                      for f in FIELDS[kind]]).copy()
    if np.any(~(lower > 0)) or np.any(~(upper >= lower)) or np.any(~np.isfinite(upper)):
        raise InputError(f"bounds: {box} is not allowed; need 0 < lo <= hi < inf per field")
    if kind == "ladrc" and np.any(lower[1] < 1.0):
        raise InputError(f"bounds: ratio lo={lower[1].tolist()} is out of range; allowed"
                         " wo/wc >= 1")
    free = ~_parse_freeze(kind, freeze)
    if not free.any():
        raise InputError("freeze: every entry is frozen; nothing left to tune")
    p = Parameterization(kind, lj.as_arrays(gains), free, lower, upper)
    p.check_box(gains)
    return p


# ------------------------------------------------------------------------------------------
# Discrete stability limit

class StabilityReport(NamedTuple):
    radius: np.ndarray  # (2,) worst-case spectral radius per joint
    stable: bool


DEFAULT_RHO_MAX = 0.9995


@dataclasses.dataclass(frozen=True, eq=False)
class StabilityLimit:
    """Worst-case spectral radius of the linearised discrete loop over a set of plant arms.

    ``radius(gains)`` is pure jnp (vmappable); the limit holds when it is < ``rho_max`` for
    both joints. Only LADRC has this analysis (``ladrc_jax.theory``).

    Attributes
    ----------
    arms : tuple of plant ``ArmParams`` (one per distinct operating condition).
    dt : control period (s).  eso : observer discretisation.  plant : theory plant model.
    rho_max : admissible spectral radius. The default 0.9995 keeps a margin over the
        accuracy of the eigenvalues: the observer's triple pole is a defective eigenvalue, which
        ``eigvals`` resolves only to about 1e-5..1e-4, so radii within that of 1 are not
        trusted. (It still admits wc down to about 0.5 rad/s, whose pole is exp(-wc dt).)
    """

    arms: tuple = dataclasses.field(metadata={"digest": False})
    dt: float
    eso: str = "zoh"
    plant: str = "exact"
    rho_max: float = DEFAULT_RHO_MAX
    kinds: tuple = ("ladrc",)  # controllers the limit applies to
    # ``arms`` as program arguments (``ladrc_jax.program_args``): the programs that check
    # the limit serve every arm of the same shapes; digests count this field for ``arms``
    arm_args: tuple = dataclasses.field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "arm_args", arguments(tuple(self.arms)))

    def radius(self, gains):
        """(2,) worst-case spectral radius per joint over ``arms``."""
        from ladrc_jax import theory

        rs = [theory.stability_radius(gains, a, self.dt, self.eso, plant=self.plant)
              for a in values(self.arm_args)]
        if is_concrete(rs):  # on the host: two operations would be two programs
            return jax.device_put(np.max(np.stack([np.asarray(r) for r in rs]), axis=0))
        return jnp.max(jnp.stack(rs), axis=0)

    def report(self, gains) -> StabilityReport:
        r = np.asarray(self.radius(lj.as_arrays(gains)), float)
        return StabilityReport(r, bool(np.all(r < self.rho_max)))


def stability_limit(objective, rho_max: float | None = None) -> StabilityLimit:
    """The stability limit of an objective: its plant arms, dt, ESO and integrator."""
    arms, seen = [], set()
    for a in objective.plant_arms():
        key = tuple(np.round(np.concatenate([np.ravel(np.asarray(x, float)) for x in a]), 12))
        if key not in seen:
            seen.add(key)
            arms.append(a)
    opts = objective.options
    rho_max = DEFAULT_RHO_MAX if rho_max is None else float(rho_max)
    return StabilityLimit(tuple(arms), objective.dt, opts.eso, opts.plant, rho_max)


def default_limit(objective, kind: str):
    """The limit ``fit`` uses with ``limit="auto"``: the objective's loop constraints
    (``tuning.constraints.MarginLimit``) when it has them, else the stability limit for LADRC
    on an ``Objective``, else None."""
    constraint = getattr(objective, "constraint", None)
    if constraint is not None:
        return constraint
    if kind == "ladrc" and hasattr(objective, "plant_arms"):
        return stability_limit(objective)
    return None


def _anchor(param: Parameterization, limit: StabilityLimit, gains) -> np.ndarray:
    """A stable reference point in theta: b0 raised to the largest true input gain (an
    over-estimated b0 is the robust side), wo lowered so that wo dt <= 0.5, wc kept."""
    from ladrc_jax import theory

    b = np.max(np.concatenate([np.asarray(theory.true_input_gains(a)) for a in limit.arms]),
               axis=0)
    nat = natural(gains).copy()
    nat[2] = np.maximum(nat[2], b)
    wo = np.minimum(nat[0] * nat[1], 0.5 / limit.dt)
    nat[1] = np.maximum(wo / nat[0], 1.0)
    nat = np.clip(nat, param.lower, param.upper)
    return param._theta_of_natural(nat)[param.free]


def project_stable(param: Parameterization, limit: StabilityLimit, gains, *,
                   margin: float = 1e-3, iters: int = 40):
    """Move ``gains`` back inside the stability region, as little as possible along the
    segment (in theta) towards a stable anchor (``_anchor``), by bisection.

    Returns
    -------
    gains with worst-case radius <= rho_max - margin. ValueError if the anchor itself is
    not stable (then no point of the segment is known to be).
    """
    theta0 = param.from_gains(gains)
    anchor = _anchor(param, limit, param.to_gains(jnp.asarray(theta0)))
    target = limit.rho_max - margin
    rad = jax.jit(lambda th: jnp.max(limit.radius(param.to_gains(th))))

    def r(t):
        return float(rad(jnp.asarray((1 - t) * theta0 + t * anchor)))

    if r(0.0) <= target:
        return param.to_gains(jnp.asarray(theta0))
    if not r(1.0) <= target:
        raise InputError(
            f"start gains {_fmt(gains)} are outside the discrete stability region"
            f" (eso={limit.eso!r}, dt={limit.dt}) and no stable point was found towards"
            f" b0 = true input gain, wo dt <= 0.5; choose other start gains")
    lo, hi = 0.0, 1.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if r(mid) <= target:
            hi = mid
        else:
            lo = mid
    return param.to_gains(jnp.asarray((1 - hi) * theta0 + hi * anchor))


def limit_applies(param: Parameterization, limit) -> bool:
    """``limit`` (None, a ``StabilityLimit`` or a ``MarginLimit``) constrains ``param``'s
    controller: limits carry the controller kinds they hold for (``kinds``, LADRC by
    default)."""
    return limit is not None and param.kind in getattr(limit, "kinds", ("ladrc",))


def check_start(param: Parameterization, limit: StabilityLimit | None, gains,
                on_unstable: str = "refuse"):
    """Validate a start: inside the box, and inside the stability region.

    Parameters
    ----------
    on_unstable : "refuse" (ValueError with the radii), "project" (``project_stable``) or
        "checked": the gains are a result of this function for the same ``param`` and
        ``limit`` (``tuning.tune.feasible_start``'s), so only the box is checked.

    With loop constraints (a ``tuning.constraints.MarginLimit``) an infeasible start is moved
    into the feasible set by ``tuning.constraints.restore`` (``ConstraintError`` if no
    feasible design is found).

    Returns
    -------
    The (possibly projected) gains.
    """
    if on_unstable not in ("refuse", "project", "checked"):
        raise InputError(f"on_unstable={on_unstable!r} is not allowed; choose 'refuse',"
                         " 'project' or 'checked'")
    param.check_box(gains)
    if on_unstable == "checked" or not limit_applies(param, limit):
        return gains
    if hasattr(limit, "constraints"):  # loop constraints: restore feasibility (no rollouts)
        from tuning.constraints import restore

        return restore(param, limit, gains)
    rep = limit.report(gains)
    if rep.stable:
        return gains
    if on_unstable == "project":
        return project_stable(param, limit, gains)
    raise InputError(
        f"start gains {_fmt(gains)} are outside the discrete stability region: worst-case"
        f" spectral radius {np.round(rep.radius, 4).tolist()} >= {limit.rho_max} (eso="
        f"{limit.eso!r}, dt={limit.dt} s, linearised loop with the true input gains of the"
        " scenario arms); lower wo / wc, raise b0, or project the start back")
