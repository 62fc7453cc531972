"""The command line end to end, in a subprocess (default float32, as a user runs it)."""

import json
import os
import subprocess
import sys

import pytest


def run(*args, cwd=None):
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    return subprocess.run(
        [sys.executable, "-m", "ladrc_jax.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
    )


def test_simulate_json_has_metric_keys():
    import ladrc_jax as lj

    r = run(
        "simulate", "--controller", "ladrc", "--scenario", "payload", "--wc", "40", "30", "--json"
    )
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert set(lj.METRIC_KEYS) <= set(m)
    from outputs_doc import undocumented

    assert undocumented("simulate", stdout=r.stdout) == []
    assert m["diverged"] is False and 0 < m["rms_error_m"] < 1e-3


def test_simulate_reports_divergence_one_way_with_exit_3():
    from ladrc_jax.cli import EXIT_DIVERGED

    r = run("simulate", "--armature", "0", "0", "--json")
    assert r.returncode == EXIT_DIVERGED == 3
    m = json.loads(r.stdout)
    assert m["diverged"] is True and m["rms_error_m"] is None and m["diverged_time_s"] > 0
    assert "diverged" in r.stderr and "null" in r.stderr
    text = run("simulate", "--armature", "0", "0")
    assert text.returncode == 3
    rows = dict(line.split(": ") for line in text.stdout.strip().splitlines())
    assert {k.strip(): v for k, v in rows.items()}["rms_error_m"] == "—"
    assert "inf" not in text.stdout and "True" not in text.stdout and "None" not in text.stdout
    assert "true" in text.stdout


def test_a_bad_argument_exits_2_with_one_line_from_the_process():
    r = run("simulate", "--wc", "-1", "30")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--wc" in lines[0] and "Traceback" not in r.stderr
    r = run("--help")
    assert r.returncode == 0 and "demo" in r.stdout and "simulate" in r.stdout


@pytest.mark.parametrize(
    "args,name",
    [
        (("simulate", "--wc", "-1", "30"), "--wc"),
        (("simulate", "--scenario", "moon"), "--scenario"),
        (("simulate", "--dt", "0"), "--dt"),
        (("simulate", "--b0", "0", "55"), "--b0"),
        (("simulate", "--controller", "pid", "--wc", "3", "3"), "--wc"),
        (("simulate", "--payload", "-2"), "--payload"),
        (("demo", "--integrator", "ode45"), "--integrator"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args, name, capsys):
    # in this process (the process itself: the test above); argparse's refusals exit,
    # the others return the status
    from ladrc_jax.cli import main

    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(list(args)))
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "Traceback" not in lines[0]


def test_demo_writes_metrics_and_figures(tmp_path):
    from outputs_doc import undocumented

    out = tmp_path / "demo"
    r = run("demo", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert undocumented("demo", out) == []
    data = json.loads((out / "metrics.json").read_text())
    res = data["results"]
    assert set(res) == {"nominal", "payload", "corner_steps", "edge_steps"}
    for by in res.values():
        assert by["LADRC"]["rms_error_m"] < by["PID"]["rms_error_m"]
        for m in by.values():  # the start from rest no longer sets the maximum error
            assert m["max_error_after_start_m"] == pytest.approx(m["max_error_m"], rel=1e-5)
            assert m["max_error_after_start_m"] >= m["max_error_start_m"]
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 8 and all((out / p).stat().st_size > 10_000 for p in pngs)
    assert not list(out.glob(".*tmp"))  # nothing half-written left behind
    assert "LADRC" in r.stdout and "PID" in r.stdout


def test_existing_output_directory_is_not_replaced_without_force(tmp_path, capsys):
    from ladrc_jax.cli import main

    out = tmp_path / "taken"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    assert main(["demo", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "--force" in err[0]
    assert (out / "metrics.json").read_text() == "{}"  # untouched
    (tmp_path / "file").write_text("")
    assert main(["analyze", "--out", str(tmp_path / "file")]) == 2
    assert "not a directory" in capsys.readouterr().err
