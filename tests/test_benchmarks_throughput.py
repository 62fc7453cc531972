"""The measuring pieces of benchmarks/bench_throughput.py: the loop-body counts it reports and
the forward-mode variant it builds by hand give what they claim (the benchmark compares every
gradient variant with reverse mode itself, in its ``max diff`` column)."""

import importlib.util
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_throughput.py"
_spec = importlib.util.spec_from_file_location("ladrc_benchmark_throughput", _PATH)
bt = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = bt
_spec.loader.exec_module(bt)


def test_loop_body_counts_finds_each_while_loop():
    def two_loops(x):
        a = jax.lax.scan(lambda c, _: (jnp.sin(c) * c + 1.0, None), x, None, length=7)[0]
        return jax.lax.fori_loop(0, 5, lambda i, c: jnp.cos(c) - c, a)

    hlo = jax.jit(two_loops).lower(jnp.ones(64)).compile().as_text()
    counts = bt.loop_body_counts(hlo)
    assert counts["while_loops"] == hlo.count(" while(") == 2
    assert len(counts["fusions_per_loop"]) == 2 and counts["fusions"] >= 1
    assert bt.loop_body_counts(jax.jit(jnp.sin).lower(1.0).compile().as_text())["fusions"] == 0


def test_tangents_outer_is_the_gradient():
    ref = jnp.arange(6.0).reshape(3, 2) + 1.0

    def f(theta, r):  # gradient 3 theta^2 r + cos(theta), by hand
        return jnp.sum(theta**3 * r) + jnp.sum(jnp.sin(theta))

    theta = jnp.linspace(-1.0, 2.0, 4 * 6).reshape(4, 3, 2)
    got = bt.tangents_outer(f)(theta, ref)
    np.testing.assert_allclose(got, 3 * theta**2 * ref + jnp.cos(theta), rtol=1e-12)


def test_elementwise_reference_counts_the_flops_xla_counts():
    """Independent chains: XLA's count of the step is 2 flops per multiply-add and element
    (the benchmark's rate uses XLA's count, as for the rollouts); coupled chains compute
    what the recurrence says."""
    step = bt.elementwise_step(3, 2, False)
    c = tuple(jnp.full(16, 1.0 + i, jnp.float32) for i in range(3))
    compiled = jax.jit(lambda *c: step(c, None)[0]).lower(*c).compile()
    assert bt.cost(compiled)["flops"] == 2 * 2 * 3 * 16
    out, _ = bt.elementwise_step(2, 1, True)((1.0, 2.0), None)
    assert out == (2.0 * 0.999 + 0.001, (2.0 * 0.999 + 0.001) * 0.999 + 0.001)


def test_kernel_by_kernel_sets_the_loop_threshold_to_zero(monkeypatch):
    option = "xla_cpu_small_while_loop_byte_threshold"
    for before, after in [
        ("", f"--xla_backend_extra_options={option}=0"),
        (f"--a=1 --xla_backend_extra_options=x=2,{option}=99 --b",
         f"--a=1 --xla_backend_extra_options=x=2,{option}=0 --b"),
        ("--a --xla_backend_extra_options=x=2", f"--a --xla_backend_extra_options=x=2,{option}=0"),
    ]:
        monkeypatch.setenv("XLA_FLAGS", before)
        assert bt.kernel_by_kernel() == after


def test_fusion_ops_reads_the_called_computation():
    def f(x, y):
        return jnp.concatenate([x / y + 1.0, x * y])

    hlo = jax.jit(f).lower(jnp.ones(8), jnp.ones(8)).compile().as_text()
    name = re.findall(r"%([\w.\-]+) = \S+ fusion\(", hlo)[0]
    ops = bt.fusion_ops(hlo, name)
    assert ops["divide"] == 1 and ops["concatenate"] == 1 and ops["arithmetic"] == 3
