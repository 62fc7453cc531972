"""The file options every subcommand shares: ``--arm FILE``, ``--plan FILE``, ``--gains``.

``add_file_options`` adds them to a parser; ``arm_from_args``, ``reference_from_args`` and
``start_gains`` turn the parsed values into an ``ArmParams``, a ``Reference`` and the
(LADRC, PID) starting gains. ``gain_options`` adds ``--controller``, ``--gains`` and the
per-gain overrides (``--wc`` ... ``--kd``, ``--armature``) and ``gains_from_args`` applies
them; ``load_gains_file`` reads a gains TOML, a gains JSON or a tuning report. A file that
cannot be read raises ``UsageError`` naming the option, the file and the key, so the command
exits with status 2 (docs/files.md).
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Callable

import numpy as np

from ladrc_jax.cli_args import UsageError, nonneg_float, nonzero_float, positive_float
from ladrc_jax.errors import InputError


def existing_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not an existing file")
    return path


def add_file_options(p: argparse.ArgumentParser, *, gains: bool = False, plan: bool = True) -> None:
    """Add ``--arm FILE``, ``--plan FILE`` (unless ``plan`` is False) and, with ``gains``,
    ``--gains SOURCE`` (Table 1 / Table 3 / a gains file)."""
    p.add_argument(
        "--arm",
        type=existing_file,
        metavar="FILE",
        default=None,
        help="arm file (TOML, docs/files.md); default the built-in arm (Table 2 + armature)",
    )
    if plan:
        p.add_argument(
            "--plan",
            type=existing_file,
            metavar="FILE",
            default=None,
            help="plan file (TOML: octagon, waypoints, circle or csv;"
            " docs/files.md); default the octagon",
        )
    if gains:
        p.add_argument(
            "--gains",
            type=gains_source,
            default="simulation",
            metavar="SOURCE",
            help="start from Table 1 (simulation), Table 3 (experiment) or a gains"
            " file (TOML, or JSON / a tune report.json); a file replaces the gains"
            " of its controller",
        )


def _usage(option: str, exc: Exception):
    return UsageError(f"argument {option}: {exc}")


def arm_from_args(args):
    """``ArmParams`` of ``--arm`` (default ``ArmParams()``), ``--armature`` applied on top."""
    import ladrc_jax as lj

    arm = lj.ArmParams()
    if getattr(args, "arm", None) is not None:
        try:
            arm = lj.load_arm(args.arm)
        except lj.InputError as exc:
            raise _usage("--arm", exc) from None
    if getattr(args, "armature", None) is not None:
        arm = arm._replace(armature=tuple(args.armature))
    return arm


def reference_from_args(args, arm, dt: float, default: Callable | None = None):
    """The ``Reference`` of ``--plan`` for ``arm`` at ``dt``, else ``default()`` (else the
    default octagon)."""
    import ladrc_jax as lj

    if getattr(args, "plan", None) is None:
        return default() if default is not None else lj.octagon_reference(arm, dt=dt)
    try:
        return lj.load_plan(args.plan, arm, dt)
    except lj.InputError as exc:
        raise _usage("--plan", exc) from None


def start_gains(source):
    """(LADRCGains, PIDGains): a paper table by name, or Table 1 with the gains file's
    controller replaced by the file's gains."""
    import ladrc_jax as lj

    if not isinstance(source, Path):
        return lj.paper_gains(source)
    lad, pid = lj.paper_gains("simulation")
    g = lj.as_arrays(load_gains_file(source))
    return (g, pid) if isinstance(g, lj.LADRCGains) else (lad, g)


PAPER_TABLES = ("simulation", "experiment")


LADRC_KEYS, PID_KEYS = ("wc", "wo", "b0"), ("kp", "ki", "kd")


def gains_source(text: str):
    """``--gains``: a table name (``simulation``, ``experiment``) or a gains file (a Path):
    TOML (``ladrc_jax.files``) or JSON."""
    if text in PAPER_TABLES:
        return text
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither {' nor '.join(PAPER_TABLES)} nor an existing gains file"
        )
    return path


def gain_options(p: argparse.ArgumentParser) -> None:
    """--controller --gains --wc --wo --b0 --kp --ki --kd --armature (simulate, analyze)."""
    p.add_argument(
        "--controller",
        choices=("ladrc", "pid"),
        default=None,
        help="ladrc (LESO + state-error feedback, eq. 22-23) or pid (default: the"
        " gains file's kind, else ladrc)",
    )
    p.add_argument(
        "--gains",
        type=gains_source,
        default="simulation",
        metavar="SOURCE",
        help="start from Table 1 (simulation), Table 3 (experiment), a gains TOML"
        " file (docs/files.md; tune writes one) or a JSON file:"
        ' {"wc": [..], "wo": [..], "b0": [..]} (or kp, ki, kd, tf for PID) or a'
        " tuning report.json (its final gains) (default: simulation)",
    )
    two = dict(nargs=2, metavar=("J1", "J2"))
    for name, kind, what in (
        ("wc", positive_float, "controller bandwidths (rad/s)"),
        ("wo", positive_float, "observer bandwidths (rad/s)"),
        ("b0", nonzero_float, "input gains (rad/s^2/(N m))"),
        ("kp", nonneg_float, "PID proportional gains (N m/rad)"),
        ("ki", nonneg_float, "PID integral gains (N m/(rad s))"),
        ("kd", nonneg_float, "PID derivative gains (N m s/rad)"),
    ):
        p.add_argument(f"--{name}", type=kind, help=f"{what} (default: from --gains)", **two)
    p.add_argument(
        "--armature",
        type=nonneg_float,
        **two,
        help="reflected actuator inertia (kg m^2); 0 0 is the bare Table 2 arm"
        " (default: the armature that makes b = Table 1's b0 at theta2 = 90 deg)",
    )


def _numbers(path, key, value, n):
    """``value`` as n finite floats (a number is repeated), else a UsageError naming
    ``path`` and ``key``."""
    arr = np.atleast_1d(np.asarray(value, dtype=object))
    if arr.ndim == 1 and arr.size == 1 and n > 1:
        arr = np.repeat(arr, n)
    ok = (
        arr.ndim == 1
        and arr.size == n
        and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in arr
        )
    )
    if not ok:
        raise UsageError(
            f"argument --gains: {path}: key {key!r} must be a list of {n} finite"
            f" numbers, got {json.dumps(value)[:60]}"
        )
    return arr.astype(float)


def load_gains_file(path: Path):
    """LADRCGains or PIDGains from a JSON file: the gains object itself, or a tuning report
    whose gains are at ``report["final"]["gains"]``. Errors name the file and the key."""
    from ladrc_jax.params import LADRCGains, PIDGains, check_gains

    if Path(path).suffix.lower() == ".toml":
        from ladrc_jax.files import load_gains

        try:
            return load_gains(path)
        except InputError as exc:
            raise UsageError(f"argument --gains: {exc}") from None
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UsageError(f"argument --gains: {path}: cannot be read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"argument --gains: {path}: not valid JSON ({exc})") from None
    prefix = ""
    if isinstance(data, dict) and "final" in data:  # a tuning report
        final = data["final"]
        if not isinstance(final, dict) or not isinstance(final.get("gains"), dict):
            raise UsageError(
                f"argument --gains: {path}: key 'final.gains' is missing or not"
                " an object (a tuning report holds its gains there)"
            )
        data, prefix = final["gains"], "final.gains."
    if not isinstance(data, dict):
        raise UsageError(
            f"argument --gains: {path}: expected a JSON object with keys wc, wo,"
            " b0 (LADRC) or kp, ki, kd (PID)"
        )
    is_lad, is_pid = bool(set(LADRC_KEYS) & set(data)), bool(set(PID_KEYS) & set(data))
    if is_lad == is_pid:
        what = "both LADRC and PID keys" if is_lad else "no gains"
        raise UsageError(
            f"argument --gains: {path}: {what}; expected keys wc, wo, b0 (LADRC)"
            f" or kp, ki, kd (PID){' under final.gains' if prefix else ''}"
        )
    cls, required, optional = (
        (LADRCGains, LADRC_KEYS, {"alpha": 3}) if is_lad else (PIDGains, PID_KEYS, {"tf": 2})
    )
    for key in data:
        if key not in required and key not in optional:
            raise UsageError(
                f"argument --gains: {path}: key {prefix + key!r} is not allowed;"
                f" allowed {', '.join((*required, *optional))}"
            )
    fields = {}
    for key in required:
        if key not in data:
            raise UsageError(f"argument --gains: {path}: key {prefix + key!r} is missing")
        fields[key] = _numbers(path, prefix + key, data[key], 2)
    for key, n in optional.items():
        if key in data:
            fields[key] = _numbers(path, prefix + key, data[key], n)
    gains = cls(**fields)
    try:
        check_gains(gains)
    except InputError as exc:
        field = re.search(r"Gains\.(\w+)", str(exc))
        key = prefix + (field.group(1) if field else "")
        raise UsageError(f"argument --gains: {path}: key {key!r}: {exc}") from None
    return gains


def gains_from_args(args):
    """The gains of --gains with --wc ... --kd applied; sets ``args.controller`` when it was
    not given (the kind of the gains file, else ladrc)."""
    import jax.numpy as jnp

    from ladrc_jax.params import LADRCGains, as_arrays, check_gains, paper_gains

    if isinstance(args.gains, Path):
        base = as_arrays(load_gains_file(args.gains))
        kind = "ladrc" if isinstance(base, LADRCGains) else "pid"
        if args.controller not in (None, kind):
            raise UsageError(
                f"argument --gains: {args.gains} holds {kind.upper()} gains; not"
                f" allowed with --controller {args.controller}"
            )
        args.controller = kind
        g = base
    else:
        args.controller = args.controller or "ladrc"
        lad, pid = paper_gains(args.gains)
        g = lad if args.controller == "ladrc" else pid
    names = LADRC_KEYS if args.controller == "ladrc" else PID_KEYS
    other = {"ladrc": PID_KEYS, "pid": LADRC_KEYS}[args.controller]
    for name in other:
        if getattr(args, name) is not None:
            raise UsageError(f"argument --{name}: not allowed with --controller {args.controller}")
    dtype = g[0].dtype
    upd = {n: jnp.asarray(getattr(args, n), dtype) for n in names if getattr(args, n) is not None}
    g = g._replace(**upd)
    try:
        check_gains(g)
    except InputError as exc:
        raise UsageError(f"argument --gains: {exc}") from None
    return g
