"""The README's shell examples: each parses, each writes to its own directory, and (slow)
each block runs as written, with the short settings the README names (LADRC_JAX_QUICK=1),
writing only documented files and keys."""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from ladrc_jax.cli import QUICK_ENV, build_parser

README = Path(__file__).resolve().parent.parent / "README.md"


def command_blocks(text: str | None = None) -> list:
    """[[argv, ...] per ```bash block]: the ``ladrc-jax`` commands of each block in order
    (from lines and from ``&&`` chains such as the install line), comments dropped."""
    text = README.read_text() if text is None else text
    blocks = []
    for body in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        cmds = []
        for line in body.splitlines():
            for part in line.split("&&"):
                argv = shlex.split(part, comments=True)
                if argv and argv[0] == "ladrc-jax":
                    cmds.append(argv)
        if cmds:
            blocks.append(cmds)
    return blocks


COMMANDS = [argv for block in command_blocks() for argv in block]


def _log(path):
    """A simulated experiment on the plan an earlier example wrote (``excite.toml``): the
    default arm with friction, Table 1 PID, sensor noise."""
    import ladrc_jax as lj
    from ladrc_jax.logs import TrueArm, simulated_log, write_log
    from ladrc_jax.regressor import true_parameters

    arm = lj.ArmParams()
    plant = TrueArm(true_parameters(arm, (0.03, 0.01), (0.05, 0.02), (0.02, 0.01)), 0.01)
    ref = lj.load_plan(path.parent / "excite.toml", arm, 1e-3)
    write_log(path, simulated_log(plant, lj.paper_gains()[1], ref))


# files the README's examples read that the user brings (no example writes them), made
# just before the first command that names them
USER_FILES = {"log.csv": _log}
PARSER = build_parser()


def _parse(argv, cwd: Path):
    """Parse a README command in ``cwd``, with a placeholder for each file it reads (a file
    an earlier example writes, or the user's log)."""
    for i, a in enumerate(argv[1:], 1):
        if (argv[i - 1] in ("--gains", "--arm", "--plan") and "/" in a) or a.endswith(".csv"):
            path = cwd / a
            path.parent.mkdir(parents=True, exist_ok=True)
            if not path.exists():
                path.write_text("")
    old = Path.cwd()
    os.chdir(cwd)
    try:
        return PARSER.parse_args(argv[1:])
    finally:
        os.chdir(old)


def test_readme_has_the_examples():
    names = {argv[1] for argv in COMMANDS}
    assert {"demo", "simulate", "tune", "sweep", "analyze"} <= names
    assert f"{QUICK_ENV}=1" in README.read_text()


@pytest.mark.parametrize("argv", COMMANDS, ids=" ".join)
def test_readme_command_parses(argv, tmp_path):
    _parse(argv, tmp_path)  # a renamed or removed option exits 2 here


def test_each_example_writes_to_its_own_directory(tmp_path):
    seen = {}
    for argv in COMMANDS:
        args = _parse(argv, tmp_path)
        if getattr(args, "out", None) is None or getattr(args, "resume", False):
            continue
        out = str(args.out)
        assert out not in seen, f"{' '.join(argv)} writes to {out}, as {seen.get(out)} does"
        seen[out] = " ".join(argv)


@pytest.mark.slow
def test_readme_blocks_run_as_written(tmp_path):
    from outputs_doc import undocumented

    env = {**os.environ, QUICK_ENV: "1"}
    env.pop("JAX_ENABLE_X64", None)
    for block in command_blocks():
        for argv in block:
            for name in set(argv) & set(USER_FILES) - {p.name for p in tmp_path.iterdir()}:
                USER_FILES[name](tmp_path / name)
            r = subprocess.run(
                [sys.executable, "-m", "ladrc_jax.cli", *argv[1:]],
                cwd=tmp_path,
                env=env,
                capture_output=True,
                text=True,
                timeout=900,
            )
            assert r.returncode == 0, f"{' '.join(argv)}: {r.stderr[-2000:]}"
            args = _parse(argv, tmp_path)
            out = None if getattr(args, "out", None) is None else tmp_path / args.out
            if out is not None and out.is_dir():
                assert undocumented(argv[1], out) == [], " ".join(argv)
            elif out is not None:  # excite's --out is the one file it writes
                assert out.is_file() and argv[1] == "excite", " ".join(argv)
