"""tests/file_order.py: pytest-xdist's workers take the test files longest first."""

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import file_order as fo

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]

CONFTEST = '''
import sys
sys.path.insert(0, {tests!r})
from file_order import file_seconds, longest_files_first
from pathlib import Path

def pytest_collection_modifyitems(config, items):
    if hasattr(config, "workerinput"):
        longest_files_first(items, file_seconds(Path(__file__).with_name("seconds.json")))
'''

TEST_FILE = '''
import os
import pytest

@pytest.mark.parametrize("i", range({n}))
def test_log(i):
    with open(os.environ["ORDER_LOG"], "a") as f:
        f.write(f"{name} {{i}}\\n")
'''


def test_listed_files_exist_and_take_seconds():
    seconds = fo.file_seconds()
    assert len(seconds) >= 50
    missing = [f for f in seconds if not (REPO / f).is_file()]
    assert not missing, f"tests/file_seconds.json lists files that are gone: {missing}"
    assert all(s >= 0 for s in seconds.values())


def test_files_sort_longest_first_each_kept_together_in_its_order():
    ids = ["tests/a.py::t1", "tests/b.py::t1", "tests/b.py::t2", "tests/c.py::t1",
           "tests/a.py::t2", "tests/d.py::t1"]
    items = [SimpleNamespace(nodeid=i) for i in ids]
    fo.longest_files_first(items, {"tests/c.py": 9.0, "tests/a.py": 2.0, "tests/b.py": 5.0})
    assert [i.nodeid for i in items] == ["tests/c.py::t1", "tests/b.py::t1", "tests/b.py::t2",
                                        "tests/a.py::t1", "tests/a.py::t2", "tests/d.py::t1"]


def test_a_missing_table_orders_nothing(tmp_path):
    assert fo.file_seconds(tmp_path / "none.json") == {}
    assert fo.file_of("tests/test_x.py::test_y[a::b]") == "tests/test_x.py"


def _project_options(workers: int) -> list[str]:
    """pyproject.toml's pytest options, with ``workers`` pytest-xdist workers."""
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    opts = shlex.split(config["tool"]["pytest"]["ini_options"]["addopts"])
    opts[opts.index("-n") + 1] = str(workers)
    return opts


def test_a_worker_runs_the_files_in_the_tables_order(tmp_path):
    """The project's xdist options take the collection order as it is: pytest-xdist's own
    reorder (most tests first) would run b, c, a, alphabetical order a, b, c."""
    (tmp_path / "conftest.py").write_text(CONFTEST.format(tests=str(REPO / "tests")))
    for name, n in (("a", 1), ("b", 3), ("c", 2)):
        (tmp_path / f"test_{name}.py").write_text(TEST_FILE.format(n=n, name=name))
    (tmp_path / "seconds.json").write_text(json.dumps({"test_c.py": 5.0, "test_a.py": 3.0}))
    log = tmp_path / "order.log"
    env = dict(os.environ, ORDER_LOG=str(log))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *_project_options(1),
           "-c", os.devnull, "--rootdir", str(tmp_path), str(tmp_path)]
    p = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    files = [line.split()[0] for line in log.read_text().splitlines()]
    assert files == ["c", "c", "a", "b", "b", "b"]
