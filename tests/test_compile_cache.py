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


def _file(path: Path, size: int, used: float) -> Path:
    """A file of ``size`` bytes last accessed and modified at ``used`` (s since the epoch)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x" * size)
    os.utime(path, (used, used))
    return path


NOW = 1.8e9  # a fixed clock for the pruning tests
HOUR = 3600.0


def test_prune_removes_the_least_recently_used_until_within_the_limit(tmp_path):
    a = _file(tmp_path / "a-cache", 1000, NOW - 4 * HOUR)
    b = _file(tmp_path / "values" / "b.npz", 1000, NOW - 3 * HOUR)
    c = _file(tmp_path / "c-cache", 1000, NOW - 2 * HOUR)
    d = _file(tmp_path / "values" / "d.jaxexport", 1000, NOW - 0.5 * HOUR)
    r = cc.prune_cache(tmp_path, 2500, now=NOW)
    assert r == {"files": 2, "bytes": 2000, "removed": 2, "freed": 2000}
    assert not a.exists() and not b.exists() and c.exists() and d.exists()
    # a file used within the last hour stays, even over the limit
    r = cc.prune_cache(tmp_path, 500, now=NOW)
    assert r["removed"] == 1 and r["bytes"] == 1000 and d.exists() and not c.exists()
    assert cc.prune_cache(tmp_path, 500, now=NOW + HOUR)["bytes"] == 0 and not d.exists()


def test_prune_takes_a_jax_entry_with_its_access_record_and_keeps_the_lock(tmp_path):
    """JAX's own size limit keeps an entry's last use in "<key>-atime" (rewritten on every
    read) and a ".lockfile": the entry counts as used then, and goes with its record."""
    old = _file(tmp_path / "k1-cache", 1000, NOW - 5 * HOUR)
    old_atime = _file(tmp_path / "k1-atime", 8, NOW - 5 * HOUR)
    read = _file(tmp_path / "k2-cache", 1000, NOW - 6 * HOUR)  # written earlier, read lately
    read_atime = _file(tmp_path / "k2-atime", 8, NOW - 2 * HOUR)
    lock = _file(tmp_path / ".lockfile", 0, NOW - 9 * HOUR)
    r = cc.prune_cache(tmp_path, 1500, now=NOW)
    assert r["removed"] == 1 and r["freed"] == 1008
    assert not old.exists() and not old_atime.exists()
    assert read.exists() and read_atime.exists() and lock.exists()


def test_prune_refuses_a_negative_limit(tmp_path):
    with pytest.raises(ValueError, match="max_bytes"):
        cc.prune_cache(tmp_path, -1.0)


def test_the_cli_limit_comes_from_the_variable_and_names_it_when_bad():
    from ladrc_jax.errors import InputError

    assert cc.cli_cache_limit({}) == cc.DEFAULT_MAX_MB * 1e6
    assert cc.cli_cache_limit({cc.MAX_SIZE_ENV: "100"}) == 1e8
    assert cc.cli_cache_limit({cc.MAX_SIZE_ENV: "inf"}) == float("inf")
    # a directory given to JAX alone is the user's: not pruned
    assert cc.cli_cache_limit({"JAX_COMPILATION_CACHE_DIR": "/x"}) == float("inf")
    assert cc.cli_cache_limit({"JAX_COMPILATION_CACHE_DIR": "/x", cc.CACHE_ENV: "/y"}) == 2.048e9
    for bad in ("0", "-5", "nan", "lots"):
        with pytest.raises(InputError, match=rf"{cc.MAX_SIZE_ENV}='{bad}'.*\(0, inf\]"):
            cc.cli_cache_limit({cc.MAX_SIZE_ENV: bad})


def test_cli_prune_scans_at_most_once_an_hour(tmp_path):
    old = _file(tmp_path / "old-cache", 1000, NOW - 5 * HOUR)
    assert cc.cli_prune(tmp_path, float("inf"), now=NOW) is None and old.exists()
    assert cc.cli_prune(tmp_path, 0, now=NOW)["removed"] == 1 and not old.exists()
    again = _file(tmp_path / "again-cache", 1000, NOW - 5 * HOUR)
    assert cc.cli_prune(tmp_path, 0, now=NOW + 0.5 * HOUR) is None and again.exists()
    assert cc.cli_prune(tmp_path, 0, now=NOW + 1.5 * HOUR)["removed"] == 1
    assert (tmp_path / ".last-prune").exists()


def test_a_command_prunes_its_cache_at_its_end_even_when_it_fails(tmp_path):
    """``ladrc-jax demo`` refused its output directory (exit 2) still keeps the cache within
    LADRC_JAX_CACHE_MAX_MB; a bad limit is refused before any work, naming the variable."""
    cache = tmp_path / "cache"
    stale = _file(cache / "values" / "stale.npz", 2_000_000, 1e9)  # used in 2001
    run = lambda **extra: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "ladrc_jax.cli", "demo", "--out", "/dev/null/x"],
        env={**os.environ, cc.CACHE_ENV: str(cache), "JAX_PLATFORMS": "cpu", **extra},
        capture_output=True, text=True, timeout=120)
    bad = run(**{cc.MAX_SIZE_ENV: "-1"})
    assert bad.returncode == 2 and f"{cc.MAX_SIZE_ENV}='-1'" in bad.stderr and stale.exists()
    r = run(**{cc.MAX_SIZE_ENV: "1"})
    assert r.returncode == 2 and "--out" in r.stderr
    assert not stale.exists() and (cache / ".last-prune").exists()
