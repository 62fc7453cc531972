"""The building blocks of every subcommand's parser: parser class, value types, shared options.

``Parser`` reports a bad argument in one line with exit status 2 and formats help with
``HelpFormatter`` (wrapped prose, tables kept, defaults appended). The value types
(``positive_float``, ``nonneg_float``, ``nonzero_float``, ``finite_float``, ``int_at_least``,
``scenario_source``) refuse out-of-range values with a message naming the allowed range;
``out_options`` / ``prepare_out`` give every command the same ``--out DIR`` / ``--force``
rules and ``sim_options`` the same ``--dt``, ``--integrator``, ``--eso``. ``UsageError`` is
a bad value found after parsing (exit status 2 too).
"""

from __future__ import annotations

import argparse
import math
import textwrap
from pathlib import Path
from typing import Callable

from ladrc_jax.errors import InputError

__all__ = [
    "QUICK_ENV",
    "UsageError",
    "HelpFormatter",
    "Parser",
    "choices_epilog",
    "scenario_epilog",
    "out_options",
    "prepare_out",
    "positive_float",
    "nonneg_float",
    "nonzero_float",
    "finite_float",
    "int_at_least",
    "ESO_HELP",
    "sim_options",
    "scenario_source",
]

# set to 1: every command runs with short settings (a smoke test of an installation);
# each parser's ``quick`` default shortens its own arguments
QUICK_ENV = "LADRC_JAX_QUICK"


class UsageError(InputError):
    """A bad command-line value; reported in one line with exit status 2."""


class HelpFormatter(argparse.HelpFormatter):
    """Descriptions and epilogs wrapped line by line, indented lines (tables of choices) kept
    as written; every option with a default whose help does not already name it gets
    "(default: ...)" appended."""

    def _fill_text(self, text, width, indent):
        return "\n".join(
            indent + line
            if line.startswith("  ") or not line.strip()
            else textwrap.fill(line, width, initial_indent=indent, subsequent_indent=indent)
            for line in text.splitlines()
        )

    def _get_help_string(self, action):
        text = action.help or ""
        if (
            action.default in (None, False, argparse.SUPPRESS)
            or not action.option_strings
            or "default" in text
        ):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message}\n")


def choices_epilog(title: str, rows: dict) -> str:
    """A help epilog listing ``{name: one-line description}`` under ``title``."""
    width = max(map(len, rows)) + 2
    return "\n".join([f"{title}:"] + [f"  {k:<{width}}{v}" for k, v in rows.items()])


def scenario_epilog() -> str:
    """The ``--scenario`` names with what each switches on (``scenarios.describe``)."""
    from ladrc_jax.scenarios import descriptions

    return choices_epilog("scenarios (--scenario NAME)", descriptions())


def out_options(p: argparse.ArgumentParser, default: str) -> None:
    """``--out DIR`` and ``--force`` (overwrite the files of an existing directory)."""
    p.add_argument(
        "--out",
        type=Path,
        default=Path(default),
        metavar="DIR",
        help="output directory; an existing non-empty one is refused without"
        f" --force (default: {default})",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing --out directory, replacing its files",
    )


def prepare_out(out: Path, force: bool, resume: bool = False) -> Path:
    """Create ``out`` and check that it can be written (``io.prepare_output_dir``); a
    UsageError if it is a file, or an existing non-empty directory without ``force``
    (``resume``: a run continued in its own directory)."""
    from ladrc_jax.io import prepare_output_dir

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(
            f"argument --out: {str(out)!r} is not a writable directory (it exists"
            " and is not a directory)"
        )
    if out.is_dir() and any(out.iterdir()) and not (force or resume):
        raise UsageError(
            f"argument --out: {out} exists and is not empty; choose another"
            " --out or pass --force to replace its files"
        )
    return prepare_output_dir(out)


def float_type(name: str, ok: Callable[[float], bool], allowed: str):
    """An argparse type: a finite float for which ``ok`` holds; out-of-range values are
    refused naming ``allowed`` (the range in words)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None
        if not (math.isfinite(v) and ok(v)):
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed {allowed}")
        return v

    parse.__name__ = name
    return parse


positive_float = float_type("positive_float", lambda v: v > 0, "(0, inf)")
nonneg_float = float_type("nonneg_float", lambda v: v >= 0, "[0, inf)")
nonzero_float = float_type("nonzero_float", lambda v: v != 0, "nonzero finite")
finite_float = float_type("finite_float", lambda v: True, "finite")


def int_at_least(lo: int):
    """An argparse type: an integer >= ``lo``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed integers >= {lo}")
        return v

    return parse


ESO_HELP = (
    "observer discretisation: zoh (exact zero-order-hold current observer), euler"
    " (forward Euler fed the current sample), euler_delayed (forward Euler that has"
    " seen y only up to the previous sample, the paper's ode1)"
)


def sim_options(p: argparse.ArgumentParser) -> None:
    """``--dt``, ``--integrator`` and ``--eso`` (demo, simulate)."""
    from ladrc_jax.loop import INTEGRATORS
    from ladrc_jax.observer import ESO_METHODS

    p.add_argument("--dt", type=positive_float, default=1e-3, help="control period (s)")
    p.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        default="rk4",
        help="plant integrator: rk4 (classical Runge-Kutta), euler (explicit),"
        " semi_implicit (symplectic Euler)",
    )
    p.add_argument("--eso", choices=ESO_METHODS, default="zoh", help=ESO_HELP)


def scenario_source(names):
    """``--scenario``: one of ``names`` or an existing scenario file (a Path)."""

    def parse(text: str):
        if text in names:
            return text
        if Path(text).is_file():
            return Path(text)
        raise argparse.ArgumentTypeError(
            f"invalid choice: {text!r} (choose from {', '.join(names)}, or give a scenario file)"
        )

    return parse
