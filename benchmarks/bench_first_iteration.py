"""Benchmark of the time to the first tuning iteration, stage by stage.

Where a cold and a warm `ladrc-jax tune` spend their seconds before they iterate, by JAX's
compile events:

    python benchmarks/bench_first_iteration.py                # cold, warm, cold unconstrained
    python benchmarks/bench_first_iteration.py --out F.json   # + the figures as JSON
    python benchmarks/bench_first_iteration.py -- --mode forward   # more `tune` arguments
    python benchmarks/bench_first_iteration.py --root OTHER --warm-repeats 8   # A/B, warm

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

``--warm-repeats N`` runs the warm case N times (a warm start varies by 0.3 s from one
process to the next, mostly in the imports) and prints the medians of its first iteration
and of its stages. ``--root OTHER`` (another checkout of this repository) also runs OTHER's
code (its own benchmark script as the worker, OTHER first on ``PYTHONPATH``) cold in a cache
of its own (printed stage by stage like this tree's cold run) and then warm, alternating with
this tree's warm runs, and prints both medians side by side with their ratio.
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


def run(cache: Path, extra: list[str], work: Path, label: str, root: Path | None = None) -> dict:
    """One recorded `tune` process with ``cache`` as its cache directory (``root``: the code
    and worker of that checkout); its record."""
    out, rec = work / f"out-{label}", work / f"{label}.json"
    env = {**os.environ, "JAX_ENABLE_X64": "0", "LADRC_JAX_CACHE": str(cache)}
    env.pop("LADRC_JAX_QUICK", None)
    script = Path(__file__).resolve()
    if root is not None:
        script = Path(root).resolve() / "benchmarks" / script.name
        env["PYTHONPATH"] = os.pathsep.join(
            [str(Path(root).resolve()), *filter(None, [os.environ.get("PYTHONPATH")])])
    cmd = [sys.executable, str(script), "--worker", str(rec), "--",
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


def warm_runs(args, extra: list[str], work: Path, first: dict) -> dict:
    """``--warm-repeats`` warm runs of this tree (the first one already made: ``first``) and,
    with ``--root``, as many of OTHER's after a cold one of its own, alternating; for each
    tree its runs' first iterations and stage seconds and their medians."""
    trees = {"this tree": (None, "a")}
    cold = None
    if args.root is not None:
        trees["other"] = (args.root, "c")
        cold = run(work / "cache-c", extra, work, "other-cold", args.root)
    runs = {name: [] for name in trees}
    runs["this tree"].append(first)
    for i in range(args.warm_repeats):
        for name, (root, cache) in trees.items():
            if name == "this tree" and i == 0:
                continue
            rec = run(work / f"cache-{cache}", extra, work, f"{name[:5]}-warm{i}", root)
            runs[name].append({"first_iteration_s": rec["first_iteration_s"],
                               "stages": summarise(rec)})
    out = {name: {"first_iteration_s": [r["first_iteration_s"] for r in rs],
                  "medians": medians(rs)} for name, rs in runs.items()}
    if cold is not None:
        out["other"]["cold"] = {"first_iteration_s": cold["first_iteration_s"],
                                "stages": summarise(cold)}
    return out


def medians(runs: list[dict]) -> dict:
    """{"first iteration" or stage name: median seconds} over ``runs`` (a stage counted in
    the runs that entered it)."""
    import numpy as np  # not before the worker's clock starts

    out = {"first iteration": float(np.median([r["first_iteration_s"] for r in runs]))}
    names = dict.fromkeys(row["stage"] for r in runs for row in r["stages"])
    for name in names:
        out[name] = float(np.median([row["seconds"] for r in runs for row in r["stages"]
                                     if row["stage"] == name]))
    return out


def print_warm(warm: dict) -> None:
    if "cold" in warm.get("other", {}):
        print_run("other, cold", warm["other"]["cold"]["stages"])
        print(f"\nother, cold: first iteration {warm['other']['cold']['first_iteration_s']:.2f} s")
    n = len(warm["this tree"]["first_iteration_s"])
    names = list(warm)
    print(f"\nwarm, medians of {n} runs (s): " + ", ".join(names)
          + (" and the ratio this / other" if len(names) == 2 else ""))
    for key, v in warm["this tree"]["medians"].items():
        cells = [f"{warm[name]['medians'].get(key, float('nan')):7.3f}" for name in names]
        if len(names) == 2:
            cells.append(f"{v / warm['other']['medians'].get(key, float('nan')):7.3f}")
        print(f"  {key[:48]:48} " + " ".join(cells))


def parse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """(this script's options, the `tune` arguments after ``--``)."""
    own, extra = argv, []
    if "--" in argv:
        i = argv.index("--")
        own, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the figures as JSON to this file")
    ap.add_argument("--warm-repeats", type=int, default=1, metavar="N",
                    help="warm runs (medians printed; default 1)")
    ap.add_argument("--root", type=Path, metavar="OTHER",
                    help="another checkout: its cold and warm runs too, warm ones alternating")
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    return ap.parse_args(own), extra


def main(argv=None) -> int:
    args, extra = parse(sys.argv[1:] if argv is None else list(argv))
    if args.worker:
        return worker(extra, args.worker)
    if args.warm_repeats < 1:
        raise SystemExit(f"--warm-repeats {args.warm_repeats}: expected 1 or more")
    if args.root is not None and not (args.root / "benchmarks" / Path(__file__).name).is_file():
        raise SystemExit(f"--root {args.root}: no benchmarks/{Path(__file__).name} there")
    figures = {}
    with tempfile.TemporaryDirectory(prefix="bench_first_iteration_") as tmp:
        work = Path(tmp)
        for i, (label, cache, more) in enumerate(RUNS):
            rec = run(work / f"cache-{cache}", [*extra, *more], work, f"run{i}")
            figures[label] = {"first_iteration_s": rec["first_iteration_s"],
                              "stages": summarise(rec)}
            print_run(label, figures[label]["stages"])
        if args.warm_repeats > 1 or args.root is not None:
            figures["warm runs"] = warm_runs(args, extra, work, figures["warm"])
    cold = figures["cold"]["first_iteration_s"]
    print("\nfirst iteration (s from the process start):")
    for label in (label for label, _, _ in RUNS):
        f = figures[label]
        print(f"  {label:24} {f['first_iteration_s']:7.2f}   ratio to cold"
              f" {f['first_iteration_s'] / cold:6.3f}")
    if "warm runs" in figures:
        print_warm(figures["warm runs"])
    if args.out:
        from ladrc_jax.io import atomic_write

        atomic_write(args.out, lambda f: json.dump(figures, f, indent=1))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
