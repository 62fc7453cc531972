"""Waypoints, circle and CSV references against the octagon, analytic paths and splines."""

import numpy as np
import pytest

import ladrc_jax as lj

ARM = lj.ArmParams()
DT = 1e-3


def test_waypoints_through_the_octagon_are_the_octagon():
    """The octagon as waypoints (approach, 8 edges, final hold) gives the same reference."""
    plan = lj.OctagonPlan(approach_time=0.4, segment_time=0.3, hold_time=0.2)
    v = plan.vertices()
    pts = np.concatenate([v, v[:1]])
    wp = lj.WaypointPlan(points=pts, durations=[0.4] + [0.3] * 8, holds=[0.0] * 8 + [0.2])
    got = lj.waypoint_reference(ARM, DT, wp, start_ramp=plan.start_ramp)  # same time warp
    want = lj.octagon_reference(ARM, DT, plan=plan)
    np.testing.assert_allclose(got.q, want.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.qdd, want.qdd, rtol=0, atol=1e-9)


def test_waypoint_holds_and_a_regular_start():
    """Holds keep the tip at rest at the waypoint; a start off the singular set needs no
    escape: CLIK from the inverse kinematics, tip on the path from t = 0."""
    start, a, b = (0.1, -0.3), (0.15, -0.35), (0.05, -0.25)
    wp = lj.WaypointPlan(points=[a, b], durations=[0.5, 0.4], holds=[0.3, 0.1], start=start)
    r = lj.waypoint_reference(ARM, DT, wp)
    t = np.asarray(r.t)
    assert t[-1] == pytest.approx(1.3)
    hold = (t > 0.51) & (t < 0.79)
    np.testing.assert_allclose(
        np.asarray(r.x)[hold], np.broadcast_to(a, (hold.sum(), 2)), atol=1e-12
    )
    np.testing.assert_allclose(np.asarray(r.qd)[hold], 0.0, atol=1e-8)  # CLIK residual
    tip = np.asarray(lj.forward_kinematics(ARM, r.q))
    np.testing.assert_allclose(tip, np.asarray(r.x), atol=1e-9)
    np.testing.assert_allclose(r.q[0], lj.inverse_kinematics(ARM, np.array(start), 1), atol=1e-12)


def test_circles_of_nearby_lengths_keep_their_own_samples(monkeypatch):
    """The path tables run over a padded length (``limits.padded_steps``) and are cut back:
    each reference is bit for bit the one computed at exactly its own length."""
    plans = [lj.CirclePlan(turns=0.5, approach_time=0.5, hold_time=h) for h in (0.0, 0.05)]
    padded = [lj.circle_reference(ARM, DT, p, start_ramp=0.2) for p in plans]
    monkeypatch.setattr(lj.trajectories, "padded_steps", lambda n: n)
    for p, got in zip(plans, padded, strict=True):
        want = lj.circle_reference(ARM, DT, p, start_ramp=0.2)
        assert got.t.shape == want.t.shape
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_circles_share_one_path_program():
    """The path tables of a circle are one compiled program per padded length: a circle of
    another radius, period and length that pads to the same length compiles nothing new
    for them."""
    from ladrc_jax.trajectories import _path_program

    first = lj.CirclePlan(turns=0.5, approach_time=0.5, hold_time=0.01)
    lj.circle_reference(ARM, DT, first)
    size = _path_program._cache_size()
    lj.circle_reference(ARM, DT, first._replace(radius=0.08, period=3.0, hold_time=1.01))
    assert _path_program._cache_size() == size


def test_circle_is_round_and_timed():
    plan = lj.CirclePlan(
        radius=0.08, period=2.0, turns=1.5, approach_time=1.0, hold_time=0.2, direction=-1
    )
    r = lj.circle_reference(ARM, DT, plan)
    t, x, xd = np.asarray(r.t), np.asarray(r.x), np.asarray(r.xd)
    assert t[-1] == pytest.approx(plan.duration())
    on = (t >= 1.0) & (t <= 4.0)
    np.testing.assert_allclose(np.hypot(*(x[on] - plan.center).T), 0.08, rtol=1e-12)
    # rest-to-rest quintic in the angle: peak speed 1.875 times the mean, half way round
    mid = int(np.argmin(np.abs(t - 2.5)))
    mean = 0.08 * 2 * np.pi * 1.5 / 3.0
    assert np.hypot(*xd[mid]) == pytest.approx(1.875 * mean, rel=1e-9)
    rel = x[mid] - plan.center
    assert rel[0] * xd[mid, 1] - rel[1] * xd[mid, 0] < 0  # clockwise
    np.testing.assert_allclose(np.gradient(x, DT, axis=0)[1:-1], xd[1:-1], atol=1e-5)
    tip = np.asarray(lj.forward_kinematics(ARM, r.q))
    assert np.abs(tip - x)[200:].max() < 1e-7  # after the smooth escape from A
    assert np.abs(np.diff(np.asarray(r.qdd), axis=0)).max() < 1.0


@pytest.mark.parametrize(
    "make,pattern",
    [
        (
            lambda: lj.waypoint_reference(ARM, DT, lj.WaypointPlan([(0.0, -0.49)], [1.0])),
            "waypoints: max radius",
        ),
        (
            lambda: lj.waypoint_reference(
                ARM, DT, lj.WaypointPlan([(0.0, -0.2), (0.0, -0.09)], [1.0, 1.0])
            ),
            "min radius",
        ),
        (
            lambda: lj.waypoint_reference(ARM, DT, lj.WaypointPlan([(0.0, -0.4)], [0.0])),
            "waypoints.durations",
        ),
        (lambda: lj.circle_reference(ARM, DT, lj.CirclePlan(radius=0.25)), "circle.*max radius"),
        (lambda: lj.circle_reference(ARM, DT, lj.CirclePlan(direction=2)), "circle.direction"),
    ],
)
def test_paths_outside_the_workspace_are_refused(make, pattern):
    with pytest.raises(ValueError, match=pattern):
        make()


def _write(path, header, rows):
    path.write_text(
        ",".join(header)
        + "\n"
        + "\n".join(",".join(repr(float(v)) for v in r) for r in rows)
        + "\n"
    )
    return path


def test_csv_joint_samples_resampled_with_derivatives(tmp_path):
    """Joint samples every 10 ms of a smooth motion: the spline's value, velocity and
    acceleration at 1 ms against the analytic ones; x, xd from the kinematics."""
    ts = np.arange(0.0, 2.0 + 1e-9, 0.01)
    q = np.stack([0.3 * np.sin(2 * ts), 1.0 + 0.2 * ts**2 * (3 - ts)], -1)
    p = _write(tmp_path / "q.csv", ("t", "q1", "q2"), np.column_stack([ts + 5.0, q]))
    r = lj.csv_reference(ARM, DT, p, boundary="not-a-knot")
    t = np.asarray(r.t)
    assert t.shape == (2001,) and t[0] == 0.0
    qd = np.stack([0.6 * np.cos(2 * t), 0.2 * (6 * t - 3 * t**2)], -1)
    qdd = np.stack([-1.2 * np.sin(2 * t), 0.2 * (6 - 6 * t)], -1)
    np.testing.assert_allclose(r.q[:, 0], 0.3 * np.sin(2 * t), atol=2e-8)
    np.testing.assert_allclose(r.qd, qd, atol=2e-5)
    np.testing.assert_allclose(r.qdd[10:-10], qdd[10:-10], atol=5e-3)
    np.testing.assert_allclose(r.x, lj.forward_kinematics(ARM, r.q), atol=1e-15)
    np.testing.assert_allclose(
        np.gradient(np.asarray(r.x), DT, axis=0)[1:-1], np.asarray(r.xd)[1:-1], atol=1e-5
    )


def test_csv_cartesian_samples_of_the_octagon(tmp_path):
    """Cartesian samples of the octagon path every 1 ms: the spline reproduces the
    samples, and CLIK with the singular-start escape gives the octagon's joint reference
    (the octagon at its own timing: csv plans take no start ramp)."""
    plan = lj.OctagonPlan(approach_time=0.4, segment_time=0.3, hold_time=0.2, start_ramp=0.0)
    want = lj.octagon_reference(ARM, DT, plan=plan)
    x = np.asarray(want.x)
    p = _write(tmp_path / "x.csv", ("t", "x", "y"), np.column_stack([want.t, x]))
    r = lj.csv_reference(ARM, DT, p)
    np.testing.assert_allclose(r.x, x, atol=1e-15)
    np.testing.assert_allclose(r.q, want.q, atol=5e-6)


@pytest.mark.parametrize(
    "text,pattern",
    [
        ("t,x\n0,0\n1,1\n2,2\n3,3\n", r"columns \['t', 'x'\] are not allowed"),
        ("t,q1,q2\n0,0,0\n1,1,1\n", "2 rows is too short"),
        ("t,q1,q2\n0,0,0\n1,1,1\n0.5,1,1\n2,1,1\n", "t is not strictly increasing at row 4"),
        ("t,q1,q2\n0,0,0\n1,nan,1\n2,1,1\n3,1,1\n", "row 3 is not finite"),
        ("t,q1,q2\n0,0,0\n1,a,1\n2,1,1\n3,1,1\n", "row 3 is not allowed; expected 3 numbers"),
    ],
)
def test_bad_csv_names_the_problem(tmp_path, text, pattern):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=pattern):
        lj.csv_reference(ARM, DT, p)


def test_circle_with_a_start_ramp_is_the_circle_delayed():
    """start_ramp on a circle: the reference starts at rest and, once the escape is over,
    is the unwarped circle delayed by start_ramp / 2."""
    plan = lj.CirclePlan(period=1.0, approach_time=0.6, hold_time=0.1)
    warped = lj.circle_reference(ARM, DT, plan, start_ramp=0.2)
    plain = lj.circle_reference(ARM, DT, plan)
    assert warped.t.shape[0] == plain.t.shape[0] + 100
    np.testing.assert_allclose(np.asarray(warped.qd[0]), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(warped.q[250:]), np.asarray(plain.q[150:]), atol=1e-9)
    np.testing.assert_allclose(np.asarray(warped.x[250:]), np.asarray(plain.x[150:]), atol=1e-12)


def test_csv_refuses_a_start_ramp(tmp_path):
    p = tmp_path / "x.csv"
    _write(p, ("t", "x", "y"), [(k * 0.1, 0.1, -0.3 - 0.01 * k) for k in range(5)])
    with pytest.raises(ValueError, match="start_ramp"):
        lj.csv_reference(ARM, DT, p, start_ramp=0.2)
