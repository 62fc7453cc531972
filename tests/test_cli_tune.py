"""`ladrc-jax tune` end to end on a tiny path: report, figures, resume, bad arguments."""

import contextlib
import io
import json
import re

import numpy as np
import pytest

from ladrc_jax.cli import main

TINY = ["--approach-time", "0.3", "--segment-time", "0.1", "--scenarios", "nominal@0.5",
        "--integrator", "euler", "--mode", "forward"]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "full"
    rc = main(["tune", *TINY, "--iterations", "4", "--baseline", "random", "--pareto", "2",
               "--pareto-iterations", "2", "--front-designs", "4", "--out", str(out)])
    assert rc == 0
    return out, json.loads((out / "report.json").read_text())


def test_report_has_the_required_fields(full_run):
    out, r = full_run
    for key in ("initial", "final", "heldout", "baseline", "rollouts", "iterations",
                "wall_time_s", "rollouts_to_match_baseline", "pareto"):
        assert key in r
    assert r["iterations"] == 4 and r["controller"] == "ladrc"
    assert len(r["history"]["objective"]) == 5
    # the history holds what is minimised: the objective times (1 + the constraints' barrier)
    assert np.isclose(r["history"]["objective"][0], r["initial"]["objective"]
                      * (1 + r["constraints"]["initial"]["barrier"]), rtol=1e-9)
    assert r["accepted_steps"] >= 1
    for side in ("initial", "final"):
        s = r[side]
        assert set(s["gains"]) >= {"wc", "wo", "b0"}
        assert list(s["scenarios"]) == ["nominal@0.5"]
        m = s["scenarios"]["nominal@0.5"]
        assert m["rms_error_m"] > 0 and not m["diverged"]
        assert np.isclose(m["objective"], s["objective"], rtol=1e-9)  # one scenario: J = J_s
    assert r["final"]["objective"] < r["initial"]["objective"]
    # Table 1 (PM 34 deg) violates the default constraints: the run starts where the
    # feasibility restoration put it, and both ends meet them
    assert r["initial"]["gains"]["wc"] != [35.0, 30.0]
    assert r["constraints"]["initial"]["feasible"] and r["constraints"]["final"]["feasible"]
    for j in ("joint1", "joint2"):  # checked again on the analysis envelope
        assert r["design"]["final"]["margins"][j]["phase_margin_deg"] >= 45.0
        assert r["design"]["final"]["margins"][j]["ms"] <= 2.0
        assert r["design"]["paper"]["margins"][j]["phase_margin_deg"] < 40.0
    assert set(r["design"]["final"]["paper_scenarios"]) == {"nominal", "payload",
                                                            "corner_steps", "edge_steps"}
    # the arm's range of b(theta2): the default arm's joint-1 gain is 20 at theta2 = 90 deg
    (lo1, hi1), (lo2, hi2) = r["design"]["final"]["b_range"]
    assert lo1 < 20.0 < hi1 and lo2 < 55.0 < hi2
    assert "mm" in r["headline"] and "PM" in r["headline"]
    h = r["heldout"]
    assert h["scenarios"] == ["payload@0.3", "payload@1.0", "corner_steps@other",
                              "edge_steps@other"]
    assert h["initial"] > 0 and h["final"] > 0
    b = r["baseline"]
    assert b["method"] == "random" and b["rollouts"] <= r["rollouts"]
    assert b["candidates"] == int(r["rollouts"] // 1)  # one scenario: one rollout each
    assert r["stability"] is None  # the constraints' limit replaces it
    assert len(r["pareto"]["effort_scale"]) == 2
    f = r["robustness_front"]
    assert f["random_designs"] == 4 and set(f["named"]) >= {"Table 1 LADRC", "tuned LADRC"}
    # the front's vmapped loss rollouts agree with the report's full simulations
    assert f["named"]["Table 1 LADRC"]["rms_mm"][1] == pytest.approx(
        r["design"]["paper"]["paper_scenarios"]["payload"]["rms_mm"], rel=1e-6)


def test_every_file_and_key_written_is_documented(full_run):
    from outputs_doc import undocumented

    out, _ = full_run
    assert undocumented("tune", out) == []


def test_figures_are_written(full_run):
    out, r = full_run
    assert sorted(r["figures"]) == ["front.png", "gains.png", "objective.png", "pareto.png",
                                    "tracking.png"]
    for name in r["figures"]:
        assert (out / name).read_bytes()[:8] == PNG
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_resume_continues_to_the_uninterrupted_result(tmp_path):
    out = tmp_path / "split"
    # resume is the same with or without constraints (the constrained run is checked above)
    assert main(["tune", *TINY, "--iterations", "2", "--baseline", "none", "--no-constraints",
                 "--out", str(out)]) == 0
    assert json.loads((out / "report.json").read_text())["iterations"] == 2
    assert main(["tune", *TINY, "--iterations", "4", "--baseline", "none", "--no-constraints",
                 "--resume", "--out", str(out), "--json"]) == 0
    r2 = json.loads((out / "report.json").read_text())
    assert r2["iterations"] == 4 and r2["config"]["resumed"]
    whole = tmp_path / "whole"
    assert main(["tune", *TINY, "--iterations", "4", "--baseline", "none", "--no-constraints",
                 "--out", str(whole)]) == 0
    r = json.loads((whole / "report.json").read_text())
    for k in ("wc", "wo", "b0"):
        np.testing.assert_allclose(r2["final"]["gains"][k], r["final"]["gains"][k], rtol=1e-6)


@pytest.mark.parametrize("argv, needle", [
    (["--iterations", "0"], "--iterations"),
    (["--controller", "lqr"], "--controller"),
    (["--lr", "-1"], "--lr"),
    (["--lr-patience", "-1"], "--lr-patience"),
    (["--baseline", "bayes"], "--baseline"),
    (["--devices", "0"], "--devices"),
])
def test_bad_arguments_exit_2_with_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["tune", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err


QUIET = ("building the objective", "checking the start against the loop constraints")


def _error_lines(err: str) -> list[str]:
    """The lines of ``err`` that are not the progress display's: a check that lasts over a
    second (compiling, restoring the start) is shown off a terminal before its error."""
    lines = err.strip().splitlines()
    progress = [ln for ln in lines if ln.startswith("tune ladrc: ")]
    assert all(ln[len("tune ladrc: "):].startswith(QUIET) for ln in progress), progress
    return [ln for ln in lines if ln not in progress]


def test_bad_values_found_later_exit_2_with_one_line(tmp_path, capsys):
    assert main(["tune", "--scenarios", "bogus", "--out", str(tmp_path)]) == 2
    bogus = capsys.readouterr().err.strip().splitlines()  # refused before any work
    assert len(bogus) == 1 and "'bogus'" in bogus[0]
    assert main(["tune", "--resume", "--out", str(tmp_path / "none")]) == 2
    # the bare arm: Table 1 is outside the discrete stability region and is refused
    assert main(["tune", *TINY, "--armature", "0", "0", "--out", str(tmp_path)]) == 2
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 2
    assert "--resume" in lines[0] and "outside the discrete stability region" in lines[1]


def test_devices_that_do_not_divide_the_starts_are_refused(tmp_path, capsys):
    assert main(["tune", *TINY, "--starts", "4", "--devices", "3", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--devices: 3 does not divide --starts 4" in err and not any(tmp_path.iterdir())


def _without_times(r):
    if isinstance(r, dict):
        return {k: _without_times(v) for k, v in r.items()
                if not (k.endswith("time_s") or k in ("iterations_per_s", "resumed"))}
    if isinstance(r, list):
        return [_without_times(v) for v in r]
    return r


@pytest.fixture(scope="module")
def twice(tmp_path_factory):
    """Two runs with the same arguments: their reports as written, and the first one's
    progress log (stderr, not a terminal)."""
    reports, log = [], io.StringIO()
    for name in ("a", "b"):
        out = tmp_path_factory.mktemp("twice") / name
        with contextlib.redirect_stderr(log if name == "a" else io.StringIO()):
            assert main(["tune", *TINY, "--iterations", "2", "--baseline", "random", "--out",
                         str(out)]) == 0
        reports.append(json.loads((out / "report.json").read_text()))
    return reports, log.getvalue()


def test_identical_runs_write_identical_reports(twice):
    reports = []
    for r in twice[0]:
        r = dict(r, figures=sorted(r["figures"]))
        reports.append(_without_times(r))
    assert reports[0] == reports[1]
    assert reports[0]["rollouts_per_gradient"] == 7.0  # one scenario x (1 + 6 tangents)


def test_the_progress_log_names_every_stage_in_order(twice):
    """Off a terminal, a line at every stage (the checks before the work when they last over
    a second): the work after the iterations is named too."""
    stages = [re.split(r" \d+/\d+| \(\d", ln.split(": ", 1)[1])[0]  # without count, time
              for ln in twice[1].splitlines() if ln.startswith("tune ladrc: ")]
    first_seen = list(dict.fromkeys(stages))  # in order, each once
    checks = [s for s in first_seen if s in QUIET]  # shown when they last over a second
    assert first_seen[:len(checks)] == checks and checks == [s for s in QUIET if s in checks]
    assert first_seen[len(checks):] == ["compiling the forward gradient", "iterating",
                          "random search at the same cost, for comparison",
                          "design summaries: envelope margins and the paper's scenarios",
                          "figures", "the report: held-out scenarios, constraints, figures"
                          " of merit"]


def test_constraints_no_design_can_meet_exit_2_naming_them(tmp_path, capsys):
    assert main(["tune", *TINY, "--iterations", "2", "--min-phase-margin", "89", "--out",
                 str(tmp_path / "x")]) == 2
    err = "\n".join(_error_lines(capsys.readouterr().err))
    assert len(err.splitlines()) == 1
    assert "min_phase_margin_deg=89.0" in err and "best value reached" in err
    assert "nan" not in err.lower()


def test_final_gains_file_loads_back(full_run):
    """tune writes its final gains as a gains file; it loads to the report's final gains and
    simulate takes it as --gains."""
    import ladrc_jax as lj

    out, r = full_run
    assert r["gains_file"] == "gains.toml"
    g = lj.load_gains(out / "gains.toml")
    assert isinstance(g, lj.LADRCGains)
    for k in ("wc", "wo", "b0"):
        np.testing.assert_array_equal(np.asarray(getattr(g, k)), r["final"]["gains"][k])
    assert main(["simulate", "--gains", str(out / "gains.toml"), "--dt", "0.001"]) == 0


def test_starts_run_as_one_batch_whose_start_0_is_the_single_run(twice, tmp_path):
    """--starts 3: start 0 of the batched run follows the single-start run exactly (same
    start, same steps); the report names the best start and the spread."""
    assert main(["tune", *TINY, "--iterations", "2", "--baseline", "none", "--starts", "3",
                 "--out", str(tmp_path / "three")]) == 0
    one = twice[0][0]  # the same run with one start (its baseline comes after the fit)
    three = json.loads((tmp_path / "three" / "report.json").read_text())
    s = three["starts"]
    assert one["starts"] is None and s["n"] == 3 and len(s["final_objective"]) == 3
    np.testing.assert_allclose(s["final_objective"][0], one["history"]["objective"][-1],
                               rtol=1e-9)
    assert s["best_objective"] == min(s["final_objective"])
    assert three["history"]["objective"][-1] == pytest.approx(s["best_objective"], rel=1e-12)
    assert s["rollouts_total"] == 3 * s["rollouts_per_start"] == 3 * three["rollouts"]


def test_an_interrupt_while_the_objective_is_built_says_nothing_was_saved(tmp_path, capsys,
                                                                          monkeypatch):
    from tuning import tune as tn

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tn, "make_problem", interrupted)
    assert main(["tune", *TINY, "--out", str(tmp_path / "x")]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("ladrc-jax tune: interrupted; nothing saved (interrupted before the first"
                       " checkpoint)")
    assert not (tmp_path / "x" / "checkpoint.npz").exists()


def test_a_search_baseline_that_cannot_run_leaves_the_tuned_result(tmp_path, capsys,
                                                                   monkeypatch):
    """Too few feasible designs in the baseline's box: the run still writes its result and
    says why the comparison is missing."""
    import ladrc_jax as lj
    from tuning import baselines

    def refused(*a, **k):
        raise lj.InputError("random search: almost no candidate in the box is inside the"
                            " stability region; narrow the bounds")

    monkeypatch.setattr(baselines, "random_search", refused)
    out = tmp_path / "x"
    assert main(["tune", *TINY, "--iterations", "2", "--out", str(out)]) == 0
    r = json.loads((out / "report.json").read_text())
    assert r["baseline"] is None and r["rollouts_to_match_baseline"] is None
    assert r["baseline_skipped"].startswith("random search: almost no candidate")
    assert r["final"]["objective"] < r["initial"]["objective"]
    assert "search baseline skipped: random search: almost no" in capsys.readouterr().out


def test_the_default_gradient_mode_is_reverse():
    """Reverse mode by default: 3.4x faster per gradient than forward mode's 6 tangents for
    the default objective (README, Gradient mode); the other modes stay selectable."""
    from ladrc_jax.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["tune", "--out", "x"]).mode == "reverse"
    assert parse(["tune", "--out", "x", "--mode", "forward"]).mode == "forward"
