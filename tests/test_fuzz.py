"""Fuzzing the public API and the command-line parsers (hypothesis, fixed seed).

Every outcome must be one of: a finite result; a result flagged diverged whose error metrics
are inf (null in JSON); an ``InputError`` (a ValueError, or TypeError) whose one-line message
names the field. Never a NaN metric, another exception (a raw JAX or NumPy error) or a hang.
``derandomize`` fixes the examples, so a failure reproduces on every run.
"""

import contextlib
import functools
import io
import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import ladrc_jax as lj  # noqa: E402
from ladrc_jax.io import json_safe  # noqa: E402

FUZZ = settings(
    derandomize=True,
    deadline=None,
    database=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
PLAN = lj.OctagonPlan(approach_time=0.2, segment_time=0.1, hold_time=0.0)
DT = 0.01
REF = lj.octagon_reference(lj.ArmParams(), dt=DT, plan=PLAN)
LAD, PID = lj.paper_gains("simulation")

SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-300, 1e300, 5e-324]
number = st.one_of(st.sampled_from(SPECIAL), st.floats(-1e4, 1e4, allow_nan=False))
positive = st.one_of(st.sampled_from(SPECIAL), st.floats(1e-3, 1e4))


def values(element=number, usual=(2,)):
    """An array of the ``usual`` shape (often), of another shape, or junk."""
    shapes = st.sampled_from([usual] * 4 + [(), (2,), (1,), (3,), (2, 2), (0,)])
    return st.one_of(
        shapes.flatmap(
            lambda s: st.lists(element, min_size=int(np.prod(s)), max_size=int(np.prod(s))).map(
                lambda v, s=s: np.asarray(v, float).reshape(s)
            )
        ),
        st.sampled_from(["abc", None, [1.0, "x"], {"a": 1}]),
    )


def refused(exc: Exception, *names: str) -> None:
    """The exception is an InputError with a one-line message naming one of ``names``."""
    assert isinstance(exc, lj.InputError), f"{type(exc).__name__}: {exc}"
    msg = str(exc)
    assert "\n" not in msg and any(n in msg for n in names), msg


def check_outcome(out: lj.Trajectory) -> None:
    m = lj.tracking_metrics(out)
    assert not any(
        isinstance(v, float) and math.isnan(v) for k, v in m.items() if k != "diverged_time_s"
    ), m
    errors = [v for k, v in m.items() if k.endswith(("_m", "_rad", "_Nm", "_m_s"))]
    if m["diverged"]:
        assert all(json_safe(v) is None for v in errors) and m["diverged_time_s"] is not None
    else:
        assert all(math.isfinite(v) for v in errors) and m["diverged_time_s"] is None
    for name in ("q", "qd", "y", "u", "x", "eso", "f_true"):  # arrays stay finite
        assert np.all(np.isfinite(np.asarray(getattr(out, name)))), name


def _simulate(arm=lj.ArmParams(), gains=LAD, ref=REF, scen=None, **kw):
    return lj.simulate(arm, gains, ref, scen, dt=DT, **kw)


@FUZZ
@given(field=st.sampled_from(lj.ArmParams._fields), data=st.data())
def test_arm_params(field, data):
    value = data.draw(values(positive, (2,) if field == "armature" else ()))
    arm = lj.ArmParams()._replace(**{field: value})
    try:
        lj.check_arm(arm)
    except Exception as exc:  # noqa: BLE001 - the outcome is what is tested
        return refused(exc, f"ArmParams.{field}")
    check_outcome(_simulate(arm=arm))


@FUZZ
@given(kind=st.sampled_from(["ladrc", "pid"]), data=st.data())
def test_gains(kind, data):
    base = LAD if kind == "ladrc" else PID
    field = data.draw(st.sampled_from(type(base)._fields))
    gains = base._replace(**{field: data.draw(values(positive))})
    try:
        lj.check_gains(gains)
    except Exception as exc:  # noqa: BLE001
        return refused(exc, f"{type(base).__name__}.{field}")
    try:
        out = _simulate(gains=gains, eso="euler")  # any Hurwitz alpha
    except Exception as exc:  # noqa: BLE001
        return refused(exc, "alpha")
    check_outcome(out)


SCENARIO_FIELDS = [f for f in lj.Scenario._fields if f not in ("dist_t", "dist_len", "dist_amp")]


@FUZZ
@given(
    name=st.sampled_from(lj.SCENARIOS),
    field=st.sampled_from(SCENARIO_FIELDS + ["pulse"]),
    data=st.data(),
)
def test_scenarios(name, field, data):
    if field == "pulse":  # one pulse, any values: the table keeps K = 1
        over = {
            "dist_t": [data.draw(number)],
            "dist_len": [data.draw(number)],
            "dist_amp": [[data.draw(number), data.draw(number)]],
        }
    else:
        usual = dict(lj.scenarios.FIELD_SHAPES)[field]
        over = {field: data.draw(values(positive, usual))}
    try:
        scen = lj.scenario(name, plan=PLAN, **over)
    except Exception as exc:  # noqa: BLE001
        return refused(exc, *(f"Scenario.{f}" for f in over))
    if name in ("corner_steps", "edge_steps") and "dist_t" not in over:
        scen = scen._replace(
            dist_t=scen.dist_t[:1], dist_len=scen.dist_len[:1], dist_amp=scen.dist_amp[:1]
        )
    if np.shape(scen.dist_t) == (0,):
        scen = scen._replace(dist_t=np.zeros(1), dist_len=np.zeros(1), dist_amp=np.zeros((1, 2)))
    check_outcome(_simulate(scen=scen))


@FUZZ
@given(field=st.sampled_from(lj.OctagonPlan._fields), data=st.data())
def test_plans(field, data):
    value = data.draw(
        values(
            st.one_of(st.sampled_from(SPECIAL), st.floats(-0.5, 0.5)),
            (2,) if field == "center" else (),
        )
    )
    plan = PLAN._replace(**{field: value})
    try:
        ref = lj.octagon_reference(lj.ArmParams(), dt=DT, plan=plan)
    except Exception as exc:  # noqa: BLE001
        return refused(exc, f"plan.{field}", "octagon", "steps")
    lj.check_reference(ref)


@FUZZ
@given(
    kw=st.fixed_dictionaries(
        {},
        optional={
            "alpha": number,
            "delta": number,
            "c2": number,
            "margin": number,
            "dt": st.one_of(st.sampled_from(SPECIAL + [0.05, 0.02]), st.floats(1e-3, 0.06)),
        },
    )
)
def test_planner_arguments(kw):
    try:
        ref = lj.octagon_reference(lj.ArmParams(), plan=PLAN, **kw)
    except Exception as exc:  # noqa: BLE001
        return refused(exc, *kw, "octagon")
    lj.check_reference(ref)


@FUZZ
@given(
    field=st.sampled_from(lj.Reference._fields),
    index=st.integers(0, 10),
    value=st.sampled_from([math.nan, math.inf, -math.inf]),
    cut=st.sampled_from([None, 0, 1, 5]),
)
def test_references(field, index, value, cut):
    a = np.array(getattr(REF, field))
    if cut is not None:
        a = a[:cut]
    elif a.ndim == 2:
        a[index, index % 2] = value
    else:
        a[index] = value
    ref = REF._replace(**{field: a})
    try:
        out = _simulate(ref=ref)
    except Exception as exc:  # noqa: BLE001
        return refused(exc, "Reference.", "dt=")  # a cut field: the others' shapes differ
    check_outcome(out)


@settings(FUZZ, max_examples=25)
@given(
    kw=st.fixed_dictionaries(
        {},
        optional={
            "integrator": st.sampled_from(["rk4", "euler", "semi_implicit", "rk45", ""]),
            "eso": st.sampled_from(["zoh", "euler", "euler_delayed", "exact"]),
            "substeps": st.one_of(st.integers(-2, 3), st.sampled_from([1.5, "2", None])),
            "diverge_threshold": st.sampled_from(SPECIAL + [0.05, 3.0]),
        },
    )
)  # static: one compile each
def test_simulate_options(kw):
    try:
        out = _simulate(**kw)
    except Exception as exc:  # noqa: BLE001
        return refused(exc, *kw)
    check_outcome(out)


AXIS_TEXT = st.one_of(
    st.builds(
        lambda n, a, b, k, sp: f"{n}={sp}{a}:{b}:{k}",
        st.sampled_from(
            ["wc", "wo", "b0", "wc1", "payload", "noise", "u_max", "dt", "wo_wc", "bogus"]
        ),
        st.sampled_from(["1", "0", "-1", "1e-300", "nan", "inf", "200", "x", ""]),
        st.sampled_from(["1", "200", "1e300", "inf", "nan", "0.01"]),
        st.sampled_from(["1", "2", "0", "-3", "1.5", "100000000", "x"]),
        st.sampled_from(["", "lin:", "log:", "cubic:"]),
    ),
    st.builds(
        lambda n, vs: f"{n}={','.join(vs)}",
        st.sampled_from(["wc", "dt", "u_max", "payload"]),
        st.lists(st.sampled_from(["1", "0.001", "-1", "nan", "inf", "", "a"]), max_size=4),
    ),
    st.text(max_size=20),
)


@FUZZ
@given(spec=AXIS_TEXT)
def test_sweep_axes(spec):
    from tuning.sweep import parse_axis

    try:
        axis = parse_axis(spec)
    except Exception as exc:  # noqa: BLE001
        return refused(exc, "grid", "axis", "points")
    assert axis.values.ndim == 1 and axis.values.size >= 1
    assert np.all(np.isfinite(axis.values)) or axis.name.startswith("u_max")


@functools.cache
def _parser():
    from ladrc_jax.cli import build_parser

    return build_parser()  # parsing leaves it unchanged: one for every example


def _parse(argv):
    try:
        return _parser().parse_args(argv)
    except SystemExit as exc:
        assert exc.code == 2
        return None


ARG = st.sampled_from(["1", "0", "-1", "1e-300", "nan", "inf", "abc", "0.05", "1e-9", "2.5"])


@FUZZ
@given(
    command=st.sampled_from(["simulate", "demo", "analyze", "sweep", "tune"]),
    opts=st.lists(
        st.tuples(
            st.sampled_from(
                [
                    "--dt",
                    "--wc",
                    "--wo",
                    "--b0",
                    "--kp",
                    "--payload",
                    "--armature",
                    "--seed",
                    "--iterations",
                    "--lr",
                    "--segment-time",
                    "--steady-start",
                    "--chunk",
                    "--theta2",
                    "--scenario",
                    "--grid",
                ]
            ),
            st.lists(ARG, min_size=0, max_size=3),
        ),
        max_size=4,
    ),
)
def test_cli_parsers(command, opts):
    argv = [command] + [x for o, vs in opts for x in (o, *vs)]
    with contextlib.redirect_stderr(io.StringIO()) as buf:
        args = _parse(argv)
    err = buf.getvalue()
    if args is None:
        assert len(err.strip().splitlines()) == 1 and "error:" in err, err
        return
    for key, v in vars(args).items():  # what the parsers let through is finite
        for x in np.atleast_1d(np.asarray(v, dtype=object)).ravel():
            if isinstance(x, float) and key not in ("u_max",):
                assert math.isfinite(x), (key, x)
