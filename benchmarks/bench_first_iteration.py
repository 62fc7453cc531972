"""Benchmark of the time to the first tuning iteration, stage by stage.

Where a cold and a warm `ladrc-jax tune` spend their seconds before they iterate, by JAX's
compile events:

    python benchmarks/bench_first_iteration.py                # cold, warm, cold unconstrained
    python benchmarks/bench_first_iteration.py --out F.json   # + the figures as JSON
    python benchmarks/bench_first_iteration.py -- --mode forward   # more `tune` arguments

Each run is a fresh `ladrc-jax tune --iterations 1 --baseline none` process (float32, the
default objective and loop constraints, plus the arguments after ``--``) that records, up to
the end of its first iteration, every progress stage it enters (seconds from the process
start) and what JAX did in each: tracing, lowering to MLIR and XLA compilation (seconds,
count, the longest compilation; JAX times a program read back from the persistent cache
as a compilation too) and those reads (seconds, count). Runs, in order:

- "cold": ``LADRC_JAX_CACHE`` pointed at an empty directory;
- "warm": the same directory again;
- "cold, no constraints": ``--no-constraints`` with an empty directory of its own, which
  leaves out the loop margins (their program, which the margin report, the feasibility
  restoration and the iteration share, and the restoration): what the constraints add to
  a cold start.

"first iteration" is the time from the process start to the end of iteration 1 (the first
``Progress.update``); the ratios are against the cold run, measured in the same run of this
script (the shared machine's speed drifts, so compare within one run).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_T0 = time.perf_counter()  # the worker's process start, about (before JAX is imported)

HERE = Path(__file__).resolve().parent
TUNE = ["tune", "--iterations", "1", "--baseline", "none"]
EVENTS = {"jaxpr_trace_duration": "tracing", "jaxpr_to_mlir_module_duration": "lowering",
          "backend_compile_duration": "compilation"}
CACHE_READ = "cache_retrieval_time_sec"
RUNS = (("cold", "a", ()), ("warm", "a", ()), ("cold, no constraints", "b",
                                               ("--no-constraints",)))


class Recorder:
    """Stage entries and JAX's events of one process, from ``t0`` (``time.perf_counter``).

    ``stages``: [[name, start s]]; ``events``: [[kind, at s, seconds]] with kind one of
    ``EVENTS``' values or "cache read"; ``first_iteration_s``: end of iteration 1 or None.
    """

    def __init__(self, t0: float):
        self.t0, self.stages, self.events = t0, [], []
        self.first_iteration_s = None

    def now(self) -> float:
        return time.perf_counter() - self.t0

    def on_duration(self, event: str, duration: float, **kw) -> None:
        name = event.rsplit("/", 1)[-1]
        kind = EVENTS.get(name, "cache read" if name == CACHE_READ else None)
        if kind is not None and self.first_iteration_s is None:
            self.events.append([kind, self.now(), float(duration)])

    def install(self):
        """Listen to JAX and wrap ``Progress.stage`` / ``update``; returns an undo function."""
        import jax.monitoring

        from tuning import progress

        rec, cls = self, progress.Progress
        stage, update = cls.stage, cls.update

        def on_stage(self, name, *a, **k):
            if rec.first_iteration_s is None:
                rec.stages.append([name, rec.now()])
            return stage(self, name, *a, **k)

        def on_update(self, n, *a, **k):
            if rec.first_iteration_s is None and n >= 1:
                rec.first_iteration_s = rec.now()
            return update(self, n, *a, **k)

        jax.monitoring.register_event_duration_secs_listener(self.on_duration)
        cls.stage, cls.update = on_stage, on_update

        def undo():
            cls.stage, cls.update = stage, update
            jax.monitoring.unregister_event_duration_listener(self.on_duration)
        return undo

    def as_json(self) -> dict:
        return {"stages": self.stages, "events": self.events,
                "first_iteration_s": self.first_iteration_s}


def summarise(rec: dict) -> list[dict]:
    """Rows from the process start to the first iteration's end: "start-up" (imports and
    argument checks, up to the first stage) and every stage entered; each with its start and
    seconds, the events reported in it ({kind: [seconds, count]}; an event counts where it
    ends) and its longest compilation (s)."""
    end = rec["first_iteration_s"]
    if end is None:
        raise ValueError("the run has no first iteration")
    stages = [["start-up", 0.0], *rec["stages"]]
    stops = [s for _, s in stages[1:]] + [end]
    rows = []
    for (name, start), stop in zip(stages, stops, strict=True):
        row = {"stage": name, "start_s": start, "seconds": stop - start, "longest_s": 0.0,
               **{k: [0.0, 0] for k in (*EVENTS.values(), "cache read")}}
        for kind, at, sec in rec["events"]:
            if start <= at < stop or (stop == end and at == end):
                row[kind][0] += sec
                row[kind][1] += 1
                if kind == "compilation":
                    row["longest_s"] = max(row["longest_s"], sec)
        rows.append(row)
    return rows


def worker(argv: list[str], out: Path) -> int:
    """``--worker OUT -- ARGS``: ``ladrc-jax ARGS`` in this process, recorded into OUT."""
    rec = Recorder(_T0)
    undo = rec.install()
    from ladrc_jax.cli import main as cli_main

    try:
        rc = cli_main(argv)
    finally:
        undo()
        from ladrc_jax.io import atomic_write

        atomic_write(out, lambda f: json.dump(rec.as_json(), f))
    return rc


def run(cache: Path, extra: list[str], work: Path, label: str) -> dict:
    """One recorded `tune` process with ``cache`` as its cache directory; its record."""
    out, rec = work / f"out-{label}", work / f"{label}.json"
    env = {**os.environ, "JAX_ENABLE_X64": "0", "LADRC_JAX_CACHE": str(cache)}
    env.pop("LADRC_JAX_QUICK", None)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(rec), "--",
           *TUNE, "--out", str(out), *extra]
    p = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stderr[-3000:])
        raise SystemExit(f"{' '.join(cmd)} exited {p.returncode}")
    return json.loads(rec.read_text())


def _cell(v: list) -> str:
    return f"{v[0]:6.2f} ({v[1]:3d})"


def print_run(label: str, rows: list[dict]) -> None:
    print(f"\n{label}: stage (start s, seconds) | tracing, lowering, compilation s (count),"
          " longest compilation s | cache reads s (count)")
    for r in rows:
        print(f"  {r['stage'][:48]:48} {r['start_s']:6.2f} {r['seconds']:6.2f} |"
              f" {_cell(r['tracing'])} {_cell(r['lowering'])} {_cell(r['compilation'])}"
              f" {r['longest_s']:6.2f} | {_cell(r['cache read'])}")


def parse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """(this script's options, the `tune` arguments after ``--``)."""
    own, extra = argv, []
    if "--" in argv:
        i = argv.index("--")
        own, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the figures as JSON to this file")
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    return ap.parse_args(own), extra


def main(argv=None) -> int:
    args, extra = parse(sys.argv[1:] if argv is None else list(argv))
    if args.worker:
        return worker(extra, args.worker)
    figures = {}
    with tempfile.TemporaryDirectory(prefix="bench_first_iteration_") as tmp:
        work = Path(tmp)
        for i, (label, cache, more) in enumerate(RUNS):
            rec = run(work / f"cache-{cache}", [*extra, *more], work, f"run{i}")
            figures[label] = {"first_iteration_s": rec["first_iteration_s"],
                              "stages": summarise(rec)}
            print_run(label, figures[label]["stages"])
    cold = figures["cold"]["first_iteration_s"]
    print("\nfirst iteration (s from the process start):")
    for label, f in figures.items():
        print(f"  {label:24} {f['first_iteration_s']:7.2f}   ratio to cold"
              f" {f['first_iteration_s'] / cold:6.3f}")
    if args.out:
        from ladrc_jax.io import atomic_write

        atomic_write(args.out, lambda f: json.dump(figures, f, indent=1))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
