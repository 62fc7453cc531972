"""The file options every subcommand shares: ``--arm FILE``, ``--plan FILE``, ``--gains``.

``add_file_options`` adds them to a parser; ``arm_from_args``, ``reference_from_args`` and
``start_gains`` turn the parsed values into an ``ArmParams``, a ``Reference`` and the
(LADRC, PID) starting gains. A file that cannot be read raises ``UsageError`` naming the
option, the file and the key, so the command exits with status 2 (docs/files.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable


def existing_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text!r} is not an existing file")
    return path


def add_file_options(p: argparse.ArgumentParser, *, gains: bool = False, plan: bool = True) -> None:
    """Add ``--arm FILE``, ``--plan FILE`` (unless ``plan`` is False) and, with ``gains``,
    ``--gains SOURCE`` (Table 1 / Table 3 / a gains file)."""
    from ladrc_jax.cli import gains_source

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
    from ladrc_jax.cli import UsageError

    return UsageError(f"argument {option}: {exc}")


def arm_from_args(args):
    """``ArmParams`` of ``--arm`` (default ``ArmParams()``), ``--armature`` applied on top."""
    import ladrc_jax as lj

    arm = lj.ArmParams()
    if getattr(args, "arm", None) is not None:
        try:
            arm = lj.load_arm(args.arm)
        except ValueError as exc:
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
    except ValueError as exc:
        raise _usage("--plan", exc) from None


def start_gains(source):
    """(LADRCGains, PIDGains): a paper table by name, or Table 1 with the gains file's
    controller replaced by the file's gains."""
    import ladrc_jax as lj
    from ladrc_jax.cli import load_gains_file

    if not isinstance(source, Path):
        return lj.paper_gains(source)
    lad, pid = lj.paper_gains("simulation")
    g = lj.as_arrays(load_gains_file(source))
    return (g, pid) if isinstance(g, lj.LADRCGains) else (lad, g)
