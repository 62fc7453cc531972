"""The persistent compilation cache: on for the command line, off for a plain import."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ladrc_jax import compile_cache as cc

COMPILE = (
    "import jax, jax.numpy as jnp; "
    "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0.0); "
    "jax.jit(lambda x: jnp.sin(x) @ x + 1.0)(jnp.ones((8, 8))).block_until_ready()"
)


def test_default_dir_follows_xdg():
    assert cc.default_cache_dir({"XDG_CACHE_HOME": "/x/y"}) == Path("/x/y/ladrc_jax/jax")
    home = Path(os.path.expanduser("~"))
    assert cc.default_cache_dir({}) == home / ".cache" / "ladrc_jax" / "jax"


def test_variable_turns_the_cli_cache_off():
    assert cc.cli_compilation_cache({cc.CACHE_ENV: "0"}) is None


def test_negative_min_compile_time_is_refused():
    with pytest.raises(ValueError, match="min_compile_time_s"):
        cc.enable_compilation_cache("/nonexistent", min_compile_time_s=-1.0)


def _run(code, tmp_path, **extra):
    env = {
        k: v for k, v in os.environ.items() if k not in (cc.CACHE_ENV, "JAX_COMPILATION_CACHE_DIR")
    }
    env.update(XDG_CACHE_HOME=str(tmp_path), JAX_PLATFORMS="cpu", **extra)
    subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, timeout=120, capture_output=True
    )
    return sorted(p for p in tmp_path.rglob("*") if p.is_file())


def test_cli_choice_writes_to_the_user_cache_and_an_import_does_not(tmp_path):
    cli = (
        "from ladrc_jax.compile_cache import cli_compilation_cache; "
        "print(cli_compilation_cache()); " + COMPILE
    )
    written = _run(cli, tmp_path / "on")
    assert written and all((tmp_path / "on" / "ladrc_jax" / "jax") in p.parents for p in written)
    assert _run("import ladrc_jax; " + COMPILE, tmp_path / "import") == []
    assert _run(cli, tmp_path / "off", **{cc.CACHE_ENV: "0"}) == []
