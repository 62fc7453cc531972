"""The discrete controllers outside JAX: python-control systems and difference equations.

``to_control`` (and ``controller_to_control``, ``feedback_to_control``, ``plant_to_control``,
``loop_to_control``) build ``control.StateSpace`` objects of one joint for python-control, an
optional dependency (``pip install "ladrc-jax[control]"``); the numbers come from the same
matrices ``ladrc_jax.controllers`` runs (``ladrc_jax.observer.discrete_eso`` and the law
(23)), so the systems are the controllers of ``simulate`` while the actuator does not
saturate (the PID without its anti-windup clamp).

``difference_equations`` gives the discrete LADRC of both joints as plain float64 numbers to
put on a microcontroller: the observer update and the law, and the same controller as
transfer functions in z^-1; ``run_difference_equations`` and ``run_transfer_functions`` are
pure-NumPy reference loops over samples that reproduce ``simulate``'s torque.

Signals (joint j, sample k at t_k = k T):
    y_k     measured angle (rad)
    r_k, rd_k, rdd_k   reference angle (rad), velocity (rad/s), acceleration (rad/s^2)
    u_k     torque (N m), held over [t_k, t_k + T)
    z_k     observer estimate (z1 rad, z2 rad/s, z3 rad/s^2: angle, velocity, total
            disturbance)

LADRC, with Kz = -(wc^2, 2 wc, 1) / b0 and Kr = (wc^2, 2 wc, 1) / b0:
    current forms (eso "zoh", "euler"), at each sample: read y_k, then
        z_k = Phi z_{k-1} + Gamma_u u_{k-1} + Gamma_y y_k,
        u_k = Kr . (r_k, rd_k, rdd_k) + Kz . z_k
    delayed form ("euler_delayed"): u_k = Kr . (r_k, rd_k, rdd_k) + Kz . z_k first, then
        z_{k+1} = Phi z_k + Gamma_u u_k + Gamma_y y_k
    where u fed back to the observer is the torque actually applied (after any saturation);
    at start-up (at rest at y_0): z_{-1} = (y_0, 0, 0), u_{-1} = 0 (current forms) or
    z_0 = (y_0, 0, 0) (delayed form).
"""

from __future__ import annotations

import numpy as np

from ladrc_jax.errors import InputError, InputTypeError
from ladrc_jax.precision import float64 as _x64

CONTROL_HINT = 'pip install "ladrc-jax[control]"'
REF_INPUTS = ("r", "rd", "rdd")
UNITS = {
    "dt": "s",
    "y": "rad (measured joint angle)",
    "r": "rad (reference angle)",
    "rd": "rad/s (reference velocity)",
    "rdd": "rad/s^2 (reference acceleration)",
    "u": "N m (torque)",
    "z": "(rad, rad/s, rad/s^2): estimated angle, velocity, total disturbance",
    "Phi": "entry (i, m) in units of z_i / z_m",
    "Gamma_u": "units of z_i per N m",
    "Gamma_y": "units of z_i per rad",
    "Kz": "N m per unit of z_i",
    "Kr": "N m per (rad, rad/s, rad/s^2)",
    "tf.den": "dimensionless, coefficients of z^0, z^-1, ...",
    "tf.num.y": "N m/rad, coefficients of z^0, z^-1, ...",
    "tf.num.r": "N m/rad",
    "tf.num.rd": "N m/(rad/s)",
    "tf.num.rdd": "N m/(rad/s^2)",
}


def _control():
    try:
        import control
    except ImportError as exc:
        raise ImportError("ladrc_jax.export needs python-control for this function; install it"
                          f" with {CONTROL_HINT}") from exc
    return control


def _joint(x, joint):
    return float(np.broadcast_to(np.asarray(x, float), (2,))[joint])


def _check_joint(joint):
    if joint not in (0, 1):
        raise InputError(f"joint={joint!r} is not allowed; choose 0 or 1")


def ladrc_matrices(gains, joint: int, dt: float, eso: str = "zoh") -> dict:
    """Observer and law of joint ``joint`` of ``LADRCGains`` as float64 NumPy arrays.

    Returns
    -------
    {"Phi" (3, 3), "Gamma_u" (3,), "Gamma_y" (3,), "Kz" (3,), "Kr" (3,)} (module docstring).
    """
    from ladrc_jax.observer import ESO_METHODS, discrete_eso
    from ladrc_jax.params import LADRCGains, check_gains

    if not isinstance(gains, LADRCGains):
        raise InputTypeError(f"gains must be LADRCGains, got {type(gains).__name__}")
    if eso not in ESO_METHODS:
        raise InputError(f"eso={eso!r} is not allowed; choose one of {ESO_METHODS}")
    _check_joint(joint)
    check_gains(gains)
    wc, wo, b0 = (_joint(x, joint) for x in gains[:3])
    alpha = tuple(float(a) for a in np.asarray(gains.alpha, float))
    with _x64():  # the float64 numbers even when JAX runs in float32
        Phi, Gu, Gy = (np.array(m, dtype=np.float64)
                       for m in discrete_eso(np.float64(wo), np.float64(b0), float(dt), eso,
                                             alpha))
    k = np.array([wc**2, 2.0 * wc, 1.0]) / b0
    return {"Phi": Phi, "Gamma_u": Gu, "Gamma_y": Gy, "Kz": -k, "Kr": k}


def controller_matrices(gains, joint: int, dt: float, eso: str = "zoh"):
    """(A, B, C, D) of the 2-DOF controller of one joint: inputs (y, r, rd, rdd), output u.

    LADRC, current forms: the state is the observer's prediction zbar_k = Phi z_{k-1} +
    Gamma_u u_{k-1} (so z_k = zbar_k + Gamma_y y_k); delayed form: the state is z_k. PID
    (``ladrc_jax.controllers.pid`` without its clamp): the state is (integral of the error
    up to t_{k-1} (rad s), y_{k-1} (rad), filtered derivative at t_{k-1} (rad/s)); it uses
    r but not rd, rdd (their columns are zero).
    """
    from ladrc_jax.params import PIDGains, check_gains

    if isinstance(gains, PIDGains):
        _check_joint(joint)
        check_gains(gains)
        kp, ki, kd, tf = (_joint(x, joint) for x in gains)
        a = dt / (tf + dt)
        A = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, -a / dt, 1.0 - a]])
        B = np.array([[-dt, dt, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [a / dt, 0.0, 0.0, 0.0]])
        C = np.array([[ki, kd * a / dt, -kd * (1.0 - a)]])
        D = np.array([[-kp - ki * dt - kd * a / dt, kp + ki * dt, 0.0, 0.0]])
        return A, B, C, D
    m = ladrc_matrices(gains, joint, dt, eso)
    Ac = m["Phi"] + np.outer(m["Gamma_u"], m["Kz"])
    Bref = np.outer(m["Gamma_u"], m["Kr"])
    if eso == "euler_delayed":
        B = np.column_stack([m["Gamma_y"], Bref])
        D = np.concatenate([[0.0], m["Kr"]])[None, :]
    else:
        B = np.column_stack([Ac @ m["Gamma_y"], Bref])
        D = np.concatenate([[m["Kz"] @ m["Gamma_y"]], m["Kr"]])[None, :]
    return Ac, B, m["Kz"][None, :], D


def plant_matrices(b: float, dt: float, plant: str = "exact"):
    """(A, B, C, D) of y'' = b u sampled at dt, state (q rad, qd rad/s); ``plant`` as in
    ``ladrc_jax.margins.plant_ss`` ("exact" is the zero-order hold)."""
    from ladrc_jax.margins import PLANTS

    if plant not in PLANTS:
        raise InputError(f"plant={plant!r} is not allowed; choose one of {PLANTS}")
    T = float(dt)
    Bq = {"exact": T * T / 2, "euler": 0.0, "semi_implicit": T * T}[plant]
    return (np.array([[1.0, T], [0.0, 1.0]]), np.array([[Bq * b], [T * b]]),
            np.array([[1.0, 0.0]]), np.zeros((1, 1)))


def _state_names(gains, eso):
    from ladrc_jax.params import PIDGains

    if isinstance(gains, PIDGains):
        return ["integral", "y_prev", "deriv"]
    stem = "z" if eso == "euler_delayed" else "zbar"
    return [f"{stem}{i}" for i in (1, 2, 3)]


def controller_to_control(gains, joint: int, dt: float, eso: str = "zoh"):
    """The 2-DOF controller of joint ``joint`` as a ``control.StateSpace`` (sample time dt):
    inputs ``y, r, rd, rdd``, output ``u`` (``controller_matrices``)."""
    ct = _control()
    A, B, C, D = controller_matrices(gains, joint, dt, eso)
    return ct.ss(A, B, C, D, dt, inputs=["y", *REF_INPUTS], outputs=["u"],
                 states=_state_names(gains, eso), name=f"controller{joint + 1}")


def feedback_to_control(gains, joint: int, dt: float, eso: str = "zoh"):
    """The feedback part y -> u of the controller (references zero), ``control.StateSpace``.

    Sign: u = C(z) y, so the loop broken at the plant input is L = -C P (``loop_to_control``).
    """
    ct = _control()
    A, B, C, D = controller_matrices(gains, joint, dt, eso)
    return ct.ss(A, B[:, :1], C, D[:, :1], dt, inputs=["y"], outputs=["u"],
                 states=_state_names(gains, eso), name=f"feedback{joint + 1}")


def plant_to_control(b: float, dt: float, plant: str = "exact"):
    """The sampled plant y'' = b u (b in rad/s^2 per N m) as a ``control.StateSpace``:
    input ``u`` (N m), output ``y`` (rad), states ``q, qd``."""
    ct = _control()
    A, B, C, D = plant_matrices(b, dt, plant)
    return ct.ss(A, B, C, D, dt, inputs=["u"], outputs=["y"], states=["q", "qd"],
                 name="plant")


def loop_matrices(gains, joint: int, b: float, dt: float, eso: str = "zoh",
                  plant: str = "exact"):
    """(A, B, C, D) of L = -C P: input v, a torque injected at the plant input (N m); output
    w = -u, the controller's torque negated (N m). Closing v = -w (negative unity feedback)
    is the closed loop; state (plant, controller)."""
    Ap, Bp, Cp, _ = plant_matrices(b, dt, plant)
    Ac, Bc, Cc, Dc = controller_matrices(gains, joint, dt, eso)
    Bc, Dc = Bc[:, :1], Dc[:, :1]
    n_p, n_c = Ap.shape[0], Ac.shape[0]
    A = np.block([[Ap, np.zeros((n_p, n_c))], [Bc @ Cp, Ac]])
    B = np.vstack([Bp, np.zeros((n_c, 1))])
    C = -np.hstack([Dc @ Cp, Cc])
    return A, B, C, np.zeros((1, 1))


def loop_to_control(gains, joint: int, b: float, dt: float, eso: str = "zoh",
                    plant: str = "exact"):
    """The loop L = -C P of joint ``joint`` around y'' = b u broken at the plant input, as a
    ``control.StateSpace`` with input ``v`` and output ``w`` (``loop_matrices``);
    ``control.stability_margins`` and ``control.feedback(L, 1)`` take it as it is."""
    ct = _control()
    A, B, C, D = loop_matrices(gains, joint, b, dt, eso, plant)
    states = ["q", "qd"] + _state_names(gains, eso)
    return ct.ss(A, B, C, D, dt, inputs=["v"], outputs=["w"], states=states,
                 name=f"loop{joint + 1}")


def to_control(gains, joint: int, b: float, dt: float, eso: str = "zoh",
               plant: str = "exact") -> dict:
    """All four systems of joint ``joint`` (0 or 1) at the input gain ``b``.

    Returns
    -------
    {"controller": 2-DOF (y, r, rd, rdd) -> u, "feedback": y -> u, "plant": u -> y,
    "loop": L = -C P}, each a ``control.StateSpace`` with sample time ``dt``.

    Example
    -------
    >>> sys = to_control(lj.paper_gains()[0], 1, b=55.0, dt=1e-3)
    >>> gm, pm, *_ = control.stability_margins(control.frd(sys["loop"], omega))
    """
    return {"controller": controller_to_control(gains, joint, dt, eso),
            "feedback": feedback_to_control(gains, joint, dt, eso),
            "plant": plant_to_control(b, dt, plant),
            "loop": loop_to_control(gains, joint, b, dt, eso, plant)}


# ------------------------------------------------------------------------------------------
# difference equations


def _charpoly(A):
    """det(z I - A) highest power first, and the Faddeev-LeVerrier matrices M_1..M_n with
    adj(z I - A) = sum_k M_k z^(n - k) (no difference of nearly equal polynomials)."""
    n = A.shape[0]
    coeffs, mats = [1.0], []
    Mk = np.zeros_like(A)
    for k in range(1, n + 1):
        Mk = A @ Mk + coeffs[-1] * np.eye(n)
        mats.append(Mk)
        coeffs.append(-np.trace(A @ Mk) / k)
    return np.array(coeffs), mats


def _siso_tf(A, B, C, D):
    """(num, den) of C (z I - A)^-1 B + D; as coefficient arrays they are also the
    coefficients of z^0, z^-1, ..., z^-n of the same transfer function in z^-1."""
    den, mats = _charpoly(A)
    num = np.concatenate([[0.0], [C @ Mk @ B for Mk in mats]]) + D * den
    return num, den


def difference_equations(gains, dt: float, eso: str = "zoh") -> dict:
    """The discrete LADRC of both joints as numbers for a microcontroller (float64).

    Parameters
    ----------
    gains : LADRCGains with (2,) (or scalar) wc, wo, b0.
    dt : control period T (s).
    eso : "zoh", "euler" or "euler_delayed" (``ladrc_jax.observer``).

    Returns
    -------
    dict with
        ``"controller"`` "ladrc", ``"eso"``, ``"dt"`` (s), ``"order"`` "current" or
        "delayed", ``"equations"`` (the update in words), ``"init"``, ``"units"``
        (``UNITS``), and ``"joints"``: a list of two dicts, each with
        ``"Phi"`` (3, 3), ``"Gamma_u"`` (3,), ``"Gamma_y"`` (3,), ``"Kz"`` (3,), ``"Kr"`` (3,)
        as NumPy float64 arrays (the state-space form of the module docstring), and ``"tf"``:
        ``{"den": [1, a1, a2, a3], "num": {"y": [...], "r": [...], "rd": [...],
        "rdd": [...]}}``, lists of the coefficients of z^0, z^-1, z^-2, z^-3 with
        ``den(z^-1) u = num_y(z^-1) y + num_r(z^-1) r + num_rd(z^-1) rd + num_rdd(z^-1) rdd``,
        i.e. ``u_k = -a1 u_{k-1} - a2 u_{k-2} - a3 u_{k-3} + sum_i num_y[i] y_{k-i} + ...``,
        valid while the applied torque equals the law's (no saturation).
    ``ladrc_jax.io.json_safe`` turns the dict into plain JSON.
    """
    from ladrc_jax.params import LADRCGains

    if not isinstance(gains, LADRCGains):
        raise InputTypeError("difference_equations: gains must be LADRCGains (the PID is already"
                        f" a difference equation, ladrc_jax.controllers.pid), got"
                        f" {type(gains).__name__}")
    delayed = eso == "euler_delayed"
    joints = []
    for j in range(2):
        m = ladrc_matrices(gains, j, dt, eso)
        A, B, C, D = controller_matrices(gains, j, dt, eso)
        num, den = {}, None
        for i, name in enumerate(("y", *REF_INPUTS)):
            if name == "y" and not delayed:
                # the same transfer function from the state z_{k-1}: (A, Gamma_y, Kz A, Kz Gy)
                n_i, d_i = _siso_tf(A, m["Gamma_y"], m["Kz"] @ A, D[0, 0])
            else:
                n_i, d_i = _siso_tf(A, B[:, i], C[0], D[0, i])
            num[name], den = n_i.tolist(), d_i
        joints.append({**m, "tf": {"den": den.tolist(), "num": num}})
    if delayed:
        eq = ("u_k = Kr . (r_k, rd_k, rdd_k) + Kz . z_k; apply u_k; then"
              " z_{k+1} = Phi z_k + Gamma_u u_k + Gamma_y y_k (u_k as applied)")
        init = "z_0 = (y_0, 0, 0)"
    else:
        eq = ("read y_k; z_k = Phi z_{k-1} + Gamma_u u_{k-1} + Gamma_y y_k (u_{k-1} as"
              " applied); u_k = Kr . (r_k, rd_k, rdd_k) + Kz . z_k")
        init = "z_{-1} = (y_0, 0, 0), u_{-1} = 0"
    return {"controller": "ladrc", "eso": eso, "dt": float(dt),
            "order": "delayed" if delayed else "current", "equations": eq, "init": init,
            "units": dict(UNITS), "joints": joints}


def _signals(coeffs, y, r, rd, rdd):
    n_j = len(coeffs["joints"])
    arrs = [np.asarray(a, np.float64) for a in (y, r, rd, rdd)]
    arrs = [a[:, None] if a.ndim == 1 else a for a in arrs]
    for name, a in zip(("y", "r", "rd", "rdd"), arrs, strict=True):
        if a.ndim != 2 or a.shape != arrs[0].shape or a.shape[1] != n_j:
            raise InputError(f"{name}: shape {a.shape} is not allowed; expected (n, {n_j}),"
                             " the same for y, r, rd, rdd")
    return arrs


def run_difference_equations(coeffs: dict, y, r, rd, rdd, u_applied=None) -> np.ndarray:
    """Run ``difference_equations``' state-space form sample by sample (pure NumPy).

    Parameters
    ----------
    coeffs : the dict of ``difference_equations``.
    y, r, rd, rdd : (n, 2) measured angles and references (rad, rad/s, rad/s^2).
    u_applied : (n, 2) torques actually applied (N m), fed back to the observer; default the
        computed ones (no saturation).

    Returns
    -------
    u : (n, 2) the law's torques (N m).
    """
    y, r, rd, rdd = _signals(coeffs, y, r, rd, rdd)
    ua = None if u_applied is None else np.asarray(u_applied, np.float64).reshape(y.shape)
    delayed = coeffs["order"] == "delayed"
    u = np.zeros_like(y)
    for j, c in enumerate(coeffs["joints"]):
        Phi, Gu, Gy, Kz, Kr = (np.asarray(c[k], np.float64)
                               for k in ("Phi", "Gamma_u", "Gamma_y", "Kz", "Kr"))
        z = np.array([y[0, j], 0.0, 0.0])
        u_prev = 0.0
        for k in range(y.shape[0]):
            ref = np.array([r[k, j], rd[k, j], rdd[k, j]])
            if not delayed:
                z = Phi @ z + Gu * u_prev + Gy * y[k, j]
            u[k, j] = Kr @ ref + Kz @ z
            u_prev = u[k, j] if ua is None else ua[k, j]
            if delayed:
                z = Phi @ z + Gu * u_prev + Gy * y[k, j]
    return u


def run_transfer_functions(coeffs: dict, y, r, rd, rdd) -> np.ndarray:
    """Run ``difference_equations``' transfer-function form sample by sample (pure NumPy):
    u_k = -a1 u_{k-1} - ... + sum_i num_y[i] y_{k-i} + sum_i num_r[i] r_{k-i} + ...

    Before the first sample the controller is at rest: y = r = y_0, rd = rdd = 0, u = 0
    (the state ``run_difference_equations`` starts from). Valid without saturation.

    Returns
    -------
    u : (n, 2) torques (N m).
    """
    y, r, rd, rdd = _signals(coeffs, y, r, rd, rdd)
    n = y.shape[0]
    u = np.zeros_like(y)
    for j, c in enumerate(coeffs["joints"]):
        den = np.asarray(c["tf"]["den"], np.float64)
        m = den.size - 1
        past = {"y": y[0, j], "r": y[0, j], "rd": 0.0, "rdd": 0.0}
        xs = {name: np.concatenate([np.full(m, past[name]), sig[:, j]])
              for name, sig in (("y", y), ("r", r), ("rd", rd), ("rdd", rdd))}
        nums = {name: np.asarray(c["tf"]["num"][name], np.float64) for name in xs}
        uu = np.zeros(n + m)
        for k in range(m, n + m):
            acc = -den[1:] @ uu[k - m:k][::-1]  # u_{k-1}, ..., u_{k-m}
            for name, x in xs.items():
                acc += nums[name] @ x[k - m:k + 1][::-1]  # x_k, ..., x_{k-m}
            uu[k] = acc / den[0]
        u[:, j] = uu[m:]
    return u
