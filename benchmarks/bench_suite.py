"""Benchmark of the test suite: its wall time and where the seconds go.

    python benchmarks/bench_suite.py                       # the default run, about 6 min
    python benchmarks/bench_suite.py --root OTHER          # + another checkout, same run
    python benchmarks/bench_suite.py -- tests/test_rollout.py -n0   # pytest's own arguments

Runs ``python -m pytest -q`` (the README's test command, plus the arguments after ``--``)
with the plugin ``suite_events.py`` and prints: the wall time from launch to exit and the
time pytest reports; the seconds before the first test (start-up and collection, the
slowest process); the tests' seconds summed (setup, call and teardown, all workers), of
which JAX's tracing, lowering and XLA compilation in the test processes, and the
persistent compilation cache's writes and reads, and Python's garbage collections in the
test processes (all, and the full ones); the test files and the program families
with the most seconds. With ``--root OTHER`` the suite of OTHER (its tests, its code first on
``sys.path``, this environment's packages) runs first and each figure is printed beside
it with the ratio, since the shared machine's speed drifts by 15-30 % within an hour:
compare within one run. ``--out FILE`` writes the figures as JSON; ``--file-seconds FILE``
writes this tree's seconds per test file, the table the suite's workers order the files by
(``tests/file_seconds.json``, ``tests/file_order.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
STAGES = {"jaxpr_trace_duration": "tracing", "jaxpr_to_mlir_module_duration": "lowering",
          "backend_compile_duration": "XLA compilation"}


def run_suite(root: Path, pytest_args: list[str]) -> dict:
    """Run the suite of the checkout ``root`` with the recorder on; its figures."""
    with tempfile.TemporaryDirectory(prefix="suite_events_") as events:
        env = dict(os.environ, SUITE_EVENTS_DIR=events)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), str(HERE),
                                                          env.get("PYTHONPATH")]))
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "suite_events",
               "-p", "no:cacheprovider", *pytest_args]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if p.returncode != 0:
            sys.stderr.write(p.stdout[-3000:] + p.stderr[-3000:])
            raise SystemExit(f"the suite of {root} failed (exit {p.returncode})")
        records = {f.stem: json.loads(f.read_text()) for f in Path(events).glob("*.json")}
    return summarise(records, wall, p.stdout)


def summarise(records: dict, wall: float, stdout: str) -> dict:
    """Figures from the recorder's files (``suite_events.py``) and pytest's last line."""
    m = re.search(r"(\d+) passed.* in ([\d.]+)s", stdout)
    tests = records.get("controller", {}).get("tests", {})
    stages, files, cache = defaultdict(float), defaultdict(float), defaultdict(float)
    programs = defaultdict(lambda: [0.0, 0])
    for rec in records.values():
        for evs in rec["events"].values():
            for name, (s, _) in evs.items():
                stages[f"{STAGES[name]}_s"] += s
        for name, (s, n) in rec["programs"].items():
            stage, _, program = name.partition(" ")
            acc = programs[f"{STAGES[stage]} {program}"]
            acc[0], acc[1] = acc[0] + s, acc[1] + n
        for name, (s, _) in rec["cache"].items():
            cache[f"cache {name}_s"] += s
        for name, (s, _) in rec.get("gc", {}).items():
            cache[f"gc {name}_s"] += s
    for test, s in tests.items():
        files[test.split("::")[0]] += s
    first = [r.get("first_test_s") or 0.0 for r in records.values()]
    return {"wall_s": wall, "passed": int(m.group(1)) if m else None,
            "pytest_s": float(m.group(2)) if m else None,
            "workers": sum(1 for k in records if k.startswith("gw")) or 1,
            "first_test_s": max(first, default=0.0), "test_s": sum(tests.values()),
            **stages, **cache,
            "files": dict(sorted(files.items(), key=lambda kv: -kv[1])),
            "programs": dict(sorted(programs.items(), key=lambda kv: -kv[1][0]))}


def file_seconds_table(run: dict) -> dict[str, float]:
    """{test file: seconds} of one run, longest first, to 0.01 s (``tests/file_order.py``)."""
    return {f: round(s, 2) for f, s in sorted(run["files"].items(), key=lambda kv: -kv[1])}


def print_figures(runs: dict, top: int) -> None:
    names = list(runs)
    head = "".join(f"{n:>16}" for n in names) + ("       ratio" if len(names) == 2 else "")
    print(f"{'':34}{head}")
    keys = ["wall_s", "pytest_s", "passed", "workers", "first_test_s", "test_s", "tracing_s",
            "lowering_s", "XLA compilation_s", "cache put_s", "cache get_s", "gc all_s",
            "gc full_s"]
    for k in keys:
        vals = [runs[n].get(k) for n in names]
        cells = "".join(f"{v:>16.1f}" if isinstance(v, float) else f"{v!s:>16}" for v in vals)
        ratio = (f"{vals[1] / vals[0]:>12.3f}" if len(vals) == 2 and all(
            isinstance(v, (int, float)) and v for v in vals) else "")
        print(f"{k:34}{cells}{ratio}")
    last = runs[names[-1]]
    print(f"\ntest files with the most seconds ({names[-1]}):")
    for f, s in list(last["files"].items())[:top]:
        print(f"  {s:7.1f} s  {f}")
    print(f"\nprograms with the most seconds ({names[-1]}; seconds, count):")
    for p, (s, n) in list(last["programs"].items())[:top]:
        print(f"  {s:7.1f} s {n:6d}  {p}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    cut = argv.index("--") if "--" in argv else len(argv)
    own, extra = argv[:cut], argv[cut + 1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, help="another checkout, run first as the baseline")
    ap.add_argument("--top", type=int, default=12, help="rows of the file and program lists")
    ap.add_argument("--out", type=Path, help="write the figures as JSON to this file")
    ap.add_argument("--file-seconds", type=Path, metavar="FILE",
                    help="write this tree's seconds per test file as JSON (the order of"
                         " the suite's files: tests/file_seconds.json)")
    args = ap.parse_args(own)
    if args.root and not (args.root / "tests").is_dir():
        ap.error(f"--root {args.root}: no tests/ directory there; allowed a checkout of this"
                 " repository")
    runs = {}
    if args.root:
        runs["baseline"] = run_suite(args.root.resolve(), extra)
    runs["this tree"] = run_suite(REPO, extra)
    print_figures(runs, args.top)
    if args.out:
        from ladrc_jax.io import atomic_write

        atomic_write(args.out, lambda f: json.dump(runs, f, indent=1))
        print(f"wrote {args.out}")
    if args.file_seconds:
        from ladrc_jax.io import atomic_write

        table = file_seconds_table(runs["this tree"])
        atomic_write(args.file_seconds, lambda f: f.write(json.dumps(table, indent=1) + "\n"))
        print(f"wrote {args.file_seconds}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
