"""The order in which pytest-xdist's workers take the test files: longest first.

Under ``--dist loadfile --no-loadscope-reorder`` (``pyproject.toml``) each worker takes the
next whole test file in collection order when it runs short of work. In alphabetical order a
long file that comes late (the notebooks: over a minute in one file) leaves one worker
finishing it alone while the other has nothing left; taken longest first, the short files
fill in at the end and the workers finish together (the longest-processing-time rule).

``FILE_SECONDS`` (``tests/file_seconds.json``) holds each file's seconds from a run of the
suite, written by ``python benchmarks/bench_suite.py --file-seconds tests/file_seconds.json``.
The figures only order the files: a stale or missing entry changes the wall time, never a
result. A file not listed runs after the listed ones.
"""

from __future__ import annotations

import json
from pathlib import Path

FILE_SECONDS = Path(__file__).with_name("file_seconds.json")


def file_seconds(path: Path = FILE_SECONDS) -> dict[str, float]:
    """{test file relative to the repository ("tests/test_x.py"): seconds}; {} if absent."""
    try:
        return {str(k): float(v) for k, v in json.loads(path.read_text()).items()}
    except FileNotFoundError:
        return {}


def file_of(nodeid: str) -> str:
    """The test file of a pytest node id ("tests/test_x.py::test_y[1]" -> "tests/test_x.py")."""
    return nodeid.split("::", 1)[0]


def longest_files_first(items: list, seconds: dict[str, float]) -> None:
    """Sort pytest ``items`` in place: files by ``seconds`` (longest first; a file not listed
    counts 0 s), each file's tests kept together in their own order (a stable sort), files of
    equal seconds in their collection order."""
    items.sort(key=lambda item: -seconds.get(file_of(item.nodeid), 0.0))
