"""The TOML layer of the arm, gains, scenario and plan files (``schema = 1``).

Every file holds ``schema = 1`` and a ``kind`` ("arm", "gains", "scenario", "plan") and its
tables. ``write_toml`` writes one atomically (temporary file + rename,
``ladrc_jax.io.atomic_write``) with the unit of each key in a comment, floats as ``repr`` so
that they load back exactly; ``read_toml`` parses one and checks schema and kind; ``Table``
gives typed access to one table, every getter validating type, shape and range and raising
``FileFormatError`` (an ``InputError``) that names the file, the key, the expected type and
unit and the value found, e.g. ``arm.toml: [arm].m1 must be a positive number (kg), got
'abc'``. The kinds themselves are read in ``ladrc_jax.files`` and ``ladrc_jax.plan_files``.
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

__all__ = [
    "SCHEMA",
    "KINDS",
    "FileFormatError",
    "dumps",
    "write_toml",
    "read_toml",
    "Table",
    "top_table",
    "allow_tables",
    "validated",
    "as_tuple",
    "as_floats",
    "POS",
    "read_keys",
]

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


def top_table(path, kind: str, table: str, required: bool = True) -> tuple[Table | None, dict]:
    data = read_toml(path, kind)
    name = Path(path).name
    if table not in data:
        if required:
            raise FileFormatError(f"{name}: table [{table}] is missing")
        return None, data
    return Table(name, table, data[table]), data


def allow_tables(path, data: dict, tables) -> None:
    for key in data:
        if key not in ("schema", "kind", *tables):
            raise FileFormatError(
                f"{Path(path).name}: key or table {key!r} is not allowed;"
                f" allowed: schema, kind, {', '.join(f'[{t}]' for t in tables)}"
            )


def validated(check: Callable, obj, source: str, table: str):
    """Run ``check(obj)`` and re-raise its ValueError naming the file (cross-field rules)."""
    try:
        return check(obj)
    except ValueError as exc:
        raise FileFormatError(f"{source}: [{table}]: {exc}") from None


def as_tuple(arr) -> tuple:
    """A tuple of Python floats (NamedTuple fields read from a file)."""
    return tuple(float(x) for x in arr)


def as_floats(v) -> Any:
    """A float or a nested list of floats, as a file stores an array field."""
    arr = np.asarray(v, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()


POS = dict(lo=0.0, lo_open=True)  # bounds of a positive number


def read_keys(t: Table, keys) -> dict:
    """The keys of ``keys`` (key, unit, shape, bounds) present in ``t``, typed."""
    out = {}
    for key, unit, shape, bounds in keys:
        if t.has(key):
            out[key] = (
                t.numbers(key, unit, shape, **bounds) if shape else t.number(key, unit, **bounds)
            )
    return out
