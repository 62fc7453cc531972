"""Plan files: a ``[plan]`` table of ``kind`` = octagon, waypoints, circle, csv or fourier.

``load_plan`` reads one and builds the ``Reference`` it describes (docs/files.md, "Plan");
``save_plan`` writes one. Plans are dispatched on ``[plan] kind`` through ``PLAN_KINDS``
(name -> builder), so another kind of reference is one entry there. Every kind takes the
optional CLIK keys of ``clik_options``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ladrc_jax.params import ArmParams
from ladrc_jax.toml_format import (
    POS,
    FileFormatError,
    Table,
    allow_tables,
    read_keys,
    top_table,
    write_toml,
)

__all__ = ["PlanBuilder", "PLAN_KINDS", "CLIK_KEYS", "clik_options", "load_plan", "save_plan"]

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
    """The optional CLIK keys of a plan table (``clik.clik_reference``'s defaults)."""
    from ladrc_jax.clik import ESCAPES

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
    geo = read_keys(t, OCTAGON_KEYS)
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


WAYPOINT_KEYS = (
    ("points", "m", (-1, 2), {}),
    ("durations", "s", (-1,), POS),
    ("holds", "s", (-1,), dict(lo=0.0)),
    ("start", "m", (2,), {}),
)


def _waypoints(t: Table, arm: ArmParams, dt: float, path: Path):
    from ladrc_jax.trajectories import WaypointPlan, waypoint_reference

    t.allow(_plan_keys(WAYPOINT_KEYS))
    f = read_keys(t, WAYPOINT_KEYS)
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
    f = read_keys(t, CIRCLE_KEYS)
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
    t, data = top_table(path, "plan", "plan")
    allow_tables(path, data, ("plan",))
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
