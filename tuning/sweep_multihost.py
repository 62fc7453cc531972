"""Check the multi-process path of ``tuning.sweep`` on one machine.

``python -m tuning.sweep_multihost --processes 2`` starts N processes on 127.0.0.1, each with
one CPU device, joined by ``jax.distributed.initialize``; they run the same small sweep
(``AXES``) sharded over the N devices, and process 0 writes the result. A one-process run of
the same sweep follows, and the command exits 0 when every field of the two results is
bit-identical (1 otherwise). ``--worker`` runs one process of it (used by the launcher).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["AXES", "run_sweep", "launch", "identical", "main"]

AXES = ["wc=10:40:2", "wo=200:400:2"]
PLAN = {"approach_time": 0.2, "segment_time": 0.05}


def run_sweep(process_id: int, processes: int, port: int, out: Path) -> None:
    """One process of the sweep (jax initialised here); process 0 writes ``out`` (.npz)."""
    import jax

    if processes > 1:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(
            coordinator_address=f"127.0.0.1:{port}", num_processes=processes, process_id=process_id
        )
    import ladrc_jax as lj
    from tuning.sweep import sweep

    res = sweep(AXES, plan=lj.OctagonPlan(**PLAN), jacobian_samples=0, chunk_size=2, progress=False)
    if jax.process_index() == 0:
        np.savez(out, **{k: np.asarray(v) for k, v in res.data.items()})


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def launch(processes: int, out: Path, timeout_s: float = 300.0) -> None:
    """Start ``processes`` worker processes of the sweep and wait for them."""
    port = _free_port()
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = " ".join(
        f
        for f in env.get("XLA_FLAGS", "").split()
        if "xla_force_host_platform_device_count" not in f
    )
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tuning.sweep_multihost",
                "--worker",
                str(i),
                "--processes",
                str(processes),
                "--port",
                str(port),
                "--out",
                str(out),
            ],
            env=env,
        )
        for i in range(processes)
    ]
    codes = [p.wait(timeout=timeout_s) for p in procs]
    if any(codes):
        raise RuntimeError(f"sweep worker exit codes {codes}")


def identical(a: Path, b: Path) -> bool:
    """Every array of the two .npz files bit-identical (same keys, shapes, dtypes, bytes)."""
    with np.load(a) as x, np.load(b) as y:
        return sorted(x) == sorted(y) and all(
            x[k].dtype == y[k].dtype
            and x[k].shape == y[k].shape
            and x[k].tobytes() == y[k].tobytes()
            for k in x
        )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tuning.sweep_multihost", description=__doc__)
    p.add_argument("--processes", type=int, default=2, help="processes (default: 2)")
    p.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.processes < 1:
        p.error(f"argument --processes: {args.processes} is out of range; allowed >= 1")
    if args.worker is not None:
        run_sweep(args.worker, args.processes, args.port, args.out)
        return 0
    with tempfile.TemporaryDirectory() as d:
        many, one = Path(d) / "many.npz", Path(d) / "one.npz"
        launch(args.processes, many)
        launch(1, one)
        same = identical(many, one)
    print(f"{args.processes} processes vs 1: {'bit-identical' if same else 'DIFFERENT'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
