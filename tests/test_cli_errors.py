"""Exit statuses of the command line: 2 for bad input (one line), 1 for bugs (traceback)."""

import json

import pytest

import ladrc_jax as lj
from ladrc_jax import cli


def _unwritable(tmp_path, kind):
    if kind == "file":
        p = tmp_path / "taken"
        p.write_text("a file where the directory should go")
        return p
    return "/proc/ladrc-jax-out"  # a virtual file system: no directory can be made there


@pytest.mark.parametrize("command", ["demo", "analyze"])
@pytest.mark.parametrize("kind", ["file", "proc"])
def test_an_unusable_out_dir_exits_2_before_any_work(tmp_path, capsys, monkeypatch, command, kind):
    def no_work(*a, **k):
        raise AssertionError("computed before checking --out")

    monkeypatch.setattr(lj, "simulate", no_work)
    monkeypatch.setattr("ladrc_jax.analysis.analyze_with_figures", no_work)
    out = _unwritable(tmp_path, kind)
    assert cli.main([command, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "not a writable directory" in err[0]


def test_a_bug_keeps_its_traceback(monkeypatch):
    def broken(*a, **k):
        raise ValueError("an internal inconsistency")

    monkeypatch.setattr(lj, "tracking_metrics", broken)
    with pytest.raises(ValueError, match="internal inconsistency"):  # not "exit 2"
        cli.main(["simulate", "--dt", "0.05"])


def test_every_documented_dt_runs_and_too_many_steps_exit_2(capsys):
    # the CLIK gain adapts, so the reference is planned; Table 1's wo = 500 rad/s cannot run
    # at 50 ms (wo T = 25), and a diverged run exits 3 with null metrics
    rc = cli.main(["simulate", "--dt", "0.05", "--json"])
    m = json.loads(capsys.readouterr().out)
    assert rc == (3 if m["diverged"] else 0)
    assert m["diverged"] is True and m["rms_error_m"] is None
    assert cli.main(["simulate", "--dt", "1e-9"]) == 2
    err = capsys.readouterr().err
    assert "steps; allowed at most" in err and len(err.strip().splitlines()) == 1
