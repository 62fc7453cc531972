"""Benchmark of `ladrc-jax tune`: time to the first iteration (cold and warm compilation
cache), wall time of the default run, iterations per second, one start vs N batched starts,
and the final objective against another checkout's, ratios in one run.

    python benchmarks/bench_tune.py                       # cold / warm / default / starts
    python benchmarks/bench_tune.py --root ../other       # + the same runs of another tree
    python benchmarks/bench_tune.py --compare             # + seeds 1, 2 and tuned PID
    python benchmarks/bench_tune.py --iterations 20 --starts 8   # a short check
    python benchmarks/bench_tune.py --starts 0 --resident 3      # + 3 calls in one process
    python benchmarks/bench_tune.py --starts 0 --levels 50 40    # other phase-margin limits
    python benchmarks/bench_tune.py --starts 0 --seeds 1 2       # other noise seeds
    python benchmarks/bench_tune.py --starts 0 --lrs 0.03 0.1    # other learning rates
    python benchmarks/bench_tune.py --starts 0 --armatures 0.012,0.006   # other arms

The batched run (the default command with ``--starts N``, its search baseline included) goes
twice on the devices ``tune`` picks (one per core that divides N) and twice with
``--devices 1``, the second of each warm; its wall time is compared with the warm default
run's.

Each run is a fresh `ladrc-jax tune` process (compilation included, as a user sees it), in
float32, with its report.json read back. "first it" is the time from the process start to
the first progress line of iteration 1 (stderr is not a terminal, so the progress display
prints it), "cold" with ``LADRC_JAX_CACHE`` pointed at an empty directory, "warm" with the
same directory again. The default run is the warm one. "one process, call k" are the
default command run ``--resident K`` times (default 2) in one Python process
(``ladrc_jax.cli.main`` called once per output directory, warm cache), the first call timed
from the process start, every later one from its call: what a notebook or a script that
runs the command line's entry point again sees. "--min-phase-margin L" rows (``--levels``,
default 50) are the default command with another limit, each its own process after the warm
run, whose cache holds the programs of the default limit (45 deg) only: what trying another
limit costs (the limits are arguments of the programs, not constants; with ``--root``, the
other tree's runs of the same limits too). "--seed S" rows (``--seeds``, default 1) and
"--lr L" rows (``--lrs``, default 0.03) and "--armature J1 J2" rows (``--armatures``,
default 0.012,0.006) likewise: another seed's noise keys, another step size, another arm
after the warm run (the scenario set, the optimiser's lr and the arm are arguments of the
programs too). Columns: wall time, time to the first iteration, fit time, iterations/s,
objective and held-out drops, random search's best at the same rollout budget, rollouts,
and how many the tuner needed to match the baseline.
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
from pathlib import Path

_FIRST = re.compile(r"iterating 1/\d+")
_CALL = "bench_tune: next call"  # the resident worker's line on stderr before each call


def _env(cache: Path, root: Path | None) -> dict:
    """The environment of a benchmarked `tune` process: float32, ``cache`` as the command's
    cache directory, the default settings (no LADRC_JAX_QUICK), the package from ``root``."""
    env = {**os.environ, "JAX_ENABLE_X64": "0", "LADRC_JAX_CACHE": str(cache)}
    env.pop("LADRC_JAX_QUICK", None)
    if root is not None:
        env["PYTHONPATH"] = str(Path(root).resolve())
    return env


def run_tune(
    out: Path, *extra: str, cache: Path, root: Path | None = None
) -> tuple[dict, float, float]:
    """(report, wall s, s to the first iteration) of one `ladrc-jax tune` process; with
    ``root``, the package is imported from that checkout."""
    cmd = [sys.executable, "-m", "ladrc_jax.cli", "tune", "--out", str(out), *extra]
    env = _env(cache, root)
    t0 = time.perf_counter()
    first = float("nan")
    with subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, cwd=root
    ) as p:
        for line in p.stderr:
            if first != first and _FIRST.search(line):
                first = time.perf_counter() - t0
        rc = p.wait()
    wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {rc}")
    return json.loads((out / "report.json").read_text()), wall, first


def run_resident(outs: list[Path], *extra: str, cache: Path,
                 root: Path | None = None) -> list[tuple[dict, float, float]]:
    """(report, wall s, s to the first iteration) of each `ladrc-jax tune` call made in one
    process (``ladrc_jax.cli.main`` once per directory of ``outs``): the first call's times
    from the process start, each later one's from the start of its call."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--resident-worker",
           *map(str, outs), "--", *extra]
    env = _env(cache, root)
    starts, firsts = [time.perf_counter()], []
    with subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, cwd=root
    ) as p:
        for line in p.stderr:
            if line.startswith(_CALL):
                if firsts:  # the first call is timed from the process start
                    starts.append(time.perf_counter())
                firsts.append(float("nan"))
            elif firsts and firsts[-1] != firsts[-1] and _FIRST.search(line):
                firsts[-1] = time.perf_counter() - starts[-1]
        rc = p.wait()
    ends = starts[1:] + [time.perf_counter()]
    if rc != 0 or len(firsts) != len(outs):
        raise SystemExit(f"{' '.join(cmd)} exited {rc}")
    return [(json.loads((out / "report.json").read_text()), end - start, first)
            for out, start, end, first in zip(outs, starts, ends, firsts, strict=True)]


def resident_worker(argv: list[str]) -> int:
    """``--resident-worker DIR... -- ARGS``: ``ladrc-jax tune --out DIR ARGS`` for each DIR
    in this one process, a line ``_CALL`` on stderr before each call."""
    sep = argv.index("--")
    from ladrc_jax.cli import main as cli_main

    for out in argv[:sep]:
        print(_CALL, file=sys.stderr, flush=True)
        rc = cli_main(["tune", "--out", out, *argv[sep + 1:]])
        if rc:
            return rc
    return 0


def _row(label: str, r: dict, wall: float, first: float) -> str:
    b = r["baseline"] or {}
    match = r["rollouts_to_match_baseline"]
    return (
        f"{label:<31}{wall:>8.1f}{first:>9.1f}{r['fit_time_s']:>8.1f}"
        f"{r['iterations_per_s']:>7.2f}{r['final']['objective']:>10.5g}"
        f"{r['objective_drop']:>8.1%}{r['heldout']['drop']:>9.1%}"
        f"{b.get('best_objective', float('nan')):>10.4g}{r['rollouts']:>9.0f}"
        f"{'-' if match is None else format(match, '.0f'):>9}"
    )


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--resident-worker"]:
        return resident_worker(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=None,
                    help="iterations of every run (default: each tree's own default)")
    ap.add_argument("--starts", type=int, default=32, help="N of the batched run (0: skip)")
    ap.add_argument(
        "--root",
        type=Path,
        default=None,
        help="another checkout: its default run too, for the objective ratio",
    )
    ap.add_argument("--compare", action="store_true", help="also seeds 1 and 2, tuned PID")
    ap.add_argument("--resident", type=int, default=2, metavar="K",
                    help="calls of the default command in one process (0: skip; default 2)")
    ap.add_argument("--seeds", type=int, nargs="*", default=[1], metavar="S",
                    help="--seed S runs after the warm run (default 1; none: skip)")
    ap.add_argument("--lrs", type=float, nargs="*", default=[0.03], metavar="L",
                    help="--lr L runs after the warm run (default 0.03; none: skip)")
    ap.add_argument("--armatures", nargs="*", default=["0.012,0.006"], metavar="J1,J2",
                    help="--armature J1 J2 runs after the warm run (default 0.012,0.006)")
    ap.add_argument("--levels", type=float, nargs="*", default=[50.0], metavar="DEG",
                    help="other --min-phase-margin limits, each run after the warm one"
                    " (none: skip; default 50)")
    args = ap.parse_args(argv)
    print(f"cpu cores: {os.cpu_count()}, JAX float32, iterations:"
          f" {args.iterations or 'each tree default'}")
    head = (
        f"{'run':<31}{'wall s':>8}{'first it':>9}{'fit s':>8}{'it/s':>7}{'J final':>10}"
        f"{'drop':>8}{'heldout':>9}{'random':>10}{'rollouts':>9}{'match':>9}"
    )
    print(head)
    print("-" * len(head))
    it = [] if args.iterations is None else ["--iterations", str(args.iterations)]
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)

        def one(label, *extra, cache="cache", root=None):
            r, wall, first = run_tune(
                tmp / f"run{len(res)}", *it, *extra, cache=tmp / cache, root=root
            )
            res[label] = (r, wall, first)
            print(_row(label, r, wall, first), flush=True)
            return r, wall, first

        after = [(what, flag, [f"{v:g}"]) for what, flag, vs in (
            ("limit", "--min-phase-margin", args.levels), ("seed", "--seed", args.seeds),
            ("step size", "--lr", args.lrs)) for v in vs]
        after += [("arm", "--armature", a.split(",")) for a in args.armatures]
        if args.root is not None:
            one("other: cold", cache="other", root=args.root)
            one("other: warm (default)", cache="other", root=args.root)
            for _, flag, v in after:
                one(f"other: {flag} {' '.join(v)}", flag, *v, cache="other", root=args.root)
        one("cold")
        one("warm (default)")
        for _, flag, v in after:
            one(f"{flag} {' '.join(v)}", flag, *v)
        if args.resident:
            outs = [tmp / f"resident{k}" for k in range(args.resident)]
            for k, (r, wall, first) in enumerate(run_resident(outs, *it, cache=tmp / "cache")):
                res[f"one process, call {k + 1}"] = (r, wall, first)
                print(_row(f"one process, call {k + 1}", r, wall, first), flush=True)
        if args.starts:
            n = str(args.starts)
            one(f"--starts {n}", "--starts", n)
            one(f"--starts {n}, again", "--starts", n)
            one(f"--starts {n} --devices 1", "--starts", n, "--devices", "1")
            one("  again", "--starts", n, "--devices", "1")
        if args.compare:
            for label, extra in [
                ("seed 1", ["--seed", "1"]),
                ("seed 2", ["--seed", "2"]),
                ("pid seed 0", ["--controller", "pid"]),
            ]:
                one(label, *extra)
    _, w, _ = res["warm (default)"]
    c = res["cold"]
    print(
        f"\ntime to the first iteration: cold {c[2]:.1f} s, warm"
        f" {res['warm (default)'][2]:.1f} s; default tune {w:.1f} s wall"
    )
    for what, flag, v in after:
        v = " ".join(v)
        r, wl, fl = res[f"{flag} {v}"]
        line = (f"another {what}, {flag} {v} after the warm run: wall {wl:.1f} s ="
                f" {wl / w:.2f} x the warm default run's, first iteration {fl:.1f} s")
        if args.root is not None:
            _, wo, fo = res[f"other: {flag} {v}"]
            line += f"; other tree {wo:.1f} s, first iteration {fo:.1f} s ({wo / wl:.2f} x)"
        print(line)
    if args.resident > 1:
        later = [res[f"one process, call {k}"] for k in range(2, args.resident + 1)]
        same = all(r["final"] == res["warm (default)"][0]["final"] for r, _, _ in later)
        print(
            "in one process: the first call's first iteration"
            f" {res['one process, call 1'][2]:.2f} s from the process start, later calls'"
            f" {', '.join(f'{f:.2f}' for _, _, f in later)} s from their call (wall"
            f" {', '.join(f'{w:.1f}' for _, w, _ in later)} s); final gains and objective"
            f" {'the same as' if same else 'NOT the same as'} the warm default run's"
        )
    if args.starts:
        r1, w1, _ = res["warm (default)"]
        for label in (f"--starts {args.starts}, again", "  again"):
            rs, ws, _ = res[label]
            s = rs["starts"]
            print(
                f"{s['devices']} device(s), --starts {args.starts}: wall {ws:.1f} s ="
                f" {ws / w1:.2f} x one start's ({w1:.1f} s), fit"
                f" {rs['fit_time_s']:.1f} s = {rs['fit_time_s'] / r1['fit_time_s']:.2f} x"
                f" ({r1['fit_time_s']:.1f} s); best {s['best_objective']:.5g} (start"
                f" {s['best_start']}), default start {s['default_objective']:.5g}, median"
                f" {s['median_objective']:.5g}, worst {s['worst_objective']:.5g};"
                f" {s['in_best_basin']}/{s['n']} in the best basin, the default start"
                f" {'is in it' if s['default_in_best_basin'] else 'is not in it'}"
            )
    if args.root is not None:
        other, this = res["other: warm (default)"][0], res["warm (default)"][0]
        ro, rt = other["final"]["objective"], this["final"]["objective"]
        mo, mt = (r["history"]["objective"][-1] for r in (other, this))
        print(
            f"final objective (no barrier): this tree {rt:.6g}, other {ro:.6g} (ratio"
            f" {rt / ro:.4f}); minimised (with the barrier): {mt:.6g} vs {mo:.6g} (ratio"
            f" {mt / mo:.4f}); {this['iterations']} vs {other['iterations']} iterations;"
            f" default wall {w:.1f} s vs {res['other: warm (default)'][1]:.1f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
