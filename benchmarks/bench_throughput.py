"""Throughput and gradient cost of vmapped rollouts against the machine's measured peak.

    python benchmarks/bench_throughput.py                      # about 110 s on 2 cores
    python benchmarks/bench_throughput.py --out /tmp/tp.json   # also write the figures
    python benchmarks/bench_throughput.py --devices 2          # and 2 host devices (+20 s)
    python benchmarks/bench_throughput.py --variants all       # every gradient variant

In one run, on one JAX CPU device:

1. **Peak**: the float32 GFLOP/s of a large jitted matmul (2 n^3 flops), wall clock (all the
   cores XLA uses) and per core (flops per CPU second of the process).
2. **Rollouts**: ``rollout_loss`` vmapped over N = 1, 64, 256, 1024, 4096 gain sets (the default
   octagon, 9501 steps at 1 ms, Table 1 LADRC, ZOH observer, RK4 plant). The flops of one
   lane-step are XLA's cost analysis of the vmapped guarded step (``cost_analysis()`` of the
   compiled step at batch N, divided by N; the rollout program's own analysis counts its loop
   body once, not n times); achieved GFLOP/s = flops x N x n / time, against the wall peak
   and against the per-core peak with CPU time (the rollout loop runs on one thread). Also
   the fusions, copies and transposes in the compiled loop body and the bytes the step
   accesses. At N = 1024 the batch is also run as two halves from two threads on the same
   device. Batches of 2048 or more are run again in a second process whose loss sums each
   step's squared error with ``jnp.sum`` instead of ``ladrc_jax.sums.unrolled_sum`` (a
   reduction, which XLA:CPU gives to YNNPACK at that size: the loop is then not one
   function), the baseline of the additions, and printed side by side.
3. **Elementwise reference**: a compiled loop of plain float32 multiply-adds over 1024 lanes
   (4 chains, 8 rounds per step; independent chains, then each reading the one before),
   its GFLOP per CPU second against the per-core peak: what one thread reaches on fused
   elementwise code, the ceiling the rollouts' rate is read against.
4. **Kernels**: each fusion's share of the rollout step's kernel time (N = 1024, 201 steps),
   from a ``jax.profiler`` trace of the loop run kernel by kernel (XLA:CPU's small-loop
   threshold at 0 in that process, so each kernel shows; dispatching adds to the small
   ones), with each fusion's arithmetic operations, divides and concatenates from the HLO.
5. **Gradients** at N = 256 (1001 steps; the 6 LADRC gains wc, wo, b0 of both joints): time
   of each gradient variant over the time of the vmapped forward pass, by wall clock and by
   CPU time (CPU time is the steadier figure on a shared machine), and each gradient's
   largest difference from the first reverse-mode one. By default the library's paths:
   ``reverse_remat_step`` (every step under ``jax.checkpoint``, tuning.fit's reverse mode;
   the RK4 plant step's derivative from its hand-written adjoint, ``ladrc_jax.rk4_adjoint``),
   ``reverse_remat_step_autodiff`` (the same with JAX's own derivative of the plant step: the
   baseline of that adjoint), ``forward_jacfwd`` (``jax.jacfwd`` vmapped over N, tuning.fit's
   forward mode) and
   ``forward_tangents_outer`` (``jax.jvp`` of the N-vmapped loss with a batch of 6 tangents,
   the tangent axis outside N). ``--variants all`` adds ``reverse`` (``jax.grad``, every
   step's residuals stored), ``reverse_segments`` (``rollout_loss``'s checkpointed segments
   of sqrt(n) steps), the same with a plant step that integrates per-joint arrays (no slices
   or stacks in the RK4 stages, ``per_joint``) and ``reverse`` with each step a
   ``jax.custom_vjp`` whose backward pass recomputes the step's VJP (``custom_vjp``).

Times are the best of a few calls after compilation. Prints one table; ``--out`` writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # benchmarks/run.py: the references and gain batches
RESULT_TAG = "THROUGHPUT-RESULT "
DT = 1e-3
LARGE = 2048  # batches from this size on are also run with the loss as a reduction (baseline)


def timed(fn, *args, repeat: int = 3):
    """(best wall s, best process CPU s) of ``fn(*args)`` after one warm-up call."""
    import jax

    jax.block_until_ready(fn(*args))
    wall, cpu = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        jax.block_until_ready(fn(*args))
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def cost(compiled) -> dict:
    c = compiled.cost_analysis()
    return c[0] if isinstance(c, list) else c


def loop_body_counts(hlo: str) -> dict:
    """Fusions, copies and transposes in the body computations of the while loops of a
    compiled HLO module's text (per loop, in the order of the text, and their sums)."""
    per_loop = []
    for body in re.findall(r"while\(.*?body=%?([\w.\-]+)", hlo):
        m = re.search(r"^%?" + re.escape(body) + r" .*?\n}\n", hlo, re.S | re.M)
        text = m.group(0) if m else ""
        per_loop.append(
            {k: len(re.findall(rf"= \S+ {k}\(", text)) for k in ("fusion", "copy", "transpose")}
        )
    return {
        "while_loops": len(per_loop),
        "fusions_per_loop": [c["fusion"] for c in per_loop],
        "fusions": sum(c["fusion"] for c in per_loop),
        "copies": sum(c["copy"] for c in per_loop),
        "transposes": sum(c["transpose"] for c in per_loop),
    }


# --------------------------------------------------------------------------- the loop


def setting(n_steps: int):
    """(arm, Table 1 LADRC gains, nominal scenario, reference of ``n_steps`` samples)."""
    from run import reference

    import ladrc_jax as lj

    lad, _ = lj.paper_gains("simulation")
    return lj.ArmParams(), lad, lj.scenario("nominal"), reference(n_steps)


def gains_batch(n: int):
    """``n`` LADRC gain sets around Table 1 (``benchmarks/run.py``'s ``gain_batch``)."""
    from run import gain_batch

    return gain_batch(n)


def step_cost(n_lanes: int, n_steps: int) -> dict:
    """XLA's cost analysis of one guarded closed-loop step with the loss reducer, vmapped
    over ``n_lanes`` gain sets (per lane), and the compiled step's fusion count."""
    import jax

    import ladrc_jax as lj
    from ladrc_jax.loop import LoopCarry, _guarded
    from ladrc_jax.rollout import loss_reducer

    arm, _, scen, ref = setting(n_steps)
    arm = lj.as_arrays(arm)
    xs = lj.step_inputs(ref, scen)
    inp = jax.tree_util.tree_map(lambda a: a[1], xs)
    reducer = loss_reducer(n_steps, ref.x.dtype)

    def setup(g):
        init, _ = lj.closed_loop(arm, g, scen, dt=DT)
        params, plant, ctrl = init(ref.q[0], xs.noise[0])
        carry = LoopCarry(plant, ctrl, jax.numpy.array(False), jax.numpy.array(-1))
        return params, (carry, reducer.init(carry))

    def one(g, params, state, inp):
        _, step = lj.closed_loop(arm, g, scen, dt=DT)
        threshold = lj.LoopOptions().diverge_threshold
        return _guarded(arm, step, params, reducer.update, threshold)(state, inp)

    g = gains_batch(n_lanes)
    params, state = jax.vmap(setup)(g)
    compiled = jax.jit(jax.vmap(one, (0, 0, 0, None))).lower(g, params, state, inp).compile()
    c = cost(compiled)
    fusions = len(re.findall(r"= \S+ fusion\(", compiled.as_text()))
    return {
        "flops_per_lane_step": c["flops"] / n_lanes,
        "bytes_per_lane_step": c["bytes accessed"] / n_lanes,
        "step_fusions": fusions,
    }


def vmapped_loss(arm, scen, segment=None, checkpoint=False, remat=False, adjoint=None):
    """gains -> rollout loss, for one lane (``jax.vmap`` it)."""
    import ladrc_jax as lj
    from ladrc_jax.rollout import loss_reducer

    def loss(g, ref):
        if remat:
            reducer = loss_reducer(ref.t.shape[0], ref.x.dtype)
            return lj.run_loop(arm, g, ref, scen, reducer, dt=DT, remat=True, adjoint=adjoint)
        return lj.rollout_loss(arm, g, ref, scen, dt=DT, checkpoint=checkpoint, segment=segment)

    return loss


# --------------------------------------------------------------------------- sections


def sec_peak(size: int = 2048) -> dict:
    import jax
    import jax.numpy as jnp

    a = jnp.asarray(jax.random.normal(jax.random.PRNGKey(0), (size, size)), jnp.float32)
    fn = jax.jit(lambda a, b: a @ b)
    wall, cpu = timed(fn, a, a, repeat=5)
    flops = 2.0 * size**3
    out = {
        "matmul_size": size,
        "gflops_wall": flops / wall / 1e9,
        "gflops_per_cpu_second": flops / cpu / 1e9,
    }
    print(
        f"peak: {size}x{size} float32 matmul {out['gflops_wall']:.0f} GFLOP/s wall,"
        f" {out['gflops_per_cpu_second']:.0f} GFLOP per CPU second (one core)",
        flush=True,
    )
    return out


def elementwise_step(chains: int, rounds: int, coupled: bool):
    """One step of the elementwise reference loop: ``rounds`` multiply-adds on each of
    ``chains`` arrays (2 flops per element each), independent chains or, ``coupled``, each
    round's chain reading the one before it (a serial dependency, as in an integrator)."""

    def step(c, _):
        c = list(c)
        for _ in range(rounds):
            for i in range(chains):
                src = c[i - 1] if coupled else c[i]
                c[i] = src * 0.999 + 0.001
        return tuple(c), None

    return step


def sec_elementwise(peak: dict, n_lanes: int = 1024, n_steps: int = 50001,
                    chains: int = 4, rounds: int = 8) -> dict:
    """GFLOP/s of a compiled loop of plain multiply-adds over ``n_lanes`` float32 lanes: what
    one thread reaches on elementwise code that XLA fuses into a few kernels per step (their
    number is reported), against which the rollout's rate is read."""
    import jax
    import jax.numpy as jnp

    out = {"n_lanes": n_lanes, "n_steps": n_steps, "chains": chains, "rounds": rounds}
    for coupled in (False, True):
        step = elementwise_step(chains, rounds, coupled)
        fn = jax.jit(lambda *c, step=step: sum(jax.lax.scan(step, c, None, length=n_steps)[0]))
        c = tuple(jnp.full(n_lanes, 1.0 + i, jnp.float32) for i in range(chains))
        compiled = fn.lower(*c).compile()
        wall, cpu = timed(compiled, *c, repeat=5)
        # as for the rollouts: XLA's count of the compiled step (2 per multiply-add and lane
        # for independent chains; more when its fusions compute a value more than once)
        one = jax.jit(lambda *c, step=step: step(c, None)[0]).lower(*c).compile()
        flops = cost(one)["flops"] * n_steps
        key = "coupled" if coupled else "independent"
        out[key] = {"wall_s": wall, "cpu_s": cpu, "gflops_cpu": flops / cpu / 1e9,
                    "flops_per_lane_step": flops / n_steps / n_lanes,
                    "fraction_of_core_peak_cpu": flops / cpu / 1e9
                    / peak["gflops_per_cpu_second"],
                    "fusions": loop_body_counts(compiled.as_text())["fusions"]}
        print(
            f"elementwise reference, {key} multiply-adds, N={n_lanes}: {wall * 1e3:.1f} ms"
            f" ({cpu * 1e3:.1f} ms CPU), {out[key]['gflops_cpu']:.1f} GFLOP per CPU second ="
            f" {100 * out[key]['fraction_of_core_peak_cpu']:.1f} % of one core's matmul rate;"
            f" {out[key]['flops_per_lane_step']:.0f} flops per lane-step"
            f" ({2 * rounds * chains} multiply-add flops), loop body {out[key]['fusions']}"
            " fusions",
            flush=True,
        )
    return out


def sec_rollouts(sizes, n_steps: int, peak: dict, halves: bool = True) -> dict:
    import jax

    arm, _, scen, ref = setting(n_steps)
    one = vmapped_loss(arm, scen)
    fn = jax.jit(jax.vmap(one, (0, None)))
    out = {"n_steps": n_steps}
    for n in sizes:
        g = gains_batch(n)
        compiled = fn.lower(g, ref).compile()
        wall, cpu = timed(compiled, g, ref, repeat=3)
        sc = step_cost(n, n_steps)
        total = sc["flops_per_lane_step"] * n * n_steps
        res = {
            **sc,
            **loop_body_counts(compiled.as_text()),
            "wall_s": wall,
            "cpu_s": cpu,
            "lane_steps_per_s": n * n_steps / wall,
            "gflops_wall": total / wall / 1e9,
            "gflops_cpu": total / cpu / 1e9,
        }
        res["fraction_of_peak_wall"] = res["gflops_wall"] / peak["gflops_wall"]
        res["fraction_of_core_peak_cpu"] = res["gflops_cpu"] / peak["gflops_per_cpu_second"]
        out[f"N{n}"] = res
        print(
            f"rollouts N={n:5d}: {wall * 1e3:8.1f} ms ({cpu * 1e3:.1f} ms CPU),"
            f" {res['lane_steps_per_s'] / 1e6:6.2f} M lane-steps/s,"
            f" {res['gflops_wall']:6.2f} GFLOP/s = {100 * res['fraction_of_peak_wall']:.1f} %"
            f" of peak ({100 * res['fraction_of_core_peak_cpu']:.1f} % of one core by CPU"
            f" time); {sc['flops_per_lane_step']:.0f} flops and"
            f" {sc['bytes_per_lane_step']:.0f} B per lane-step; loop body"
            f" {res['fusions']} fusions, {res['copies']} copies,"
            f" {res['transposes']} transposes",
            flush=True,
        )
    if not halves:
        return out
    n = 1024 if 1024 in sizes else max(sizes)
    g = gains_batch(n)
    halves = [
        jax.tree_util.tree_map(lambda a, i=i: a[i * n // 2 : (i + 1) * n // 2], g) for i in range(2)
    ]
    half = jax.jit(jax.vmap(one, (0, None)))

    def two_threads():
        res = [None, None]

        def run(i):
            res[i] = jax.block_until_ready(half(halves[i], ref))

        ts = [threading.Thread(target=run, args=(i,)) for i in range(2)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        return res

    wall, cpu = timed(two_threads, repeat=3)
    total = out[f"N{n}"]["flops_per_lane_step"] * n * n_steps
    out[f"N{n}_two_threads"] = {
        "wall_s": wall,
        "cpu_s": cpu,
        "lane_steps_per_s": n * n_steps / wall,
        "gflops_wall": total / wall / 1e9,
        "fraction_of_peak_wall": total / wall / 1e9 / peak["gflops_wall"],
    }
    print(
        f"rollouts N={n} as 2 x {n // 2} from two threads, one device: {wall * 1e3:.1f} ms,"
        f" {total / wall / 1e9:.2f} GFLOP/s ="
        f" {100 * out[f'N{n}_two_threads']['fraction_of_peak_wall']:.1f} % of peak",
        flush=True,
    )
    return out


def theta_loss(loss, lad):
    """theta (3, 2) = (wc, wo, b0) -> loss(gains, ref)."""

    def f(theta, ref):
        return loss(lad._replace(wc=theta[0], wo=theta[1], b0=theta[2]), ref)

    return f


def tangents_outer(f):
    """Forward mode with a batch of tangents outside the lane axis: (N, 3, 2) theta ->
    (N, 3, 2) gradient from ``jax.jvp`` of the N-vmapped loss, vmapped over the 6 unit
    tangents (each applied to every lane)."""
    import jax
    import jax.numpy as jnp

    F = jax.vmap(f, (0, None))

    def grad(theta, ref):
        basis = jnp.eye(6, dtype=theta.dtype).reshape(6, 3, 2)

        def one(e):
            return jax.jvp(lambda t: F(t, ref), (theta,), (jnp.broadcast_to(e, theta.shape),))[1]

        d = jax.vmap(one)(basis)  # (6, N)
        return jnp.moveaxis(d, 0, -1).reshape(theta.shape)

    return grad


def per_joint_closed_loop():
    """``ladrc_jax.loop.closed_loop`` with the plant integrated on per-joint arrays: the
    angles and velocities are split once per step, the four RK4 stages compute each joint's
    acceleration from scalars per lane, and the result is stacked once."""
    import jax.numpy as jnp

    from ladrc_jax import loop
    from ladrc_jax.dynamics import _joint_accelerations

    original = loop.closed_loop

    def closed_loop(arm, gains, s, *, dt, options=loop.LoopOptions(), adjoint=False):
        init, _ = original(arm, gains, s, dt=dt, options=options)
        controller = loop.make_controller(gains, dt, options.eso)
        coef = loop.arm_coefficients(loop.plant_arm(arm, s))
        sense, act = loop.sc.sensor(s), loop.sc.actuator(s)
        visc, coul, inv_vel = s.viscous, s.coulomb, 1.0 / s.friction_vel

        def step(params, plant, ctrl, inp):
            y = sense(plant.q, inp.noise)
            ctrl_new, u, z = controller.step(params, ctrl, y, (inp.q_r, inp.qd_r, inp.qdd_r), act)
            d = loop.sc.disturbance(s, inp.t)
            tau = u + d

            def accel(q, qd):
                f = [visc[j] * qd[j] + coul[j] * jnp.tanh(qd[j] * inv_vel) for j in (0, 1)]
                return _joint_accelerations(
                    coef, q[0], q[1], qd[0], qd[1], tau[..., 0] - f[0], tau[..., 1] - f[1]
                )

            q = (plant.q[..., 0], plant.q[..., 1])
            w = (plant.qd[..., 0], plant.qd[..., 1])
            h = dt
            k1 = (w, accel(q, w))

            def shift(x, a, k):
                return tuple(xi + a * ki for xi, ki in zip(x, k, strict=True))

            k2 = (shift(w, h / 2, k1[1]), accel(shift(q, h / 2, k1[0]), shift(w, h / 2, k1[1])))
            k3 = (shift(w, h / 2, k2[1]), accel(shift(q, h / 2, k2[0]), shift(w, h / 2, k2[1])))
            k4 = (shift(w, h, k3[1]), accel(shift(q, h, k3[0]), shift(w, h, k3[1])))

            def comb(x, i):
                return jnp.stack(
                    [
                        x[j] + h / 6 * (k1[i][j] + 2 * k2[i][j] + 2 * k3[i][j] + k4[i][j])
                        for j in (0, 1)
                    ],
                    axis=-1,
                )

            qdd = jnp.stack(k1[1], axis=-1)
            rec = loop.StepRecord(
                inp.k,
                inp.t,
                plant.q,
                plant.qd,
                y,
                u,
                d,
                z,
                qdd - gains.b0 * u,
                None,
                inp.x_r,
                inp.q_r,
                inp.qd_r,
                jnp.array(False),
            )
            return loop.PlantState(comb(q, 0), comb(w, 1)), ctrl_new, rec

        return init, step

    return closed_loop


def custom_vjp_run_loop():
    """``ladrc_jax.loop._guarded`` whose scan body is a ``jax.custom_vjp``: the forward pass
    keeps the body's inputs, the backward pass recomputes ``jax.vjp`` of the body (the
    values the body closes over become explicit arguments through its jaxpr)."""
    from functools import partial

    import jax

    from ladrc_jax import loop

    original = loop._guarded

    @partial(jax.custom_vjp, nondiff_argnums=(0,))
    def call(f, consts, carry, inp):
        return f(carry, inp, *consts)

    def fwd(f, consts, carry, inp):
        return f(carry, inp, *consts), (consts, carry, inp)

    def bwd(f, res, ct):
        consts, carry, inp = res
        g = jax.vjp(lambda c, x, k: f(c, x, *k), carry, inp, consts)[1](ct)
        return g[2], g[0], g[1]

    call.defvjp(fwd, bwd)

    def guarded(*args):
        body = original(*args)

        def step(carry, inp):
            closed = jax.make_jaxpr(body)(carry, inp)  # every closed-over value a constant
            tree = jax.tree_util.tree_structure(jax.eval_shape(body, carry, inp))

            def f(c, x, *consts):
                outs = jax.core.eval_jaxpr(closed.jaxpr, consts, *jax.tree_util.tree_leaves((c, x)))
                return jax.tree_util.tree_unflatten(tree, outs)

            return call(f, tuple(closed.consts), carry, inp)

        return step

    return guarded


LIBRARY_VARIANTS = (
    "forward_pass",
    "reverse_remat_step",
    "reverse_remat_step_autodiff",
    "forward_jacfwd",
    "forward_tangents_outer",
)


def sec_gradients(n_lanes: int, n_steps: int, patch=None, every: bool = False) -> dict:
    import jax

    from ladrc_jax import loop

    arm, lad, scen, ref = setting(n_steps)
    th = jax.numpy.stack([(g := gains_batch(n_lanes)).wc, g.wo, g.b0], axis=-2)
    plain = theta_loss(vmapped_loss(arm, scen), lad)
    variants = {
        "forward_pass": jax.vmap(plain, (0, None)),
        "reverse": jax.vmap(jax.grad(plain), (0, None)),
        "reverse_segments": jax.vmap(
            jax.grad(theta_loss(vmapped_loss(arm, scen, checkpoint=True), lad)), (0, None)
        ),
        "reverse_remat_step": jax.vmap(
            jax.grad(theta_loss(vmapped_loss(arm, scen, remat=True), lad)), (0, None)
        ),
        "reverse_remat_step_autodiff": jax.vmap(
            jax.grad(theta_loss(vmapped_loss(arm, scen, remat=True, adjoint=False), lad)),
            (0, None),
        ),
        "forward_jacfwd": jax.vmap(jax.jacfwd(plain), (0, None)),
        "forward_tangents_outer": tangents_outer(plain),
    }
    if patch is None and not every:
        variants = {k: variants[k] for k in LIBRARY_VARIANTS}
    if patch == "per_joint":
        loop.closed_loop = per_joint_closed_loop()
        variants = {
            k: variants[k] for k in ("forward_pass", "reverse_segments", "forward_tangents_outer")
        }
    if patch == "custom_vjp":
        loop._guarded = custom_vjp_run_loop()
        variants = {"forward_pass": variants["forward_pass"], "reverse": variants["reverse"]}
    out = {"n_lanes": n_lanes, "n_steps": n_steps, "patch": patch}
    for name, f in variants.items():
        t0 = time.perf_counter()
        compiled = jax.jit(f).lower(th, ref).compile()
        comp = time.perf_counter() - t0
        wall, cpu = timed(compiled, th, ref, repeat=5)  # the best of 5, as for the forward pass
        out[name] = {
            "wall_s": wall,
            "cpu_s": cpu,
            "compile_s": comp,
            **loop_body_counts(compiled.as_text()),
        }
        if name != "forward_pass":  # compared with the other variants' by the parent
            out[name]["gradient"] = (
                jax.numpy.asarray(compiled(th, ref)).reshape(n_lanes, 6).tolist()
            )
    base = out["forward_pass"]
    for name in variants:
        r = out[name]
        r["ratio_wall"], r["ratio_cpu"] = r["wall_s"] / base["wall_s"], r["cpu_s"] / base["cpu_s"]
    return out


def print_gradients(res: dict, label: str = "") -> None:
    for name, r in res.items():
        if isinstance(r, dict):
            print(
                f"gradient N={res['n_lanes']} {name + label:32s}: {r['wall_s'] * 1e3:8.1f} ms"
                f" ({r['cpu_s'] * 1e3:7.1f} ms CPU) = {r['ratio_wall']:5.2f}x forward wall,"
                f" {r['ratio_cpu']:5.2f}x CPU; loop body {r['fusions']} fusions,"
                f" {r['transposes']} transposes; compile {r['compile_s']:.1f} s",
                flush=True,
            )


# --------------------------------------------------------------------------- driver


def worker(args) -> dict:
    import ladrc_jax  # noqa: F401  (sets the XLA options before JAX starts)

    if args.worker == "gradients":
        res = sec_gradients(args.grad_lanes, args.grad_steps, args.patch, args.variants == "all")
        print_gradients(res, f" ({args.patch})" if args.patch else "")
        return res
    if args.worker == "kernels":
        return sec_kernels()
    if args.worker == "devices":
        return sec_devices(args.steps)
    if args.worker == "reduction":  # the large batches, the loss's sum a jnp.sum (before)
        from ladrc_jax import rollout

        rollout.unrolled_sum = jax_sum
        peak = sec_peak()
        sizes = [n for n in args.sizes if n >= LARGE]
        return {"peak": peak, "rollouts": sec_rollouts(sizes, args.steps, peak, halves=False)}
    peak = sec_peak()
    return {"peak": peak, "rollouts": sec_rollouts(args.sizes, args.steps, peak),
            "elementwise": sec_elementwise(peak)}


ARITHMETIC = ("add", "subtract", "multiply", "divide", "negate", "abs", "maximum", "minimum",
              "tanh", "exponential", "log", "sqrt", "rsqrt", "power", "sine", "cosine")


def fusion_ops(hlo: str, name: str) -> dict:
    """Arithmetic operations, ``divide`` and ``concatenate`` in the fused computation that
    the fusion ``name`` of a compiled HLO module's text calls."""
    m = re.search(rf"%{re.escape(name)} = [^\n]*calls=%?([\w.\-]+)", hlo)
    body = re.search(r"^%?" + re.escape(m.group(1)) + r" .*?\n}\n", hlo, re.S | re.M) if m else None
    ops = re.findall(r"= \S+ ([\w-]+)\(", body.group(0)) if body else []
    return {"arithmetic": sum(op in ARITHMETIC for op in ops), "divide": ops.count("divide"),
            "concatenate": ops.count("concatenate")}


def sec_kernels(n_lanes: int = 1024, n_steps: int = 201) -> dict:
    """Each loop kernel's share of the rollout step's kernel time: the loop run kernel by
    kernel (this process's ``XLA_FLAGS`` keep XLA:CPU from compiling it into one function)
    under ``jax.profiler``, the time of each fusion summed over the steps from the trace."""
    import glob
    import gzip
    import tempfile

    import jax

    arm, _, scen, ref = setting(n_steps)
    g = gains_batch(n_lanes)
    compiled = jax.jit(jax.vmap(vmapped_loss(arm, scen), (0, None))).lower(g, ref).compile()
    hlo = compiled.as_text()
    jax.block_until_ready(compiled(g, ref))
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp, create_perfetto_trace=True)
        jax.block_until_ready(compiled(g, ref))
        jax.profiler.stop_trace()
        (path,) = glob.glob(f"{tmp}/**/*.trace.json.gz", recursive=True)
        events = json.load(gzip.open(path))["traceEvents"]
    fusions = set(re.findall(r"%([\w.\-]+) = \S+ fusion\(", hlo))
    per = {}
    for e in events:
        if e.get("ph") == "X" and e.get("name") in fusions:
            per[e["name"]] = per.get(e["name"], 0.0) + e.get("dur", 0) * 1e-6
    total = sum(per.values())
    rows = [{"fusion": k, "share": v / total, "us_per_step": v / n_steps * 1e6,
             **fusion_ops(hlo, k)} for k, v in sorted(per.items(), key=lambda kv: -kv[1])]
    print(f"kernels of the rollout step, N={n_lanes}, share of the kernel time (dispatched one"
          " by one and profiled, which slows each kernel: shares only)")
    for r in rows[:10]:
        print(f"  {r['fusion']:32} {100 * r['share']:5.1f} %  {r['arithmetic']:4d} arithmetic"
              f" ops ({r['divide']} divide, {r['concatenate']} concatenate)", flush=True)
    return {"n_lanes": n_lanes, "n_steps": n_steps, "kernel_s": total, "fusions": rows}


def sec_devices(n_steps: int) -> dict:
    """Vmapped rollouts of 1024 gain sets sharded over the host devices of this process."""
    import jax
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    arm, _, scen, ref = setting(n_steps)
    devs = jax.devices()
    shard = NamedSharding(Mesh(np.array(devs), ("points",)), PartitionSpec("points"))
    g = jax.device_put(gains_batch(1024), shard)
    fn = jax.jit(jax.vmap(vmapped_loss(arm, scen), (0, None)), out_shardings=shard)
    wall, cpu = timed(fn, g, ref, repeat=3)
    print(f"rollouts N=1024 sharded over {len(devs)} devices: {wall * 1e3:.1f} ms", flush=True)
    return {
        "devices": len(devs),
        "wall_s": wall,
        "cpu_s": cpu,
        "lane_steps_per_s": 1024 * n_steps / wall,
    }


def jax_sum(x, axis=-1):
    """``jnp.sum``: the reduction that ``unrolled_sum`` replaces (the baseline)."""
    import jax.numpy as jnp

    return jnp.sum(x, axis)


def print_large(results: dict) -> None:
    """The large batches' times with the loss's sum a reduction and as additions."""
    before = results.get("rollouts_reduction", {}).get("rollouts", {})
    rows = [k for k in before if isinstance(before[k], dict)]
    if not rows:
        return
    print("\n== large batches: the loss's per-step sum a jnp.sum (before) against additions")
    print(f"{'N':>6} {'jnp.sum ms':>11} {'fusions':>8} {'ours ms':>8} {'fusions':>8} {'ratio':>6}")
    for key in rows:
        b, a = before[key], results["rollouts"].get(key, {})
        if "wall_s" in a:
            print(
                f"{key[1:]:>6} {b['wall_s'] * 1e3:11.1f} {b['fusions']!s:>8}"
                f" {a['wall_s'] * 1e3:8.1f} {a['fusions']!s:>8} {b['wall_s'] / a['wall_s']:6.2f}"
            )


def summarise(results: dict) -> None:
    """Print the table; each gradient variant's CPU time over the library's forward pass and
    its largest difference from the gradient of ``reverse_remat_step`` (relative to the
    largest entry of each lane's gradient), replacing the gradients themselves."""
    import numpy as np

    print("\n== rollouts (one device)")
    print(
        f"{'N':>6} {'M lane-steps/s':>15} {'GFLOP/s':>8} {'% of peak':>10}"
        f" {'% core (CPU)':>13} {'flops/step':>11} {'B/step':>7} {'fusions':>8}"
    )
    peak = results.get("peak", {})
    for key, r in results.get("rollouts", {}).items():
        if isinstance(r, dict):
            print(
                f"{key[1:]:>6} {r['lane_steps_per_s'] / 1e6:15.2f} {r['gflops_wall']:8.2f}"
                f" {100 * r['fraction_of_peak_wall']:10.1f}"
                f" {100 * r.get('fraction_of_core_peak_cpu', np.nan):13.1f}"
                f" {r.get('flops_per_lane_step', np.nan):11.0f}"
                f" {r.get('bytes_per_lane_step', np.nan):7.0f} {r.get('fusions', '')!s:>8}"
            )
    print(
        f"peak: {peak.get('gflops_wall', np.nan):.0f} GFLOP/s wall,"
        f" {peak.get('gflops_per_cpu_second', np.nan):.0f} per CPU second"
    )
    for key, r in results.get("elementwise", {}).items():
        if isinstance(r, dict):
            print(f"elementwise reference ({key} multiply-adds, {r['fusions']} loop"
                  f" fusions): {r['gflops_cpu']:.1f} GFLOP per CPU second ="
                  f" {100 * r['fraction_of_core_peak_cpu']:.1f} % of one core")
    grads = results.get("gradients", {})
    base = grads.get("library", {}).get("forward_pass", {}).get("cpu_s")
    ref = grads.get("library", {}).get("reverse_remat_step", {}).get("gradient")
    ref = None if ref is None else np.asarray(ref)
    print(
        "\n== gradients, N = {} (time over the library's forward pass)".format(
            grads.get("library", {}).get("n_lanes")
        )
    )
    print(f"{'variant':36} {'x (CPU)':>8} {'x (wall)':>9} {'fusions/loop':>14} {'max diff':>9}")
    for group, res in grads.items():
        for name, r in res.items():
            if not isinstance(r, dict):
                continue
            g = r.pop("gradient", None)
            if g is not None and ref is not None:
                scale = np.max(np.abs(ref), axis=1, keepdims=True)
                r["max_rel_diff_to_reverse_remat_step"] = float(
                    np.max(np.abs(np.asarray(g) - ref) / scale)
                )
            if base:
                r["ratio_cpu_to_library_forward"] = r["cpu_s"] / base
            label = name if group == "library" else f"{name} ({group})"
            print(
                f"{label:36} {r.get('ratio_cpu_to_library_forward', np.nan):8.2f}"
                f" {r['ratio_wall']:9.2f} {str(r['fusions_per_loop']):>14}"
                f" {r.get('max_rel_diff_to_reverse_remat_step', 0.0):9.1e}"
            )


def kernel_by_kernel() -> str:
    """``XLA_FLAGS`` with XLA:CPU's small-loop threshold at 0: a while loop's kernels are
    dispatched one by one (and show in a profile) instead of running as one function."""
    flags = os.environ.get("XLA_FLAGS", "")
    option = "xla_cpu_small_while_loop_byte_threshold"
    if option in flags:
        return re.sub(rf"{option}=\d+", f"{option}=0", flags)
    extra = re.search(r"--xla_backend_extra_options=(\S*)", flags)
    if extra:
        return flags.replace(extra.group(0), f"{extra.group(0)},{option}=0")
    return f"{flags} --xla_backend_extra_options={option}=0".strip()


def spawn(args, worker_name: str, extra: list[str] = (), env_extra: dict | None = None):
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        worker_name,
        "--steps",
        str(args.steps),
        "--grad-steps",
        str(args.grad_steps),
        "--grad-lanes",
        str(args.grad_lanes),
        "--sizes",
        *map(str, args.sizes),
        *extra,
    ]
    env = {**os.environ, **(env_extra or {})}
    proc = __import__("subprocess").run(cmd, env=env, capture_output=True, text=True)
    for line in proc.stdout.splitlines():
        if not line.startswith(RESULT_TAG):
            print(line, flush=True)
    found = [ln for ln in proc.stdout.splitlines() if ln.startswith(RESULT_TAG)]
    if proc.returncode != 0 or not found:
        tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
        print(f"  {worker_name} failed (exit {proc.returncode}): {tail}", file=sys.stderr)
        return {"error": tail}
    return json.loads(found[-1][len(RESULT_TAG) :])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[2:]),
    )
    p.add_argument("--out", type=Path, help="write the figures as JSON to this file")
    p.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=[1, 64, 256, 1024, 4096],
        help="vmapped batch sizes N of the throughput section",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=9501,
        help="rollout steps of the throughput section (default 9501, the default octagon)",
    )
    p.add_argument(
        "--grad-steps",
        type=int,
        default=1001,
        help="rollout steps of the gradient section (default 1001)",
    )
    p.add_argument("--grad-lanes", type=int, default=256, help="N of the gradient section")
    p.add_argument(
        "--devices",
        type=int,
        choices=(1, 2),
        default=1,
        help="2: also shard the N=1024 rollouts over 2 host devices (subprocess)",
    )
    p.add_argument(
        "--variants",
        choices=("library", "all"),
        default="library",
        help="library (default): the forward pass, reverse mode with every step"
        " checkpointed, jacfwd and forward mode with the tangents outside N; all:"
        " also plain and segment-checkpointed reverse mode, the per-joint plant"
        " step and the custom VJP (each patch in its own process; several minutes)",
    )
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--patch", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(RESULT_TAG + json.dumps(worker(args)), flush=True)
        return 0
    if args.out is not None and args.out.is_dir():
        p.error(f"argument --out: {str(args.out)!r} is a directory; give a file name")
    t0 = time.perf_counter()
    results = {"machine": {"cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0]}}
    results.update(spawn(args, "throughput"))
    results["gradients"] = {"library": spawn(args, "gradients", ["--variants", args.variants])}
    if args.variants == "all":
        for patch in ("per_joint", "custom_vjp"):
            results["gradients"][patch] = spawn(args, "gradients", ["--patch", patch])
    if max(args.sizes) >= LARGE:
        results["rollouts_reduction"] = spawn(args, "reduction")
    results["kernels"] = spawn(args, "kernels", env_extra={"XLA_FLAGS": kernel_by_kernel()})
    if args.devices == 2:
        flags = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
        results["devices_2"] = spawn(args, "devices", env_extra={"XLA_FLAGS": flags.strip()})
    summarise(results)
    print_large(results)
    results["wall_s"] = time.perf_counter() - t0
    results["machine"]["load_average_1min_end"] = os.getloadavg()[0]
    print(
        f"total {results['wall_s']:.0f} s; load average"
        f" {results['machine']['load_average_1min']:.1f} ->"
        f" {results['machine']['load_average_1min_end']:.1f} on {os.cpu_count()} cores"
    )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
