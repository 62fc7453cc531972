"""End-to-end tests of `ladrc-jax sweep` (tuning.cli_sweep)."""

import json

import numpy as np
import pytest

from ladrc_jax.cli import main
from tuning import sweep as sw


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    rc = main(["sweep", "--grid", "wo=80:800:3", "--grid", "wc=6:60:3", "--grid",
               "b0_ratio=0.2", "--segment-time", "0.3", "--jacobian-samples", "2",
               "--out", str(out), "--json"])
    return rc, out


def test_sweep_writes_arrays_summary_and_figures(run_dir, capsys):
    from outputs_doc import undocumented

    rc, out = run_dir
    assert rc == 0
    assert undocumented("sweep", out) == []
    names = {p.name for p in out.iterdir()}
    assert {"sweep.npz", "sweep.csv", "summary.json", "heatmap.png", "observer_error.png",
            "tracking_error.png"} <= names
    assert not [n for n in names if n.endswith(".tmp")]
    res = sw.load_npz(out / "sweep.npz")
    assert res.dims == ("wo", "wc", "b0_ratio") and res.shape == (3, 3, 1)
    np.testing.assert_allclose(res.coords["wo"], [80.0, np.sqrt(80 * 800), 800.0])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dims"] == ["wo", "wc"] and summary["shape"] == [3, 3]
    st = summary["stability"]
    assert 0 < st["predicted_unstable_fraction"] < 1  # the boundary crosses this grid
    assert len(summary["observer_slopes"]["slopes"]) == 2
    # b0 = 0.2 b and wo T = 0.8: both departures from the theorems' assumptions are named
    outside = " ".join(summary["outside_assumptions"])
    assert "b0 = b" in outside and "wo T up to 0.8" in outside
    lines = (out / "sweep.csv").read_text().splitlines()
    assert len(lines) == 10 and lines[0].startswith("wo,wc,b0_ratio,")


def test_json_output_is_strict(run_dir, capsys):
    # the module fixture printed before capsys of this test; run a tiny list sweep instead
    rc = main(["sweep", "--grid", "wo=100,400", "--grid", "wc=10,20", "--list",
               "--segment-time", "0.3", "--jacobian-samples", "0", "--json",
               "--out", str(run_dir[1] / "list")])
    assert rc == 0
    printed = capsys.readouterr().out
    from outputs_doc import undocumented

    assert undocumented("sweep", None, printed) == []
    s = json.loads(printed)
    assert s["dims"] == ["point"] and s["shape"] == [2]
    assert s["theorem1"]["all_below_fraction"] == 1.0


@pytest.mark.parametrize("argv, needle", [
    (["--grid", "w=1:2:3"], "--grid"),
    (["--grid", "wo=1:2:0"], "--grid"),
    (["--grid", "dt=0.001,0.002", "--dt", "0.001"], "--dt"),
    (["--eso", "rk4"], "--eso"),
    (["--chunk", "0"], "--chunk"),
    (["--grid", "wo=100,200", "--grid", "wc=1", "--list"], "one length"),
])
def test_bad_arguments_exit_2_with_one_line(argv, needle, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        rc = main(["sweep", *argv, "--out", str(tmp_path)])
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err
