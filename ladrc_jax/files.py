"""Arm, gains, scenario and plan files (TOML, ``schema = 1``); schemas in docs/files.md.

Every file holds ``schema = 1`` and a ``kind`` ("arm", "gains", "scenario", "plan") and one
table of that kind's keys, SI units throughout. Reading validates every key before anything
is built and raises ``FileFormatError`` (an ``InputError``) naming the file, the key, the
expected type and unit and the value found, e.g.
``arm.toml: [arm].m1 must be a positive number (kg), got 'abc'``. Writing is atomic
(temporary file + rename, ``ladrc_jax.io.atomic_write``) and puts the unit of each key in a
comment; a written file loads back to exactly the same floats.

This module reads and writes the arm, gains and scenario files; the TOML layer is
``ladrc_jax.toml_format`` and the plan files (``load_plan``, ``save_plan``, ``PLAN_KINDS``)
are ``ladrc_jax.plan_files``, both re-exported here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.params import (
    BASE_FIELDS,
    BASE_UNITS,
    ArmParams,
    LADRCGains,
    PIDGains,
    check_arm,
    check_gains,
)
from ladrc_jax.plan_files import PLAN_KINDS, clik_options, load_plan, save_plan
from ladrc_jax.toml_format import (
    KINDS,
    SCHEMA,
    FileFormatError,
    Table,
    allow_tables,
    as_floats,
    as_tuple,
    dumps,
    read_toml,
    top_table,
    validated,
    write_toml,
)

__all__ = [
    "SCHEMA",
    "KINDS",
    "FileFormatError",
    "Table",
    "dumps",
    "read_toml",
    "write_toml",
    "ARM_KEYS",
    "FRICTION_KEYS",
    "load_arm",
    "save_arm",
    "GAIN_KEYS",
    "load_gains",
    "save_gains",
    "SCENARIO_KEYS",
    "load_scenario",
    "save_scenario",
    "PLAN_KINDS",
    "clik_options",
    "load_plan",
    "save_plan",
]

# --------------------------------------------------------------------------- arm

ARM_KEYS = (
    ("m1", "kg"),
    ("m2", "kg"),
    ("l1", "m"),
    ("l2", "m"),
    ("g", "m/s^2"),
    ("payload", "kg"),
    ("armature", "kg m^2"),
)
FRICTION_KEYS = (("viscous", "N m s/rad"), ("coulomb", "N m"), ("tau_offset", "N m"))


def load_arm(path: str | os.PathLike) -> ArmParams:
    """``ArmParams`` from an arm file (docs/files.md, "Arm").

    ``[arm]``: l1, l2 (m) required; m1, m2 (kg) required unless ``[base]`` is given;
    g (m/s^2, default 9.81), payload (kg, default 0), armature (2 values, kg m^2,
    default [0, 0]: no reflected inertia). ``[base]`` (optional): m11, m11_c, m12, m22
    (kg m^2), a4, a5 (N m). ``[friction]`` (optional): viscous (N m s/rad), coulomb (N m),
    tau_offset (N m), 2 values each.
    """
    arm_t, data = top_table(path, "arm", "arm")
    allow_tables(path, data, ("arm", "base", "friction"))
    arm_t.allow([k for k, _ in ARM_KEYS])
    has_base = "base" in data
    pos = dict(lo=0.0, lo_open=True)
    fields = dict(
        l1=arm_t.number("l1", "m", **pos),
        l2=arm_t.number("l2", "m", **pos),
        m1=arm_t.number("m1", "kg", 1.0 if has_base else None, **pos),
        m2=arm_t.number("m2", "kg", 1.0 if has_base else None, **pos),
        g=arm_t.number("g", "m/s^2", 9.81, lo=0.0),
        payload=arm_t.number("payload", "kg", 0.0, lo=0.0),
        armature=as_tuple(arm_t.numbers("armature", "kg m^2", (2,), [0.0, 0.0], lo=0.0)),
    )
    if has_base:
        base_t = Table(arm_t.source, "base", data["base"])
        base_t.allow(BASE_FIELDS)
        fields["base"] = tuple(
            base_t.number(k, u) for k, u in zip(BASE_FIELDS, BASE_UNITS, strict=True)
        )
    if "friction" in data:
        fr = Table(arm_t.source, "friction", data["friction"])
        fr.allow([k for k, _ in FRICTION_KEYS])
        for key, unit in FRICTION_KEYS:
            if fr.has(key):
                lo = -np.inf if key == "tau_offset" else 0.0
                fields[key] = as_tuple(fr.numbers(key, unit, (2,), lo=lo))
    table = "base" if has_base else "arm"
    return validated(check_arm, ArmParams(**fields), arm_t.source, table)


def save_arm(path: str | os.PathLike, arm: ArmParams, header: str = "") -> Path:
    """Write ``arm`` as an arm file that ``load_arm`` reads back to the same floats."""
    check_arm(arm)
    units = dict(ARM_KEYS)
    tables = [("arm", [(k, as_floats(getattr(arm, k)), units[k]) for k, _ in ARM_KEYS])]
    if arm.base is not None:
        base = np.asarray(arm.base, float)
        tables.append(
            (
                "base",
                [(k, float(v), u) for k, v, u in zip(BASE_FIELDS, base, BASE_UNITS, strict=True)],
            )
        )
    fric = [
        (k, as_floats(getattr(arm, k)), u) for k, u in FRICTION_KEYS if getattr(arm, k) is not None
    ]
    if fric:
        tables.append(("friction", fric))
    return write_toml(path, "arm", tables, header)


# --------------------------------------------------------------------------- gains

GAIN_KEYS = {
    "ladrc": (
        LADRCGains,
        (
            ("wc", "rad/s", True),
            ("wo", "rad/s", True),
            ("b0", "rad/s^2 per N m", True),
            ("alpha", "1", False),
        ),
    ),
    "pid": (
        PIDGains,
        (
            ("kp", "N m/rad", True),
            ("ki", "N m/(rad s)", True),
            ("kd", "N m s/rad", True),
            ("tf", "s", False),
        ),
    ),
}


def load_gains(path: str | os.PathLike) -> LADRCGains | PIDGains:
    """``LADRCGains`` (table ``[ladrc]``: wc, wo, b0, optional alpha) or ``PIDGains``
    (``[pid]``: kp, ki, kd, optional tf) from a gains file; exactly one of the two tables."""
    data = read_toml(path, "gains")
    name = Path(path).name
    allow_tables(path, data, tuple(GAIN_KEYS))
    present = [k for k in GAIN_KEYS if k in data]
    if len(present) != 1:
        raise FileFormatError(
            f"{name}: exactly one of the tables [ladrc], [pid] is required, found {len(present)}"
        )
    kind = present[0]
    cls, keys = GAIN_KEYS[kind]
    t = Table(name, kind, data[kind])
    t.allow([k for k, _, _ in keys])
    fields = {}
    for key, unit, required in keys:
        n = 3 if key == "alpha" else 2
        if required or t.has(key):
            lo = dict(lo=0.0, lo_open=key in ("wc", "wo", "tf", "alpha"))
            if key == "b0":
                lo = {}
            fields[key] = as_tuple(t.numbers(key, unit, (n,), **lo))
    gains = cls(**fields)
    return validated(check_gains, gains, name, kind)


def save_gains(path: str | os.PathLike, gains: LADRCGains | PIDGains, header: str = "") -> Path:
    """Write ``gains`` as a gains file that ``load_gains`` reads back to the same floats.
    Batched gains are refused (one design per file)."""
    check_gains(gains)
    kind = "ladrc" if isinstance(gains, LADRCGains) else "pid"
    _, keys = GAIN_KEYS[kind]
    rows = []
    for key, unit, _ in keys:
        v = np.asarray(getattr(gains, key), float)
        if v.ndim != 1:
            raise InputError(
                f"save_gains: {type(gains).__name__}.{key} has shape {v.shape};"
                " allowed one design, shape (2,) ((3,) for alpha)"
            )
        rows.append((key, v.tolist(), unit))
    return write_toml(path, "gains", [(kind, rows)], header)


# --------------------------------------------------------------------------- scenario

SCENARIO_KEYS = (  # key, unit, shape (() scalar), lower bound, open
    ("payload", "kg", (), 0.0, False),
    ("dist_t", "s", (-1,), -np.inf, False),
    ("dist_len", "s", (-1,), 0.0, False),
    ("dist_amp", "N m", (-1, 2), -np.inf, False),
    ("noise_std", "rad", (2,), 0.0, False),
    ("quant", "rad per count", (2,), 0.0, False),
    ("u_max", "N m, inf = off", (2,), 0.0, True),
    ("smooth_sat", "0 or 1", (), 0.0, False),
    ("viscous", "N m s/rad", (2,), 0.0, False),
    ("coulomb", "N m", (2,), 0.0, False),
    ("friction_vel", "rad/s", (), 0.0, True),
    ("mass_scale", "1", (2,), 0.0, True),
    ("armature_scale", "1", (2,), 0.0, False),
)


def load_scenario(path: str | os.PathLike, *, plan=None):
    """A ``Scenario`` from a scenario file: ``[scenario]`` with optional ``name`` (a named
    scenario to start from, default "nominal"), ``seed`` (noise PRNG seed) and any
    ``Scenario`` field (units in ``SCENARIO_KEYS`` and docs/files.md). ``dist_t``,
    ``dist_len`` and ``dist_amp`` (K, K and K x 2 values) replace the named pulse table
    together. ``plan``: the octagon timing the named scenario's pulses refer to."""
    from ladrc_jax import scenarios as sc
    from ladrc_jax.planner import OctagonPlan

    t, data = top_table(path, "scenario", "scenario")
    allow_tables(path, data, ("scenario",))
    t.allow(["name", "seed", *(k for k, *_ in SCENARIO_KEYS)])
    name = t.string("name", sc.SCENARIOS, "nominal")
    seed = t.integer("seed", "PRNG seed") if t.has("seed") else None
    over = {}
    for key, unit, shape, lo, lo_open in SCENARIO_KEYS:
        if not t.has(key):
            continue
        finite = key != "u_max"
        if shape == ():
            over[key] = t.number(key, unit, lo=lo, lo_open=lo_open, finite=finite)
        else:
            over[key] = t.numbers(key, unit, shape, lo=lo, lo_open=lo_open, finite=finite)
    table = ("dist_t", "dist_len", "dist_amp")
    given = [k for k in table if k in over]
    if given and len(given) != 3:
        raise FileFormatError(
            f"{t.source}: [scenario] dist_t, dist_len and dist_amp go"
            f" together; only {', '.join(given)} given"
        )
    if given and not (len(over["dist_t"]) == len(over["dist_len"]) == len(over["dist_amp"])):
        raise FileFormatError(
            f"{t.where('dist_amp')}: dist_t, dist_len, dist_amp must have the same number of pulses"
        )
    plan = OctagonPlan() if plan is None else plan
    return validated(
        lambda o: sc.scenario(name, plan=plan, seed=seed, **o), over, t.source, "scenario"
    )


def save_scenario(
    path: str | os.PathLike, scenario, *, seed: int | None = None, header: str = ""
) -> Path:
    """Write every field of ``scenario`` (noise key excepted: give ``seed``)."""
    rows = [(key, as_floats(getattr(scenario, key)), unit) for key, unit, *_ in SCENARIO_KEYS]
    if seed is not None:
        rows.insert(0, ("seed", int(seed), "noise PRNG seed"))
    return write_toml(path, "scenario", [("scenario", rows)], header)
