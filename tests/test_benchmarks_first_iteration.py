"""benchmarks/bench_first_iteration.py: the recorder sees the stages and JAX's events of a
process, and the summary assigns each event to the stage it ends in."""

import importlib.util
import io
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from tuning import progress

_HERE = Path(__file__).resolve().parents[1] / "benchmarks"
_spec = importlib.util.spec_from_file_location("ladrc_benchmark_first_iteration",
                                               _HERE / "bench_first_iteration.py")
bf = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = bf
_spec.loader.exec_module(bf)


def test_summary_assigns_each_event_to_its_stage():
    rec = {"stages": [["building", 1.0], ["compiling", 3.0], ["iterating", 7.0]],
           "events": [["tracing", 0.5, 0.1], ["compilation", 2.0, 0.4],
                      ["compilation", 2.5, 0.3], ["compilation", 6.0, 2.5],
                      ["cache read", 6.0, 0.2], ["lowering", 8.0, 0.05]],
           "first_iteration_s": 8.0}
    rows = bf.summarise(rec)
    assert [r["stage"] for r in rows] == ["start-up", "building", "compiling", "iterating"]
    assert [r["seconds"] for r in rows] == [1.0, 2.0, 4.0, 1.0]
    assert rows[0]["tracing"] == [0.1, 1]
    assert rows[1]["compilation"] == [pytest.approx(0.7), 2] and rows[1]["longest_s"] == 0.4
    assert rows[2]["compilation"] == [2.5, 1] and rows[2]["cache read"] == [0.2, 1]
    assert rows[3]["lowering"] == [0.05, 1]  # the event that ends with the first iteration
    with pytest.raises(ValueError, match="no first iteration"):
        bf.summarise(dict(rec, first_iteration_s=None))


def test_recorder_sees_stages_events_and_the_first_iteration_then_lets_go():
    stage, update = progress.Progress.stage, progress.Progress.update
    rec = bf.Recorder(time.perf_counter())
    undo = rec.install()
    try:
        p = progress.Progress(3, "test", stream=io.StringIO(), tty=False)
        p.stage("compiling")
        f = jax.jit(lambda x: jnp.cos(x) * 3.0 - x)  # a program no other test compiles
        f(jnp.float32(1.0)).block_until_ready()
        p.stage("iterating")
        p.update(1)
        p.stage("after")  # after the first iteration: not recorded
        p.close()
    finally:
        undo()
    assert [name for name, _ in rec.stages] == ["compiling", "iterating"]
    assert rec.first_iteration_s >= rec.stages[-1][1] > rec.stages[0][1] > 0
    kinds = {k for k, _, _ in rec.events}
    assert "tracing" in kinds and ("compilation" in kinds or "cache read" in kinds)
    assert (progress.Progress.stage, progress.Progress.update) == (stage, update)
    n = len(rec.events)
    jax.jit(lambda x: jnp.sin(x) * 5.0 + x)(jnp.float32(2.0)).block_until_ready()
    assert len(rec.events) == n  # unregistered


def test_worker_writes_its_record_when_the_command_fails(tmp_path, capsys):
    out = tmp_path / "rec.json"
    with pytest.raises(SystemExit) as exit_:
        bf.worker(["tune", "--iterations", "0"], out)
    assert exit_.value.code == 2 and "--iterations" in capsys.readouterr().err
    rec = json.loads(out.read_text())
    assert rec["first_iteration_s"] is None and rec["stages"] == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.json"]  # no temporaries


def test_the_arguments_after_the_separator_reach_every_run(monkeypatch, tmp_path, capsys):
    seen = []

    def fake_run(cache, extra, work, label, root=None):
        seen.append((cache.name, extra))
        t = 1.0 + len(seen)
        return {"stages": [["iterating", 0.5]], "events": [], "first_iteration_s": t}

    monkeypatch.setattr(bf, "run", fake_run)
    assert bf.main(["--out", str(tmp_path / "f.json"), "--", "--mode", "forward"]) == 0
    assert seen == [("cache-a", ["--mode", "forward"]), ("cache-a", ["--mode", "forward"]),
                    ("cache-b", ["--mode", "forward", "--no-constraints"])]
    figures = json.loads((tmp_path / "f.json").read_text())
    assert list(figures) == ["cold", "warm", "cold, no constraints"]
    assert figures["warm"]["first_iteration_s"] == 3.0
    assert "ratio to cold  1.500" in capsys.readouterr().out


def test_warm_repeats_alternate_with_the_other_tree_and_print_medians(monkeypatch, tmp_path,
                                                                      capsys):
    """``--root OTHER --warm-repeats 3``: OTHER cold in a cache of its own, then the warm runs
    alternating (this tree's first warm run counts), each tree's medians and their ratio."""
    other = tmp_path / "other"
    (other / "benchmarks").mkdir(parents=True)
    (other / "benchmarks" / "bench_first_iteration.py").write_text("")
    seen = []

    def fake_run(cache, extra, work, label, root=None):
        seen.append((cache.name, root))
        mine = root is None
        t = {"cache-a": 2.0, "cache-b": 9.0, "cache-c": 4.0}[cache.name] + 0.1 * len(seen)
        return {"stages": [["compiling", 1.0 if mine else 2.0]], "events": [],
                "first_iteration_s": t}

    monkeypatch.setattr(bf, "run", fake_run)
    assert bf.main(["--root", str(other), "--warm-repeats", "3",
                    "--out", str(tmp_path / "f.json")]) == 0
    assert seen == [("cache-a", None), ("cache-a", None), ("cache-b", None),
                    ("cache-c", other), ("cache-c", other), ("cache-a", None),
                    ("cache-c", other), ("cache-a", None), ("cache-c", other)]
    warm = json.loads((tmp_path / "f.json").read_text())["warm runs"]
    assert warm["this tree"]["first_iteration_s"] == pytest.approx([2.2, 2.6, 2.8])
    assert warm["this tree"]["medians"]["first iteration"] == pytest.approx(2.6)
    assert warm["other"]["medians"]["first iteration"] == pytest.approx(4.7)
    assert warm["other"]["medians"]["start-up"] == 2.0  # stages from the records
    assert warm["other"]["medians"]["compiling"] == pytest.approx(4.7 - 2.0)
    assert warm["other"]["cold"]["first_iteration_s"] == pytest.approx(4.4)
    out = capsys.readouterr().out
    assert "warm, medians of 3 runs" in out and f"{2.6 / 4.7:7.3f}" in out
    assert "other, cold: first iteration 4.40 s" in out
    with pytest.raises(SystemExit, match="no benchmarks"):
        bf.main(["--root", str(tmp_path)])
    with pytest.raises(SystemExit, match="--warm-repeats 0"):
        bf.main(["--warm-repeats", "0"])
