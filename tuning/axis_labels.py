"""Sweep axes in words: one line for ``--help``, a math-text figure label, with units.

The axis names are ``tuning.sweep.AXES``; a test checks that every one is described here.
"""

from __future__ import annotations

# axis: (description, math-text symbol, unit)
AXES_TABLE = {
    "wc": ("controller bandwidth, both joints", r"\omega_c", "rad/s"),
    "wc1": ("controller bandwidth, joint 1", r"\omega_{c,1}", "rad/s"),
    "wc2": ("controller bandwidth, joint 2", r"\omega_{c,2}", "rad/s"),
    "wo": ("observer bandwidth, both joints", r"\omega_o", "rad/s"),
    "wo1": ("observer bandwidth, joint 1", r"\omega_{o,1}", "rad/s"),
    "wo2": ("observer bandwidth, joint 2", r"\omega_{o,2}", "rad/s"),
    "b0": ("input gain b0, both joints", r"b_0", "rad/s^2/(N m)"),
    "b01": ("input gain b0, joint 1", r"b_{0,1}", "rad/s^2/(N m)"),
    "b02": ("input gain b0, joint 2", r"b_{0,2}", "rad/s^2/(N m)"),
    "wo_wc": ("bandwidth ratio: wo = ratio x wc, both joints", r"\omega_o/\omega_c", "1"),
    "b0_ratio": ("b0 = ratio x the true input gain b at theta2 = 90 deg", r"b_0/b", "1"),
    "b0_ratio1": ("b0/b of joint 1", r"b_{0,1}/b_1", "1"),
    "b0_ratio2": ("b0/b of joint 2", r"b_{0,2}/b_2", "1"),
    "payload": ("tip payload added to the scenario's", r"m_{payload}", "kg"),
    "noise": ("sensor noise std, both joints", r"\sigma_y", "rad"),
    "noise1": ("sensor noise std, joint 1", r"\sigma_{y,1}", "rad"),
    "noise2": ("sensor noise std, joint 2", r"\sigma_{y,2}", "rad"),
    "u_max": ("torque limit, both joints", r"u_{max}", "N m"),
    "u_max1": ("torque limit, joint 1", r"u_{max,1}", "N m"),
    "u_max2": ("torque limit, joint 2", r"u_{max,2}", "N m"),
    "dt": ("control period (each value compiles its own rollout)", "T", "s"),
}


def axis_help(name: str) -> str:
    """One line for ``--help``: ``"controller bandwidth, both joints (rad/s)"``."""
    what, _, unit = AXES_TABLE[name]
    return what if unit == "1" else f"{what} ({unit})"


def axis_label(name: str) -> str:
    """Math-text figure label with the unit, e.g. ``"$\\omega_c$ (rad/s)"``."""
    _, sym, unit = AXES_TABLE.get(name, (name, rf"\mathrm{{{name}}}", "1"))
    unit = r"rad/s$^2$/(N m)" if unit == "rad/s^2/(N m)" else unit
    return f"${sym}$" + ("" if unit == "1" else f" ({unit})")
