"""ladrc_jax.margins against python-control, SciPy and finite differences.

The reference loops are built here from the difference equations (``lj.discrete_eso``, the law
K = -(wc^2, 2 wc, 1) / b0, the PID of ``ladrc_jax.controllers``) and the ZOH plant
b T^2/2 (z + 1) / (z - 1)^2, never from ``ladrc_jax.margins``' own state spaces.

python-control finds the margins on its own frequency response of that loop
(``control.frd`` of the state space, then ``control.stability_margins`` on it), over the range
of ``margins.frequency_grid``. Its polynomial method (the default for a transfer function,
``method="best"``) is not used: these loops have three poles at or near z = 1 and, at
T = 0.2-5 ms, roots of the polynomials in z lose the crossovers. Against a dense direct
evaluation of the same state space, "poly" got a margin wrong at 121 of 155 random stable
points and "best" at 14 (mostly the lower gain margin); the frequency-response method at none.
"""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ladrc_jax as lj
from ladrc_jax import margins as mg

ct = pytest.importorskip("control")
scipy_linalg = pytest.importorskip("scipy.linalg")
scipy_signal = pytest.importorskip("scipy.signal")

ESOS = ("zoh", "euler", "euler_delayed")
N_DENSE = 20000  # python-control's frequency response for Ms
STRIDE = 10  # every 10th of those for python-control's crossing search


# ------------------------------------------------------------------ reference loops


def ctl_ladrc(wc, wo, b0, T, eso):
    """LADRC y -> u (reference zero) as a control.ss, from the observer's update equations.

    Current forms: z_k = Phi z_{k-1} + Gu u_{k-1} + Gy y_k, u_k = K z_k, with the state
    (z_{k-1}, u_{k-1}). Delayed form: u_k = K z_k, z_{k+1} = Phi z_k + Gu u_k + Gy y_k.
    """
    Phi, Gu, Gy = (np.asarray(x, float) for x in lj.discrete_eso(wo, b0, T, eso))
    K = -np.array([wc**2, 2 * wc, 1.0]) / b0
    if eso == "euler_delayed":
        return ct.ss(Phi + np.outer(Gu, K), Gy[:, None], K[None, :], [[0.0]], T)
    A = np.zeros((4, 4))
    A[:3, :3], A[:3, 3] = Phi, Gu
    A[3, :3], A[3, 3] = K @ Phi, K @ Gu
    B = np.append(Gy, K @ Gy)[:, None]
    return ct.ss(A, B, A[3:4, :], [[K @ Gy]], T)


def ctl_pid(kp, ki, kd, tf, T):
    """PID y -> u (r = 0, no clamp) as a control.tf from controllers.pid's equations:
    e = -y, I_k = I_{k-1} + e_k T, D_k = D_{k-1} + a ((y_k - y_{k-1}) / T - D_{k-1}),
    u = kp e + ki I - kd D, a = T / (tf + T)."""
    a = T / (tf + T)
    z = ct.tf([1.0, 0.0], [1.0], T)
    return -(kp + ki * T * z / (z - 1)) - kd * a / T * (z - 1) / (z - 1 + a)


def ctl_plant(b, T):
    return ct.ss(ct.tf([b * T * T / 2, b * T * T / 2], [1.0, -2.0, 1.0], T))


def reference_margins(C, b, T, plant=None):
    """python-control's margins of L = -C P over the grid range, and its Ms on N_DENSE points.

    The crossings are searched on the state space's response at N_DENSE / STRIDE points; Ms
    uses the transfer function's (vectorised; within 2e-5 of the state space's on these
    loops, and 200 times faster).
    """
    P = ctl_plant(b, T) if plant is None else plant
    L = -ct.ss(C) * P
    radius = np.max(np.abs(ct.feedback(P, ct.ss(C), sign=1).poles()))
    grid = np.asarray(mg.frequency_grid(T))
    lo, hi = grid[0], grid[-1]
    om = np.geomspace(lo, hi, N_DENSE)
    z = np.exp(1j * om * T)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        F = ct.frd(L(z[::STRIDE]), om[::STRIDE])
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(F, returnall=True)
        ms = 1.0 / np.min(np.abs(1.0 + ct.tf(L)(z)))
    inside = (wpc >= lo) & (wpc <= hi)
    gdb = 20 * np.log10(gm[inside])
    up = gdb[gdb > 0].min() if np.any(gdb > 0) else np.inf
    down = gdb[gdb < 0].max() if np.any(gdb < 0) else -np.inf
    pms = pm[(wgc >= lo) & (wgc <= hi)]
    return {"radius": radius, "up": up, "down": down,
            "pm": pms.min() if pms.size else np.inf, "ms": ms}


# ------------------------------------------------------------------ our margins, compiled once


@jax.jit
def _ladrc_single(wc, wo, b0, b, T):
    return mg.joint_margins(lj.LADRCGains(wc, wo, b0), 0, b, T, "zoh")


def _ladrc_batch(eso):
    @jax.jit
    @jax.vmap
    def f(wc, wo, b0, b, T):
        return mg.joint_margins(lj.LADRCGains(wc, wo, b0), 0, b, T, eso)
    return f


LADRC_BATCH = {eso: _ladrc_batch(eso) for eso in ESOS}


@jax.jit
@jax.vmap
def _pid_batch(kp, ki, kd, tf, b, T):
    return mg.joint_margins(lj.PIDGains(kp, ki, kd, tf), 0, b, T)


def _numpy(m):
    return {k: np.asarray(v) for k, v in m._asdict().items()}


N_BATCH = 64  # the batch every LADRC_BATCH call uses (one compilation per eso)
N_COMPARED = 24  # of which compared with python-control, per eso


def ladrc_points(seed):
    """N_BATCH random (wc, wo, b0, b, T) per eso with wo T <= 1.5: arrays (5, N_BATCH)."""
    rng = np.random.default_rng(seed)
    out = {}
    for eso in ESOS:
        T = 10 ** rng.uniform(np.log10(2e-4), np.log10(5e-3), N_BATCH)
        wo = 10 ** rng.uniform(np.log10(20.0), np.log10(1.5 / T))
        wc = wo * 10 ** rng.uniform(-1.5, 0.0, N_BATCH)
        b0 = 10 ** rng.uniform(0.5, 3.0, N_BATCH)
        b = b0 * 10 ** rng.uniform(-0.7, 0.7, N_BATCH)
        out[eso] = np.stack([wc, wo, b0, b, T])
    return out


def _padded(fn, pts, n):
    """``fn`` on the (m, k) points ``pts``, k <= n, padded to n with the first one (so that
    every call has the shape ``fn`` was compiled for)."""
    pts = np.asarray(pts, float)
    k = pts.shape[1]
    padded = np.concatenate([pts, np.repeat(pts[:, :1], n - k, axis=1)], axis=1)
    return {f: v[:k] for f, v in _numpy(fn(*padded)).items()}


def ladrc_batch(eso, pts):
    """LADRC_BATCH on the (5, k) points (wc, wo, b0, b, T), k <= N_BATCH."""
    return _padded(LADRC_BATCH[eso], pts, N_BATCH)


N_PID = 14


def pid_batch(pts):
    """_pid_batch on the (6, k) points (kp, ki, kd, tf, b, T), k <= N_PID."""
    return _padded(_pid_batch, pts, N_PID)


@pytest.fixture(scope="module")
def ladrc_sample():
    pts = ladrc_points(0)
    return pts, {eso: ladrc_batch(eso, pts[eso]) for eso in ESOS}


def _assert_margins_match(ours, ref, where):
    assert bool(ours["stable"]) == bool(ref["radius"] < 1.0), where
    for key, theirs, tol in (("gain_margin_up_db", ref["up"], 0.1),
                             ("gain_margin_down_db", ref["down"], 0.1),
                             ("phase_margin_deg", ref["pm"], 0.5)):
        mine = float(ours[key])
        if np.isinf(theirs):
            assert mine == theirs, (where, key, mine, theirs)
        else:
            assert abs(mine - theirs) < tol, (where, key, mine, theirs)
    assert float(ours["ms"]) == pytest.approx(ref["ms"], rel=0.01), where


# ------------------------------------------------------------------ against python-control


def test_ladrc_margins_match_python_control(ladrc_sample):
    pts, ours = ladrc_sample
    kept = 0
    for eso in ESOS:
        for i, (wc, wo, b0, b, T) in enumerate(pts[eso][:, :N_COMPARED].T):
            C = ctl_ladrc(wc, wo, b0, T, eso)
            P = ctl_plant(b, T)
            radius = np.max(np.abs(ct.feedback(P, C, sign=1).poles()))
            mine = {k: v[i] for k, v in ours[eso].items()}
            assert bool(mine["stable"]) == bool(radius < 1.0), (eso, i, radius)
            if not (radius < 1.0 and wo * T <= 1.5):
                continue
            kept += 1
            _assert_margins_match(mine, reference_margins(C, b, T), (eso, i))
    assert kept >= 50


def test_pid_margins_match_python_control():
    rng = np.random.default_rng(2)
    n = N_PID
    T = 10 ** rng.uniform(np.log10(2e-4), np.log10(5e-3), n)
    b = 10 ** rng.uniform(0.5, 3.0, n)
    wn = 10 ** rng.uniform(0.5, 2.3, n)  # a target bandwidth (rad/s)
    kp = wn**2 / b * 10 ** rng.uniform(-0.5, 0.5, n)
    kd = 2 * wn / b * 10 ** rng.uniform(-0.5, 0.5, n)
    ki = kp * wn * 10 ** rng.uniform(-2.0, -0.3, n)
    tf = T * 10 ** rng.uniform(0.0, 1.5, n)
    ours = _numpy(_pid_batch(kp, ki, kd, tf, b, T))
    kept = 0
    for i in range(n):
        ref = reference_margins(ctl_pid(kp[i], ki[i], kd[i], tf[i], T[i]), b[i], T[i])
        mine = {k: v[i] for k, v in ours.items()}
        assert bool(mine["stable"]) == bool(ref["radius"] < 1.0), i
        if ref["radius"] < 1.0:
            kept += 1
            _assert_margins_match(mine, ref, i)
    assert kept >= 10


def test_radius_is_the_spectral_radius_of_theory(ladrc_sample):
    pts, ours = ladrc_sample
    for eso in ESOS:
        rho = jax.jit(jax.vmap(lambda wc, wo, b0, b, T, eso=eso: lj.spectral_radius(
            wc, wo, b0, b, T, eso)))(*pts[eso])
        np.testing.assert_allclose(ours[eso]["radius"], np.asarray(rho), rtol=1e-6)
        np.testing.assert_array_equal(ours[eso]["stable"], np.asarray(rho) < 1.0)


def test_no_upper_margin_is_inf_not_the_rounding_at_the_zoh_zero():
    # every phase crossover of this (unstable) loop has |L| > 1, so there is no upper gain
    # margin; the exact plant's zero at z = -1 leaves L(pi / T) at rounding level (1e-16, of
    # either sign), which must not count as a crossover with a 320 dB margin
    wc, wo, b0, b, T = 48.1, 122.5, 72.3, 293.9, 3.78e-3
    ref = reference_margins(ctl_ladrc(wc, wo, b0, T, "zoh"), b, T)
    assert ref["radius"] > 1 and ref["up"] == np.inf and ref["down"] < 0
    m = ladrc_batch("zoh", np.array([[wc], [wo], [b0], [b], [T]]))
    assert m["gain_margin_up_db"][0] == np.inf
    assert m["gain_margin_down_db"][0] == pytest.approx(ref["down"], abs=0.1)


def test_a_true_crossover_at_the_nyquist_frequency_still_counts():
    # the explicit-Euler plant b T^2 / (z - 1)^2 has no zero at z = -1; with the delayed
    # observer L(-1) is real and negative, |L| = 0.57: the upper margin is there
    wc, wo, b0, b, T = 50.0, 1000.0, 55.0, 55.0, 1e-3
    C = ctl_ladrc(wc, wo, b0, T, "euler_delayed")
    P = ct.ss(ct.tf([b * T * T], [1.0, -2.0, 1.0], T))
    ref = reference_margins(C, b, T, plant=P)
    L_nyq = complex((-ct.ss(C) * P)(-1.0))
    assert ref["radius"] < 1 and -0.6 < L_nyq.real < -0.5
    up = min(ref["up"], -20 * np.log10(abs(L_nyq)))
    m = jax.jit(lambda g: mg.joint_margins(g, 0, b, T, "euler_delayed", "euler"))(
        lj.LADRCGains(wc, wo, b0))
    assert float(m.gain_margin_up_db) == pytest.approx(up, abs=0.1)
    assert float(m.gain_margin_down_db) == pytest.approx(ref["down"], abs=0.1)
    assert float(m.phase_margin_deg) == pytest.approx(ref["pm"], abs=0.5)


# ------------------------------------------------------------------ noise gain


def _noise_loop(C, b, T):
    """Closed loop from sensor noise n (y_m = y + n) to u = C y_m, as (A, B, C, D) arrays."""
    N = ct.feedback(ct.ss(C), ctl_plant(b, T), sign=1)
    A, B, Cn, D = (np.asarray(x, float) for x in ct.ssdata(N))
    return A, B[:, 0], Cn[0], float(D[0, 0])


@pytest.mark.parametrize("case", ["ladrc_zoh", "ladrc_euler_delayed", "pid"])
def test_noise_to_torque_against_lyapunov_and_impulse(case):
    T = 1e-3
    if case == "pid":
        kp, ki, kd, tf, b = 300.0, 50.0, 0.5, 0.002, 20.0
        C = ctl_pid(kp, ki, kd, tf, T)
        ours = float(pid_batch([[kp], [ki], [kd], [tf], [b], [T]])["noise_to_torque"][0])
    else:
        eso = case.split("_", 1)[1]
        wc, wo, b0, b = 30.0, 500.0, 55.0, 40.0
        C = ctl_ladrc(wc, wo, b0, T, eso)
        ours = float(ladrc_batch(eso, [[wc], [wo], [b0], [b], [T]])["noise_to_torque"][0])
    A, B, Cn, D = _noise_loop(C, b, T)
    rho = np.max(np.abs(np.linalg.eigvals(A)))
    assert rho < 1
    W = scipy_linalg.solve_discrete_lyapunov(A, np.outer(B, B), method="bilinear")
    h2 = np.sqrt(D**2 + Cn @ W @ Cn)
    assert ours == pytest.approx(h2, rel=1e-6)
    if case != "pid":  # radius 0.97: 2500 samples decay by 1e-30 (PID's 0.9997 would need 1e5)
        _, (h,) = scipy_signal.dimpulse((A, B[:, None], Cn[None, :], [[D]], T), n=2500)
        assert ours == pytest.approx(np.sqrt(np.sum(h**2)), rel=1e-6)


# ------------------------------------------------------------------ gradients


def _gain_crossovers(g, b, T):
    loop = mg.joint_loop(g, 0, b, T)
    L = np.asarray(jax.jit(mg.frequency_response)(loop, mg.frequency_grid(T, 20000))["L"])
    return int(np.sum(np.diff(np.sign(np.abs(L) - 1.0)) != 0))


def test_gradients_of_phase_margin_and_ms_match_finite_differences():
    wc, wo, b0, b, T = 30.0, 500.0, 55.0, 40.0, 1e-3
    assert _gain_crossovers(lj.LADRCGains(wc, wo, b0), b, T) == 1

    def fields(wc, b0):
        m = _ladrc_single(wc, wo, b0, b, T)
        return m.phase_margin_deg, m.ms

    grads = jax.jit(jax.jacrev(fields, argnums=(0, 1)))(wc, b0)
    # central differences, all eight evaluations in one batch
    h = 1e-4 * np.array([wc, b0])
    shifts = [(s * h[0], 0.0) for s in (1, -1)] + [(0.0, s * h[1]) for s in (1, -1)]
    pts = np.array([[wc + dw, wo, b0 + db, b, T] for dw, db in shifts]).T
    fd = ladrc_batch("zoh", pts)
    for k, name in enumerate(("phase_margin_deg", "ms")):
        for a in range(2):
            d = (fd[name][2 * a] - fd[name][2 * a + 1]) / (2 * h[a])
            assert float(grads[k][a]) == pytest.approx(d, rel=1e-4), (name, a)
            assert abs(d) > 1e-6  # the derivative is not trivially zero


# ------------------------------------------------------------------ the coupled loop


def test_coupled_without_gravity_and_coupling_is_the_siso_loop(monkeypatch):
    import ladrc_jax.dynamics as dyn

    full = dyn.inverse_mass_matrix
    monkeypatch.setattr(dyn, "inverse_mass_matrix",
                        lambda arm, q: jnp.diag(jnp.diagonal(full(arm, q))))
    lad, _ = lj.paper_gains("simulation")
    arm = lj.ArmParams(g=0.0, payload=0.75)
    q = jnp.array([0.3, 1.2])
    # a fresh jit: the patched function is traced now
    cm = _numpy(jax.jit(lambda g, a, q: mg.coupled_margins(g, a, q, 1e-3))(lad, arm, q))
    b = np.asarray(lj.input_gains(arm, q))
    siso = ladrc_batch("zoh", [lad.wc, lad.wo, lad.b0, b, [1e-3, 1e-3]])
    for key in ("gain_margin_up_db", "gain_margin_down_db", "phase_margin_deg",
                "delay_margin_s", "ms", "crossover_rad_s"):
        np.testing.assert_allclose(cm[key], siso[key], rtol=1e-6, err_msg=key)
    # the closed loop is one system: its radius is the larger of the two joints'
    np.testing.assert_allclose(cm["radius"], siso["radius"].max(), rtol=1e-6)
    assert np.all(cm["stable"]) and np.all(siso["stable"])


def test_coupled_at_the_real_arm_is_finite_per_joint():
    lad, _ = lj.paper_gains("simulation")
    arm = lj.ArmParams(payload=1.5)
    cm = _numpy(jax.jit(lambda g, a, q: mg.coupled_margins(g, a, q, 1e-3))(
        lad, arm, jnp.array([0.0, 1.45])))
    for key in ("gain_margin_up_db", "gain_margin_down_db", "phase_margin_deg",
                "delay_margin_s", "ms", "crossover_rad_s"):
        assert cm[key].shape == (2,) and np.all(np.isfinite(cm[key])), key
    assert np.all(cm["stable"]) and np.all(cm["gain_margin_up_db"] > 0)
    assert np.all(cm["gain_margin_down_db"] < 0) and np.all(cm["ms"] > 1)


# ------------------------------------------------------------------ envelope


def test_envelope_gains_are_input_gains_and_span_the_reference():
    arm = lj.ArmParams()
    ref = lj.octagon_reference(arm)
    env = mg.envelope(arm, ref, payloads=(0.0, 1.5), n_theta=8)
    th = np.asarray(ref.q)[:, 1]
    assert env.theta2.min() == pytest.approx(th.min()) and env.theta2.max() == pytest.approx(
        th.max())
    assert 0.0 in env.theta2 and env.b.shape == (2, env.theta2.size, 2)
    for i, p in enumerate(env.payload):
        q = np.stack([np.zeros_like(env.theta2), env.theta2], axis=-1)
        np.testing.assert_allclose(env.b[i], lj.input_gains(arm._replace(payload=p), q),
                                   rtol=1e-12)
    default = mg.envelope(arm)  # the default octagon reference
    assert default.theta2.min() == pytest.approx(th.min())
    assert default.theta2.max() == pytest.approx(th.max())
    np.testing.assert_array_equal(default.payload, mg.DEFAULT_PAYLOADS)


def test_envelope_gains_are_kept_by_the_value_cache_bit_identical(values_dir):
    arm = lj.ArmParams(payload=0.2)
    theta2 = np.linspace(-1.0, 2.0, 5)
    built = mg.envelope(arm, payloads=(0.0, 0.75), theta2=theta2)
    (path,) = values_dir.glob("envelope_gains-*.npz")
    read = mg.envelope(arm, payloads=(0.0, 0.75), theta2=theta2)
    np.testing.assert_array_equal(read.b, built.b)
    assert read.b.dtype == built.b.dtype and isinstance(read.b, np.ndarray)
    q = np.stack([np.zeros_like(theta2), theta2], axis=-1)
    for i, p in enumerate((0.0, 0.75)):  # op by op, as without the cache
        np.testing.assert_array_equal(
            read.b[i], np.asarray(lj.input_gains(arm._replace(payload=p), q)))
    other = mg.envelope(arm, payloads=(0.0, 1.5), theta2=theta2)
    assert len(list(values_dir.glob("envelope_gains-*.npz"))) == 2 and path.exists()
    assert not np.array_equal(other.b[1], read.b[1])


def test_both_joints_in_one_program_equal_each_joint_alone():
    gains = lj.LADRCGains(jnp.array([20.0, 30.0]), jnp.array([300.0, 480.0]),
                          jnp.array([14.0, 36.0]))
    env = mg.envelope(lj.ArmParams(), payloads=(0.0, 1.5), theta2=np.array([0.0, 1.2]))
    got = jax.jit(lambda g: mg.envelope_margins(g, env, 1e-3))(gains)
    for j in range(2):  # one program per joint, over the 4 points
        alone = jax.jit(jax.vmap(lambda b, j=j: mg.joint_margins(gains, j, b, 1e-3)))(
            env.b[..., j].reshape(-1))
        for f in ("phase_margin_deg", "ms", "gain_margin_up_db", "noise_to_torque"):
            np.testing.assert_allclose(np.asarray(getattr(got, f))[..., j].reshape(-1),
                                       getattr(alone, f), rtol=1e-9, err_msg=f"{f}, joint {j}")


def test_worst_case_picks_the_worst_point_per_joint():
    rng = np.random.default_rng(3)
    m = mg.Margins(*(rng.uniform(0.5, 50.0, (3, 5, 2)) for _ in mg.Margins._fields))
    m = m._replace(stable=np.ones((3, 5, 2), bool), gain_margin_up_db=np.where(
        np.arange(5)[None, :, None] == 2, np.inf, m.gain_margin_up_db))
    w = mg.worst_case(m)
    for f, how in mg.WORST.items():
        v = np.asarray(getattr(m, f)).reshape(-1, 2)
        np.testing.assert_array_equal(w[f], v.min(0) if how == "min" else v.max(0))
        for j in range(2):
            p, t = w["argworst"][f][j]
            assert getattr(m, f)[p, t, j] == w[f][j]
    assert w["stable"].tolist() == [True, True]


# ------------------------------------------------------------------ vmap


def test_vmap_over_64_designs_equals_single_calls(ladrc_sample):
    pts, ours = ladrc_sample
    batch = ours["zoh"]
    assert pts["zoh"].shape[1] == 64
    for i, (wc, wo, b0, b, T) in enumerate(pts["zoh"].T):
        one = _numpy(_ladrc_single(wc, wo, b0, b, T))
        for k, v in one.items():
            # ms_rad_s is a golden-section minimiser: located to ~1e-7, not to rounding
            rtol = 1e-6 if k == "ms_rad_s" else 1e-9
            np.testing.assert_allclose(batch[k][i], v, rtol=rtol, atol=1e-12, err_msg=k)
