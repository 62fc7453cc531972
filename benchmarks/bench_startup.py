"""Benchmark of process start-up: what a fresh Python process pays before any work, which
every `ladrc-jax` command, test subprocess and notebook kernel pays again.

    python benchmarks/bench_startup.py                          # this environment
    python benchmarks/bench_startup.py --also /tmp/mld070       # + with packages from a dir

Each figure is the best of ``--repeat`` fresh processes (wall time from launch to exit):
the bare interpreter (the baseline every ratio is against), ``import numpy``, ``import
ml_dtypes``, ``import jax``, ``import ladrc_jax.cli`` and ``ladrc-jax tune --help``. With
``--also DIR`` the same rows are measured a second time with DIR first on ``sys.path``
(e.g. ``pip install --no-deps --target /tmp/mld070 ml_dtypes==0.7.0``, or another checkout
of this repository), side by side. The processes run in DIR, or in the temporary directory
without ``--also``: ``python -c`` puts its working directory first on ``sys.path``, so a
checkout there would shadow DIR.
Time to the first tuning iteration is in ``bench_tune.py``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

ROWS = {
    "python (baseline)": "pass",
    "import numpy": "import numpy",
    "import ml_dtypes": "import ml_dtypes; print(ml_dtypes.__version__)",
    "import jax": "import jax, jax.numpy",
    "import ladrc_jax.cli": "import ladrc_jax.cli",
    "ladrc-jax tune --help": "import sys; from ladrc_jax.cli import main; sys.argv[1:] ="
                             " ['tune', '--help']; main()",
}


def best_of(code: str, repeat: int, path: str | None) -> tuple[float, str]:
    """(best wall s of ``repeat`` processes running ``code``, the last one's stdout)."""
    env = dict(os.environ)
    if path:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [path, env.get("PYTHONPATH")]))
    best, out = float("inf"), ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, check=True, cwd=path or tempfile.gettempdir())
        best = min(best, time.perf_counter() - t0)
        out = p.stdout
    return best, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="processes per row (default 5)")
    ap.add_argument("--also", metavar="DIR", help="measure again with DIR first on sys.path")
    args = ap.parse_args(argv)
    setups = {"this environment": None, **({f"with {args.also}": args.also} if args.also
                                            else {})}
    results = {}
    for label, path in setups.items():
        results[label] = {row: best_of(code, args.repeat, path) for row, code in ROWS.items()}
    head = "".join(f" | {label:>26}" for label in setups)
    print(f"{'best of ' + str(args.repeat) + ', s (x baseline)':<28}{head}")
    for row in ROWS:
        cells = ""
        for label in setups:
            s, out = results[label][row]
            base = results[label]["python (baseline)"][0]
            version = f" [{out.strip()}]" if row == "import ml_dtypes" else ""
            cells += f" | {f'{s:.3f} ({s / base:.0f}x){version}':>26}"
        print(f"{row:<28}{cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
