"""Plan files: each kind equals the Python call it describes; errors name the key."""

import numpy as np
import pytest

import ladrc_jax as lj

HEAD = 'schema = 1\nkind = "plan"\n'


def test_octagon_plan_file_is_the_octagon(tmp_path):
    plan = lj.OctagonPlan(radius=0.08, segment_time=0.4, approach_time=0.5, hold_time=0.1)
    (tmp_path / "p.toml").write_text(
        'schema = 1\nkind = "plan"\n[plan]\nkind = "octagon"\nradius = 0.08\n'
        "segment_time = 0.4\napproach_time = 0.5\nhold_time = 0.1\nalpha = 40\n"
    )
    ref = lj.load_plan(tmp_path / "p.toml", lj.ArmParams(), 1e-3)
    want = lj.octagon_reference(lj.ArmParams(), 1e-3, plan=plan, alpha=40.0)
    np.testing.assert_array_equal(ref.q, want.q)


def test_waypoint_circle_and_csv_plan_files(tmp_path):
    """Each plan kind from a file equals the Python call it describes."""
    head = 'schema = 1\nkind = "plan"\n[plan]\n'
    (tmp_path / "w.toml").write_text(
        head + 'kind = "waypoints"\npoints = [[0.0, -0.4],'
        " [0.05, -0.35]]\ndurations = [0.5]\nholds = [0.1, 0.0]\n"
        "blend_time = 0.12\n"
    )
    got = lj.load_plan(tmp_path / "w.toml", lj.ArmParams(), 1e-3)
    plan = lj.WaypointPlan([(0.0, -0.4), (0.05, -0.35)], [0.5, 0.5], [0.1, 0.0])
    np.testing.assert_array_equal(
        got.q, lj.waypoint_reference(lj.ArmParams(), 1e-3, plan, blend_time=0.12).q
    )
    (tmp_path / "c.toml").write_text(
        head + 'kind = "circle"\nradius = 0.05\nperiod = 1.0\n'
        "direction = -1\napproach_time = 0.5\nhold_time = 0\n"
    )
    got = lj.load_plan(tmp_path / "c.toml", lj.ArmParams(), 1e-3)
    want = lj.circle_reference(
        lj.ArmParams(),
        1e-3,
        lj.CirclePlan(radius=0.05, period=1.0, direction=-1, approach_time=0.5, hold_time=0.0),
    )
    np.testing.assert_array_equal(got.q, want.q)
    t = np.arange(0, 1.0001, 0.01)
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "q.csv").write_text(
        "t,q1,q2\n" + "\n".join(f"{a!r},{0.2 * a!r},{1 + 0.1 * a!r}" for a in t.tolist())
    )
    (tmp_path / "p.toml").write_text(
        head + 'kind = "csv"\nfile = "d/q.csv"\nboundary = "natural"\n'
    )
    got = lj.load_plan(tmp_path / "p.toml", lj.ArmParams(), 1e-3)
    want = lj.csv_reference(lj.ArmParams(), 1e-3, tmp_path / "d" / "q.csv", boundary="natural")
    np.testing.assert_array_equal(got.qd, want.qd)


@pytest.mark.parametrize(
    "body,pattern",
    [
        ('[plan]\nkind = "spiral"\n', r"\[plan\]\.kind must be one of 'circle', 'csv',"),
        (
            '[plan]\nkind = "waypoints"\npoints = [[0, -0.4]]\n',
            r"\[plan\]\.durations is missing",
        ),
        (
            '[plan]\nkind = "waypoints"\npoints = [[0, -0.4], [0, -0.3]]\ndurations = [1, 1, 1]\n',
            r"\[plan\]\.durations must be a list of one or 2 numbers \(s\)",
        ),
        (
            '[plan]\nkind = "waypoints"\npoints = [0, -0.4]\ndurations = [1]\n',
            r"\[plan\]\.points must be a list of N rows of 2 finite numbers \(m\)",
        ),
        ('[plan]\nkind = "circle"\ndirection = 0\n', r"\[plan\]\.direction must be 1"),
        (
            '[plan]\nkind = "csv"\nfile = "none.csv"\n',
            r"\[plan\]\.file must be an existing CSV",
        ),
        (
            '[plan]\nkind = "octagon"\nescape = "jump"\n',
            r"\[plan\]\.escape must be one of 'blend'",
        ),
        (
            '[plan]\nkind = "octagon"\nradius = 0.3\n',
            r"f.toml: \[plan\] kind 'octagon': octagon: max radius .* is out of range",
        ),
    ],
)
def test_bad_plan_files_name_the_key_type_and_unit(tmp_path, body, pattern):
    p = tmp_path / "f.toml"
    p.write_text(HEAD + body)
    with pytest.raises(lj.FileFormatError, match=pattern):
        lj.load_plan(p)


def test_every_plan_kind_is_documented():
    """Each kind of ``PLAN_KINDS`` has its section in docs/files.md."""
    from pathlib import Path

    from ladrc_jax.plan_files import PLAN_KINDS

    doc = (Path(__file__).parents[1] / "docs" / "files.md").read_text()
    missing = [k for k in PLAN_KINDS if f'kind = "{k}"' not in doc]
    assert missing == []
