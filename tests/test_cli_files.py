"""The --arm, --plan and --gains file options of simulate, demo, analyze and sweep,
in-process: results equal the Python API on the same objects, bad files exit 2."""

import contextlib
import io
import json

import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax.cli import main

ARM = lj.ArmParams(m1=1.0, m2=0.2, l1=0.32, l2=0.21, armature=(0.011, 0.017), viscous=(0.02, 0.01))
PLAN = (
    'schema = 1\nkind = "plan"\n[plan]\nkind = "octagon"\napproach_time = 0.3\n'
    "segment_time = 0.2\nhold_time = 0.0\nradius = 0.08\n"
)


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _file_args(d):
    return [
        "--arm",
        str(d / "arm.toml"),
        "--plan",
        str(d / "plan.toml"),
        "--gains",
        str(d / "g.toml"),
    ]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("files")
    lj.save_arm(d / "arm.toml", ARM)
    (d / "plan.toml").write_text(PLAN)
    gains = lj.LADRCGains(wc=(30.0, 25.0), wo=(400.0, 450.0), b0=(18.0, 50.0))
    lj.save_gains(d / "g.toml", gains)
    return d, gains


def test_simulate_with_arm_plan_and_gains_files(files):
    d, gains = files
    rc, out, err = _run(
        [
            "simulate",
            *_file_args(d),
            "--scenario",
            "payload",
            "--json",
        ]
    )
    assert rc == 0, err
    m = json.loads(out)
    ref = lj.load_plan(d / "plan.toml", ARM, 1e-3)
    lag = lj.OctagonPlan().lag()  # a plan file's octagon starts from rest (default ramp)
    assert ref.t.shape[0] == round((0.3 + 8 * 0.2 + lag) / 1e-3) + 1
    want = lj.tracking_metrics(lj.simulate(ARM, gains, ref, lj.scenario("payload")))
    assert m["controller"] == "ladrc"
    np.testing.assert_allclose(m["rms_error_m"], want["rms_error_m"], rtol=1e-9)


def test_simulate_with_a_scenario_file(files, tmp_path):
    d, gains = files
    s = lj.scenario("corner_steps", payload=0.4, noise_std=(1e-4, 1e-4), seed=5)
    lj.save_scenario(tmp_path / "s.toml", s, seed=5)
    rc, out, err = _run(
        [
            "simulate",
            "--plan",
            str(d / "plan.toml"),
            "--scenario",
            str(tmp_path / "s.toml"),
            "--json",
        ]
    )
    assert rc == 0, err
    ref = lj.load_plan(d / "plan.toml", lj.ArmParams(), 1e-3)
    want = lj.tracking_metrics(lj.simulate(lj.ArmParams(), lj.paper_gains()[0], ref, s))
    np.testing.assert_allclose(json.loads(out)["rms_error_m"], want["rms_error_m"], rtol=1e-9)


def test_demo_takes_the_files(files, tmp_path):
    d, gains = files
    rc, out, err = _run(
        [
            "demo",
            *_file_args(d),
            "--out",
            str(tmp_path),
            "--json",
        ]
    )
    assert rc == 0, err
    res = json.loads(out)
    ref = lj.load_plan(d / "plan.toml", ARM, 1e-3)
    pid = lj.paper_gains()[1]
    for name in ("nominal", "edge_steps"):
        for label, g in (("LADRC", gains), ("PID", pid)):
            want = lj.tracking_metrics(lj.simulate(ARM, g, ref, lj.scenario(name)))
            np.testing.assert_allclose(
                res[name][label]["max_error_m"], want["max_error_m"], rtol=1e-9
            )


def test_analyze_uses_the_arm_file(files, tmp_path):
    d, _ = files
    rc, _, err = _run(
        [
            "analyze",
            "--arm",
            str(d / "arm.toml"),
            "--payload",
            "0",
            "--theta2",
            "0.6",
            "1.6",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0, err
    r = json.loads((tmp_path / "margins.json").read_text())
    b = np.asarray(lj.input_gains(ARM, np.array([[0.0, 0.6], [0.0, 1.6]])))
    for j in (1, 2):
        assert r["worst"][str(j)]["b_min"] == pytest.approx(b[:, j - 1].min(), rel=1e-9)
        assert r["worst"][str(j)]["b_max"] == pytest.approx(b[:, j - 1].max(), rel=1e-9)


def test_sweep_runs_on_the_plan_file(files, tmp_path):
    d, _ = files
    rc, out, err = _run(
        [
            "sweep",
            "--plan",
            str(d / "plan.toml"),
            "--arm",
            str(d / "arm.toml"),
            "--grid",
            "wc=20:40:2",
            "--jacobian-samples",
            "0",
            "--no-figures",
            "--out",
            str(tmp_path),
            "--json",
        ]
    )
    assert rc == 0, err
    from tuning import sweep as sw

    res = sw.load_npz(tmp_path / "sweep.npz")
    ref = lj.load_plan(d / "plan.toml", ARM, 1e-3)
    g = lj.paper_gains()[0]._replace(wc=np.array([40.0, 40.0]))
    want = lj.tracking_metrics(lj.simulate(ARM, g, ref))["rms_error_m"]
    np.testing.assert_allclose(np.asarray(res.data["rms_error_m"]).ravel()[-1], want, rtol=1e-4)


@pytest.mark.parametrize("cmd", ["simulate", "demo", "analyze", "sweep", "tune"])
def test_bad_arm_file_exits_2_naming_key_type_and_unit(tmp_path, cmd):
    p = tmp_path / "arm.toml"
    p.write_text('schema = 1\nkind = "arm"\n[arm]\nm1 = -1\nm2 = 0.1\nl1 = 0.3\nl2 = 0.2\n')
    rc, _, err = _run(
        [cmd, "--arm", str(p), "--out", str(tmp_path / "o")]
        if cmd != "simulate"
        else [cmd, "--arm", str(p)]
    )
    assert rc == 2
    assert "argument --arm: arm.toml: [arm].m1 must be a positive number (kg), got -1" in err
    assert len(err.strip().splitlines()) == 1


def test_bad_gains_and_plan_files_exit_2(tmp_path):
    g = tmp_path / "g.toml"
    g.write_text('schema = 1\nkind = "gains"\n[ladrc]\nwc = [1, 1]\nwo = [1, 1]\nb0 = "x"\n')
    rc, _, err = _run(["simulate", "--gains", str(g)])
    assert rc == 2 and "[ladrc].b0 must be a list of 2 finite numbers (rad/s^2 per N m)" in err
    p = tmp_path / "p.toml"
    p.write_text('schema = 1\nkind = "plan"\n[plan]\nkind = "octagon"\nradius = -0.1\n')
    rc, _, err = _run(["simulate", "--plan", str(p)])
    assert rc == 2 and "argument --plan: p.toml: [plan].radius must be" in err
