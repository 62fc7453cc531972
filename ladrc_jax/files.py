"""Arm, gains, scenario and plan files (TOML, ``schema = 1``); schemas in docs/files.md.

Every file holds ``schema = 1`` and a ``kind`` ("arm", "gains", "scenario", "plan") and one
table of that kind's keys, SI units throughout. Reading validates every key before anything
is built and raises ``FileFormatError`` (an ``InputError``) naming the file, the key, the
expected type and unit and the value found, e.g.
``arm.toml: [arm].m1 must be a positive number (kg), got 'abc'``. Writing is atomic
(temporary file + rename, ``ladrc_jax.io.atomic_write``) and puts the unit of each key in a
comment; a written file loads back to exactly the same floats.

Plans are dispatched on ``[plan] kind`` through ``PLAN_KINDS`` (name -> builder), so another
kind of reference is one entry there.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ladrc_jax.errors import InputError
from ladrc_jax.io import atomic_write
from ladrc_jax.params import (
    BASE_FIELDS,
    BASE_UNITS,
    ArmParams,
    LADRCGains,
    PIDGains,
    check_arm,
    check_gains,
)

SCHEMA = 1
KINDS = ("arm", "gains", "scenario", "plan")


class FileFormatError(InputError):
    """A file that cannot be read as its kind; the message names the file and the key."""


# --------------------------------------------------------------------------- writing


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    x = float(v)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def dumps(tables: list[tuple[str | None, list[tuple[str, Any, str]]]], header: str = "") -> str:
    """TOML text of ``tables``: a list of (table name or None for the top level, rows), each
    row (key, value, comment). Values: bool, int, float (inf and nan allowed), str, and
    nested lists of those. Empty comments are left out."""
    lines = [f"# {h}" for h in header.splitlines()] if header else []
    for name, rows in tables:
        if name is not None:
            lines += ["", f"[{name}]"]
        for key, value, comment in rows:
            line = f"{key} = {_toml_value(value)}"
            lines.append(f"{line:<40} # {comment}" if comment else line)
    return "\n".join(lines) + "\n"


def write_toml(path: str | os.PathLike, kind: str, tables, header: str = "") -> Path:
    """Write a ``schema = 1`` file of ``kind`` with ``tables`` (see ``dumps``), atomically."""
    top = (None, [("schema", SCHEMA, "file format version"), ("kind", kind, "")])
    text = dumps([top, *tables], header)
    return atomic_write(path, lambda f: f.write(text))


# --------------------------------------------------------------------------- reading


def read_toml(path: str | os.PathLike, kind: str) -> dict:
    """The parsed document of a ``schema = 1`` file of ``kind``; FileFormatError otherwise."""
    path = Path(path)
    name = path.name
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{name}: not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(f"{name}: not valid TOML ({exc})") from None
    if data.get("schema") != SCHEMA:
        raise FileFormatError(
            f"{name}: schema must be the integer {SCHEMA}, got {_shown(data.get('schema'))}"
        )
    if data.get("kind") != kind:
        raise FileFormatError(
            f"{name}: kind must be {kind!r} for this file, got"
            f" {_shown(data.get('kind'))} (kinds: {', '.join(KINDS)})"
        )
    return data


def _shown(v: Any) -> str:
    return "nothing (key missing)" if v is None else repr(v)[:60]


class Table:
    """Typed access to one TOML table; every error names the file, table and key."""

    def __init__(self, source: str, name: str, data: Any):
        if not isinstance(data, dict):
            raise FileFormatError(f"{source}: [{name}] must be a table, got {_shown(data)}")
        self.source, self.name, self.data = source, name, data

    def where(self, key: str) -> str:
        return f"{self.source}: [{self.name}].{key}"

    def fail(self, key: str, what: str, value: Any) -> FileFormatError:
        return FileFormatError(f"{self.where(key)} must be {what}, got {_shown(value)}")

    def allow(self, keys) -> None:
        """Refuse keys outside ``keys``."""
        for key in self.data:
            if key not in keys:
                raise FileFormatError(
                    f"{self.where(key)} is not allowed; allowed keys: {', '.join(keys)}"
                )

    def has(self, key: str) -> bool:
        return key in self.data

    def number(
        self,
        key: str,
        unit: str,
        default: Any = None,
        *,
        lo: float = -np.inf,
        lo_open: bool = False,
        hi: float = np.inf,
        finite: bool = True,
    ) -> float:
        """A scalar float in the range; ``default`` when absent (None: required)."""
        what = _article(_range_words(lo, lo_open, hi, "number")) + f" ({unit})"
        v = self._get(key, default, what)
        if not _is_number(v) or not _in_range(float(v), lo, lo_open, hi, finite):
            raise self.fail(key, what, v)
        return float(v)

    def numbers(
        self,
        key: str,
        unit: str,
        shape: tuple[int, ...],
        default: Any = None,
        *,
        lo: float = -np.inf,
        lo_open: bool = False,
        hi: float = np.inf,
        finite: bool = True,
    ) -> np.ndarray:
        """A float array of ``shape`` (-1: any length >= 1) in the range."""
        what = (
            f"a list of {_shape_words(shape)} {_range_words(lo, lo_open, hi, 'numbers')} ({unit})"
        )
        v = self._get(key, default, what)
        try:
            arr = np.asarray(v, dtype=object)
        except ValueError:
            raise self.fail(key, what, v) from None
        ok = arr.ndim == len(shape) and all(
            s in (-1, n) for s, n in zip(shape, arr.shape, strict=True)
        )
        ok = ok and arr.size > 0 and all(_is_number(x) for x in arr.ravel())
        if not ok or not all(_in_range(float(x), lo, lo_open, hi, finite) for x in arr.ravel()):
            raise self.fail(key, what, v)
        return arr.astype(float)

    def string(self, key: str, choices=None, default: Any = None) -> str:
        what = f"one of {', '.join(map(repr, choices))}" if choices else "a string"
        v = self._get(key, default, what)
        if not isinstance(v, str) or (choices and v not in choices):
            raise self.fail(key, what, v)
        return v

    def integer(self, key: str, unit: str, default: Any = None, *, lo: int = 0) -> int:
        what = f"an integer >= {lo} ({unit})"
        v = self._get(key, default, what)
        if not isinstance(v, int) or isinstance(v, bool) or v < lo:
            raise self.fail(key, what, v)
        return int(v)

    def _get(self, key, default, what):
        if key in self.data:
            return self.data[key]
        if default is None:
            raise FileFormatError(f"{self.where(key)} is missing; it must be {what}")
        return default


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _in_range(x: float, lo: float, lo_open: bool, hi: float, finite: bool) -> bool:
    if math.isnan(x) or (finite and math.isinf(x)):
        return False
    return (x > lo if lo_open else x >= lo) and x <= hi


def _range_words(lo: float, lo_open: bool, hi: float, noun: str) -> str:
    if lo == 0 and lo_open and hi == np.inf:
        return f"positive {noun}"
    if lo == 0 and hi == np.inf:
        return f"non-negative {noun}"
    if lo == -np.inf and hi == np.inf:
        return f"finite {noun}"
    return f"{noun} in {'(' if lo_open else '['}{lo:g}, {hi:g}]"


def _shape_words(shape) -> str:
    if len(shape) == 1:
        return "one or more" if shape[0] == -1 else str(shape[0])
    rows = "N" if shape[0] == -1 else str(shape[0])
    return f"{rows} rows of {shape[1]}"


def _article(what: str) -> str:
    return ("an " if what[:1] in "aeiou" else "a ") + what  # "a positive", "an integer"


def _top(path, kind: str, table: str, required: bool = True) -> tuple[Table | None, dict]:
    data = read_toml(path, kind)
    name = Path(path).name
    if table not in data:
        if required:
            raise FileFormatError(f"{name}: table [{table}] is missing")
        return None, data
    return Table(name, table, data[table]), data


def _allow_tables(path, data: dict, tables) -> None:
    for key in data:
        if key not in ("schema", "kind", *tables):
            raise FileFormatError(
                f"{Path(path).name}: key or table {key!r} is not allowed;"
                f" allowed: schema, kind, {', '.join(f'[{t}]' for t in tables)}"
            )


def _validated(check: Callable, obj, source: str, table: str):
    """Run ``check(obj)`` and re-raise its ValueError naming the file (cross-field rules)."""
    try:
        return check(obj)
    except ValueError as exc:
        raise FileFormatError(f"{source}: [{table}]: {exc}") from None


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
    arm_t, data = _top(path, "arm", "arm")
    _allow_tables(path, data, ("arm", "base", "friction"))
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
        armature=_tuple(arm_t.numbers("armature", "kg m^2", (2,), [0.0, 0.0], lo=0.0)),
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
                fields[key] = _tuple(fr.numbers(key, unit, (2,), lo=lo))
    table = "base" if has_base else "arm"
    return _validated(check_arm, ArmParams(**fields), arm_t.source, table)


def _tuple(arr) -> tuple:
    return tuple(float(x) for x in arr)


def _floats(v) -> Any:
    arr = np.asarray(v, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()


def save_arm(path: str | os.PathLike, arm: ArmParams, header: str = "") -> Path:
    """Write ``arm`` as an arm file that ``load_arm`` reads back to the same floats."""
    check_arm(arm)
    units = dict(ARM_KEYS)
    tables = [("arm", [(k, _floats(getattr(arm, k)), units[k]) for k, _ in ARM_KEYS])]
    if arm.base is not None:
        base = np.asarray(arm.base, float)
        tables.append(
            (
                "base",
                [(k, float(v), u) for k, v, u in zip(BASE_FIELDS, base, BASE_UNITS, strict=True)],
            )
        )
    fric = [
        (k, _floats(getattr(arm, k)), u) for k, u in FRICTION_KEYS if getattr(arm, k) is not None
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
    _allow_tables(path, data, tuple(GAIN_KEYS))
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
            fields[key] = _tuple(t.numbers(key, unit, (n,), **lo))
    gains = cls(**fields)
    return _validated(check_gains, gains, name, kind)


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

    t, data = _top(path, "scenario", "scenario")
    _allow_tables(path, data, ("scenario",))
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
    return _validated(
        lambda o: sc.scenario(name, plan=plan, seed=seed, **o), over, t.source, "scenario"
    )


def save_scenario(
    path: str | os.PathLike, scenario, *, seed: int | None = None, header: str = ""
) -> Path:
    """Write every field of ``scenario`` (noise key excepted: give ``seed``)."""
    rows = [(key, _floats(getattr(scenario, key)), unit) for key, unit, *_ in SCENARIO_KEYS]
    if seed is not None:
        rows.insert(0, ("seed", int(seed), "noise PRNG seed"))
    return write_toml(path, "scenario", [("scenario", rows)], header)


# --------------------------------------------------------------------------- plan

PlanBuilder = Callable[[Table, ArmParams, float, Path], Any]

CLIK_KEYS = (
    ("alpha", "1/s"),
    ("delta", "rad"),
    ("c2", "rad/s"),
    ("margin", "m"),
    ("blend_time", "s"),
    ("escape", ""),
)


def clik_options(t: Table) -> dict:
    """The optional CLIK keys of a plan table (``planner.clik_reference``'s defaults)."""
    from ladrc_jax.planner import ESCAPES

    opts = {}
    for key, unit in CLIK_KEYS:
        if not t.has(key):
            continue
        if key == "escape":
            opts[key] = t.string(key, ESCAPES)
        elif key == "c2":
            opts[key] = t.number(key, unit)
        else:
            opts[key] = t.number(key, unit, lo=0.0, lo_open=key in ("alpha", "delta"))
    return opts


def _plan_keys(keys) -> list:
    return ["kind", *(k[0] for k in keys), *(k for k, _ in CLIK_KEYS)]


OCTAGON_KEYS = (  # key, unit, shape, bounds
    ("center", "m", (2,), {}),
    ("radius", "m", (), dict(lo=0.0, lo_open=True)),
    ("approach_time", "s", (), dict(lo=0.0, lo_open=True)),
    ("segment_time", "s", (), dict(lo=0.0, lo_open=True)),
    ("hold_time", "s", (), dict(lo=0.0)),
    ("start_angle", "rad", (), {}),
    ("start_ramp", "s", (), dict(lo=0.0)),
)


def _octagon(t: Table, arm: ArmParams, dt: float, path: Path):
    from ladrc_jax.planner import OctagonPlan, octagon_reference

    t.allow(_plan_keys(OCTAGON_KEYS))
    geo = _read(t, OCTAGON_KEYS)
    if "center" in geo:
        geo["center"] = tuple(geo["center"])
    return octagon_reference(arm, dt, plan=OctagonPlan(**geo), **clik_options(t))


def _fourier(t: Table, arm: ArmParams, dt: float, path: Path):
    from ladrc_jax.excitation import build_fourier

    return build_fourier(t, arm, dt, path)


# [plan] kind -> builder(table, arm, dt, path) -> Reference. A builder calls ``table.allow``
# with its keys (``kind`` included) and reads them with the typed getters, so every error
# names its key; ``path`` is the plan file (data files named in it resolve from its folder).
PLAN_KINDS: dict[str, PlanBuilder] = {}  # filled below


POS = dict(lo=0.0, lo_open=True)
WAYPOINT_KEYS = (
    ("points", "m", (-1, 2), {}),
    ("durations", "s", (-1,), POS),
    ("holds", "s", (-1,), dict(lo=0.0)),
    ("start", "m", (2,), {}),
)


def _read(t: Table, keys) -> dict:
    """The keys of ``keys`` (key, unit, shape, bounds) present in ``t``, typed."""
    out = {}
    for key, unit, shape, bounds in keys:
        if t.has(key):
            out[key] = (
                t.numbers(key, unit, shape, **bounds) if shape else t.number(key, unit, **bounds)
            )
    return out


def _waypoints(t: Table, arm: ArmParams, dt: float, path: Path):
    from ladrc_jax.trajectories import WaypointPlan, waypoint_reference

    t.allow(_plan_keys(WAYPOINT_KEYS))
    f = _read(t, WAYPOINT_KEYS)
    for key in ("points", "durations"):
        if key not in f:
            raise FileFormatError(
                f"{t.where(key)} is missing; it must be a list (see docs/files.md, waypoints)"
            )
    n = len(f["points"])
    for key in ("durations", "holds"):
        if key in f and len(f[key]) == 1 and n > 1:
            f[key] = np.repeat(f[key], n)  # one value for every leg
        if key in f and len(f[key]) != n:
            raise t.fail(key, f"a list of one or {n} numbers (s), one per waypoint", t.data[key])
    plan = WaypointPlan(
        points=f["points"],
        durations=f["durations"],
        holds=f.get("holds"),
        start=None if "start" not in f else tuple(f["start"]),
    )
    return waypoint_reference(arm, dt, plan, **clik_options(t))


CIRCLE_KEYS = (
    ("center", "m", (2,), {}),
    ("radius", "m", (), POS),
    ("period", "s", (), POS),
    ("turns", "1", (), POS),
    ("start_angle", "rad", (), {}),
    ("approach_time", "s", (), POS),
    ("hold_time", "s", (), dict(lo=0.0)),
    ("start", "m", (2,), {}),
)


def _circle(t: Table, arm: ArmParams, dt: float, path: Path):
    from ladrc_jax.trajectories import CirclePlan, circle_reference

    t.allow([*_plan_keys(CIRCLE_KEYS), "direction"])
    f = _read(t, CIRCLE_KEYS)
    for key in ("center", "start"):
        if key in f:
            f[key] = tuple(f[key])
    if t.has("direction"):
        d = t.data["direction"]
        if d not in (1, -1) or isinstance(d, bool):
            raise t.fail("direction", "1 (counter-clockwise) or -1 (clockwise)", d)
        f["direction"] = int(d)
    return circle_reference(arm, dt, CirclePlan(**f), **clik_options(t))


def _csv(t: Table, arm: ArmParams, dt: float, path: Path):
    from ladrc_jax.trajectories import CSV_BOUNDARY, csv_reference

    t.allow(["kind", "file", "boundary", *(k for k, _ in CLIK_KEYS)])
    name = t.string("file")
    data = Path(name) if Path(name).is_absolute() else Path(path).parent / name
    if not data.is_file():
        raise t.fail("file", "an existing CSV file (relative to the plan file)", name)
    boundary = t.string("boundary", CSV_BOUNDARY, "clamped")
    return csv_reference(arm, dt, data, boundary=boundary, **clik_options(t))


PLAN_KINDS.update(
    octagon=_octagon, waypoints=_waypoints, circle=_circle, csv=_csv, fourier=_fourier
)


def load_plan(path: str | os.PathLike, arm: ArmParams = ArmParams(), dt: float = 1e-3):
    """The ``Reference`` that a plan file describes, sampled every ``dt`` (s) for ``arm``.

    ``[plan] kind`` picks the builder in ``PLAN_KINDS``; the other keys are that kind's
    (docs/files.md, "Plan"). Builder errors (workspace, singularity, timing) name the file.
    """
    t, data = _top(path, "plan", "plan")
    _allow_tables(path, data, ("plan",))
    kind = t.string("kind", sorted(PLAN_KINDS))
    try:
        return PLAN_KINDS[kind](t, arm, dt, Path(path))
    except FileFormatError:
        raise
    except ValueError as exc:
        raise FileFormatError(f"{t.source}: [plan] kind {kind!r}: {exc}") from None


def save_plan(
    path: str | os.PathLike, kind: str, rows: list[tuple[str, Any, str]], header: str = ""
) -> Path:
    """Write a plan file of ``kind`` whose ``[plan]`` table holds ``rows`` (key, value,
    unit comment); ``load_plan`` dispatches it to ``PLAN_KINDS[kind]``."""
    return write_toml(path, "plan", [("plan", [("kind", kind, ""), *rows])], header)
