"""`ladrc-jax analyze` in-process: the JSON schema, unstable designs, gains files, figures,
bad arguments."""

import contextlib
import io
import json
import math

import pytest

from ladrc_jax.analysis import POINT_KEYS
from ladrc_jax.cli import main

PNG = b"\x89PNG\r\n\x1a\n"
FIGURES = ("bode.png", "nyquist.png", "sensitivity.png")
SMALL = ["--payload", "0", "1.5", "--theta2", "0.5", "1.45", "2.2"]  # 6 points per joint


def _no_nan(obj):
    """True when no float in ``obj`` is NaN or infinite."""
    if isinstance(obj, dict):
        return all(_no_nan(v) for v in obj.values())
    if isinstance(obj, list):
        return all(_no_nan(v) for v in obj)
    return not (isinstance(obj, float) and not math.isfinite(obj))


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """The default envelope (16 theta2 along the octagon x 3 payloads), Table 1 LADRC."""
    out = tmp_path_factory.mktemp("analyze") / "default"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["analyze", "--out", str(out)]) == 0
    return out, json.loads((out / "margins.json").read_text()), text.getvalue()


def test_json_keys_are_the_schema(default_run):
    out, r, _ = default_run
    assert set(r) == {"points", "worst", "coupled", "gains", "config"}
    assert len(r["points"]) == 2 * 3 * 16
    for p in r["points"]:
        assert tuple(p) == POINT_KEYS
        assert p["joint"] in (1, 2) and p["stable"] is True
        assert p["gain_margin_up_db"] > 0 > p["gain_margin_down_db"]
        assert 0 < p["phase_margin_deg"] < 90 and p["ms"] > 1 and p["noise_to_torque"] > 0
        assert p["delay_margin_samples"] == pytest.approx(p["delay_margin_s"] / 1e-3)
    assert set(r["worst"]) == {"1", "2"}
    for j, w in r["worst"].items():
        assert w["stable"] is True and w["unstable_points"] == 0 and w["points"] == 48
        pm = w["phase_margin_deg"]
        joint = [p for p in r["points"] if p["joint"] == int(j)]
        assert pm["value"] == min(p["phase_margin_deg"] for p in joint)
        hit = [p for p in joint if p["phase_margin_deg"] == pm["value"]][0]
        assert (hit["theta2"], hit["payload"]) == (pm["theta2"], pm["payload"])
        assert w["ms"]["value"] == max(p["ms"] for p in joint)
    assert r["coupled"] and {c["joint"] for c in r["coupled"]} == {1, 2}
    for c in r["coupled"]:
        assert set(POINT_KEYS[:-1]) - {"b"} <= set(c) and "theta1" in c and c["worst_for"]
        assert c["stable"] is True and c["ms"] > 1
    assert r["gains"]["wc"] == [35.0, 30.0] and r["gains"]["b0"] == [20.0, 55.0]
    cfg = r["config"]
    assert cfg["controller"] == "ladrc" and cfg["eso"] == "zoh" and cfg["dt"] == 1e-3
    assert cfg["payloads"] == [0.0, 0.75, 1.5] and len(cfg["theta2"]) == 16
    assert min(cfg["theta2"]) == 0.0 and cfg["theta2"][-1] == pytest.approx(2.4188585, abs=1e-6)
    assert _no_nan(r)


def test_figures_are_written(default_run):
    out, _, _ = default_run
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == PNG and len(data) > 20_000
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_every_file_and_key_written_is_documented(default_run):
    from outputs_doc import undocumented

    out, _, _ = default_run
    assert undocumented("analyze", out) == []


def test_json_flag_prints_the_report(tmp_path, capsys):
    from outputs_doc import undocumented

    out = tmp_path / "j"
    assert main(["analyze", *SMALL, "--controller", "pid", "--json", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert undocumented("analyze", out, stdout) == []  # PID gains and a null eso too
    printed = json.loads(stdout)
    assert printed == json.loads((out / "margins.json").read_text())
    assert printed["config"]["controller"] == "pid" and printed["config"]["eso"] is None
    assert printed["gains"]["kp"] == [300.0, 150.0]
    assert len(printed["points"]) == 12 and all(p["stable"] for p in printed["points"])


def test_text_output_has_a_table_per_joint(default_run):
    out, _, text = default_run
    assert "joint 1:" in text and "joint 2:" in text
    assert "phase margin (deg)" in text and "theta2 (rad)" in text and "payload (kg)" in text
    assert "coupled" in text and str(out / "margins.json") in text


def test_unstable_design_reports_nulls_without_nan(tmp_path, capsys):
    # b0 = (1, 2): the true gains are 5-57, so b / b0 is 5-28 (up to +29 dB of loop gain)
    out = tmp_path / "u"
    assert main(["analyze", "--b0", "1", "2", *SMALL, "--json", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    text = (out / "margins.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    r = json.loads(text)
    assert _no_nan(r) and json.loads(captured.out)["points"] == r["points"]
    bad = [p for p in r["points"] if not p["stable"]]
    assert bad and "unstable" in captured.err
    for p in bad:
        assert all(p[k] is None for k in POINT_KEYS[5:])
        assert p["b"] > 0 and p["theta2"] is not None
    w2 = r["worst"]["2"]
    assert w2["stable"] is False and w2["unstable_points"] == w2["points"] == 6
    assert w2["phase_margin_deg"]["value"] is None and w2["radius"]["value"] > 1
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == PNG


def test_gains_from_a_tuning_report(tmp_path, capsys):
    report = {"controller": "ladrc", "iterations": 3,
              "initial": {"gains": {"wc": [35.0, 30.0], "wo": [500.0, 500.0],
                                    "b0": [20.0, 55.0], "alpha": [3.0, 3.0, 1.0]}},
              "final": {"gains": {"wc": [20.0, 15.0], "wo": [150.0, 120.0],
                                  "b0": [18.0, 40.0], "alpha": [3.0, 3.0, 1.0]}}}
    path = tmp_path / "report.json"
    path.write_text(json.dumps(report))
    assert main(["analyze", "--gains", str(path), *SMALL, "--json",
                 "--out", str(tmp_path / "o")]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["gains"]["wc"] == [20.0, 15.0] and r["gains"]["b0"] == [18.0, 40.0]
    assert r["config"]["gains_source"] == str(path) and r["config"]["controller"] == "ladrc"
    # a plain PID gains object selects the PID; --kp overrides the file
    pid = tmp_path / "pid.json"
    pid.write_text(json.dumps({"kp": [200.0, 100.0], "ki": [10.0, 10.0], "kd": [0.4, 0.3]}))
    assert main(["analyze", "--gains", str(pid), "--kp", "250", "120", *SMALL, "--json",
                 "--out", str(tmp_path / "p")]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["config"]["controller"] == "pid" and r["gains"]["kp"] == [250.0, 120.0]
    assert r["gains"]["kd"] == [0.4, 0.3] and r["gains"]["tf"] == [0.002, 0.002]


def test_simulate_takes_a_gains_file_and_keeps_its_default(tmp_path, capsys):
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"wc": [35.0, 30.0], "wo": [500.0, 500.0], "b0": [20.0, 55.0]}))
    args = ["simulate", "--json"]
    assert main(args) == 0
    default = json.loads(capsys.readouterr().out)
    assert main([*args, "--gains", str(path)]) == 0
    from_file = json.loads(capsys.readouterr().out)
    assert default["controller"] == from_file["controller"] == "ladrc"
    assert from_file == default  # the same gains as Table 1


@pytest.mark.parametrize("content,words", [
    ("{not json", ["not valid JSON"]),
    ('{"wc": [1, 2], "wo": [100, 100]}', ["'b0'", "missing"]),
    ('{"wc": [1, 2], "wo": [100, 100], "b0": [1, "x"]}', ["'b0'", "2 finite numbers"]),
    ('{"wc": [-1, 2], "wo": [100, 100], "b0": [1, 2]}', ["'wc'", "out of range"]),
    ('{"wc": [1, 2], "wo": [100, 100], "b0": [1, 2], "w0": 3}', ["'w0'", "not allowed"]),
    ('{"final": {"objective": 3}}', ["'final.gains'"]),
    ('{"final": {"gains": {"wc": [1, 2], "wo": [1, 1]}}}', ["'final.gains.b0'", "missing"]),
    ('{"wc": [1, 2], "kp": [1, 2]}', ["both LADRC and PID"]),
    ("[1, 2]", ["JSON object"]),
])
def test_malformed_gains_file_exits_2_naming_file_and_key(tmp_path, capsys, content, words):
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert main(["analyze", "--gains", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gains" in err[0] and str(path) in err[0]
    for w in words:
        assert w in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv,name", [
    (["--gains", "nowhere.json"], "--gains"),
    (["--payload", "-1"], "--payload"),
    (["--theta2", "nan"], "--theta2"),
    (["--dt", "0.2"], "--dt"),
    (["--dt", "0"], "--dt"),
    (["--eso", "rk4"], "--eso"),
    (["--controller", "pid", "--wc", "3", "3"], "--wc"),
    (["--b0", "0", "5"], "--b0"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, name):
    with pytest.raises(SystemExit) as exc:  # argparse errors exit from parse_args
        rc = main(["analyze", *argv, "--out", str(tmp_path / "o")])
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and name in err[0] and "Traceback" not in err[0]


def test_gains_file_of_the_other_controller_exits_2(tmp_path, capsys):
    path = tmp_path / "lad.json"
    path.write_text(json.dumps({"wc": [35.0, 30.0], "wo": [500.0, 500.0], "b0": [20.0, 55.0]}))
    assert main(["analyze", "--gains", str(path), "--controller", "pid"]) == 2
    err = capsys.readouterr().err
    assert "--gains" in err and "LADRC" in err and str(path) in err
