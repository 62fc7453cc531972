"""benchmarks/bench_suite.py and its plugin: the recorder sees the tests' seconds and JAX's
compile events, and the summary adds them up as it says."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parents[1] / "benchmarks"
_spec = importlib.util.spec_from_file_location("ladrc_benchmark_suite", _HERE / "bench_suite.py")
bs = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = bs
_spec.loader.exec_module(bs)

TINY_TEST = '''
import gc, time
import jax, jax.numpy as jnp

def test_compiles_once():
    f = jax.jit(lambda x: jnp.sin(x) * 2.0 + x)
    assert float(f(jnp.float32(0.0))) == 0.0
    gc.collect()
    time.sleep(0.2)
'''


def test_summary_adds_the_records_of_every_process():
    rec = {"first_test_s": 1.5, "tests": {}, "cache": {"put": [0.5, 3]},
           "gc": {"all": [0.75, 9], "full": [0.25, 1]},
           "events": {"tests/test_a.py": {"backend_compile_duration": [2.0, 4],
                                          "jaxpr_trace_duration": [1.0, 2]}},
           "programs": {"backend_compile_duration jit(f)": [2.0, 4]}}
    controller = dict(rec, first_test_s=0.5,
                      tests={"tests/test_a.py::t1": 3.0, "tests/test_b.py::t2": 4.0},
                      events={}, programs={}, cache={}, gc={})
    s = bs.summarise({"controller": controller, "gw0": rec, "gw1": rec}, 10.0,
                     "..\n2 passed in 9.50s\n")
    assert (s["passed"], s["pytest_s"], s["workers"], s["wall_s"]) == (2, 9.5, 2, 10.0)
    assert s["test_s"] == 7.0 and s["first_test_s"] == 1.5
    assert s["XLA compilation_s"] == 4.0 and s["tracing_s"] == 2.0 and s["cache put_s"] == 1.0
    assert s["gc all_s"] == 1.5 and s["gc full_s"] == 0.5
    assert list(s["files"]) == ["tests/test_b.py", "tests/test_a.py"]
    assert s["programs"] == {"XLA compilation jit(f)": [4.0, 8]}


def test_plugin_records_a_test_and_its_compilation(tmp_path):
    (tmp_path / "test_tiny.py").write_text(TINY_TEST)
    events = tmp_path / "events"
    events.mkdir()
    env = dict(os.environ, SUITE_EVENTS_DIR=str(events),
               PYTHONPATH=os.pathsep.join(filter(None, [str(_HERE), os.environ.get("PYTHONPATH")])))
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "suite_events",
                        "-p", "no:cacheprovider", "-p", "no:xdist", "test_tiny.py"],
                       cwd=tmp_path, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    rec = json.loads((events / "controller.json").read_text())
    (test, seconds), = rec["tests"].items()
    assert test == "test_tiny.py::test_compiles_once" and seconds >= 0.2
    compiled = rec["events"]["test_tiny.py"]["backend_compile_duration"]
    assert compiled[1] >= 1 and compiled[0] > 0
    assert any(name.startswith("backend_compile_duration jit(") for name in rec["programs"])
    assert rec["first_test_s"] > 0
    (full_s, full_n), (all_s, all_n) = rec["gc"]["full"], rec["gc"]["all"]
    assert full_n >= 1 and all_n >= full_n and all_s >= full_s > 0  # the test's gc.collect()
    assert sorted(q.name for q in events.iterdir()) == ["controller.json"]  # no temporaries


def test_plugin_is_off_without_its_directory(tmp_path):
    (tmp_path / "test_tiny.py").write_text(TINY_TEST)
    env = {k: v for k, v in os.environ.items() if k != "SUITE_EVENTS_DIR"}
    env["PYTHONPATH"] = str(_HERE)
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "suite_events",
                        "-p", "no:cacheprovider", "-p", "no:xdist", "test_tiny.py"],
                       cwd=tmp_path, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    assert not [q for q in tmp_path.rglob("*") if q.suffix in (".json", ".tmp")]


@pytest.mark.parametrize("argv", [["--top", "3", "--", "-n0", "tests/x.py"]])
def test_arguments_after_the_separator_go_to_pytest(argv, monkeypatch):
    seen = []
    monkeypatch.setattr(bs, "run_suite", lambda root, extra: seen.append((root, extra)) or
                        bs.summarise({}, 1.0, "1 passed in 0.90s"))
    assert bs.main(argv) == 0
    assert seen == [(bs.REPO, ["-n0", "tests/x.py"])]


def test_a_root_without_tests_is_refused_naming_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        bs.main(["--root", str(tmp_path)])
    assert e.value.code == 2
    assert f"--root {tmp_path}: no tests/ directory" in capsys.readouterr().err


def test_file_seconds_table_is_longest_first_and_rounded():
    run = {"files": {"tests/test_a.py": 1.234, "tests/test_b.py": 7.0, "tests/test_c.py": 3.456}}
    table = bs.file_seconds_table(run)
    assert list(table.items()) == [("tests/test_b.py", 7.0), ("tests/test_c.py", 3.46),
                                   ("tests/test_a.py", 1.23)]
