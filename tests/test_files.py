"""Arm, gains and scenario files: exact round trips and messages that name the key."""

import numpy as np
import pytest
import tomllib

import ladrc_jax as lj

ARMS = [
    lj.ArmParams(),
    lj.ArmParams(m1=1.3, m2=0.4, l1=0.35, l2=0.25, payload=0.3, armature=(0.01, 0.002)),
    lj.ArmParams(
        base=(0.0412345678901, 0.0123, 0.00456, 0.0221, 2.9, 0.17),
        viscous=(0.0211, 0.0103),
        coulomb=(0.05, 0.021),
        tau_offset=(0.013, -0.007),
    ),
]


def _same(a, b):
    """Field by field, None where None, exactly equal floats elsewhere."""
    for fa, fb in zip(a, b, strict=True):
        assert (fa is None) == (fb is None)
        if fa is not None:
            np.testing.assert_array_equal(np.asarray(fa, float), np.asarray(fb, float))


@pytest.mark.parametrize("arm", ARMS)
def test_arm_round_trip(tmp_path, arm):
    p = lj.save_arm(tmp_path / "arm.toml", arm)
    back = lj.load_arm(p)
    _same(back, arm)
    text = p.read_text()
    assert "# kg m^2" in text and "schema = 1" in text
    assert tomllib.loads(text)["kind"] == "arm"
    q = np.array([[0.3, 1.1], [-1.0, 2.5]])
    np.testing.assert_array_equal(lj.mass_matrix(back, q), lj.mass_matrix(arm, q))


@pytest.mark.parametrize(
    "gains",
    [
        lj.paper_gains()[0],
        lj.paper_gains("experiment")[1],
        lj.LADRCGains(
            wc=(35.123456789012, 1 / 3), wo=(512.5, 1e-3), b0=(-20.0, 55.0), alpha=(3.5, 4.0, 1.0)
        ),
    ],
)
def test_gains_round_trip(tmp_path, gains):
    back = lj.load_gains(lj.save_gains(tmp_path / "g.toml", gains))
    assert type(back) is type(gains)
    _same(back, gains)


def test_scenario_round_trip(tmp_path):
    scen = lj.scenario(
        "corner_steps", payload=0.75, noise_std=(1e-4, 2e-4), u_max=(3.0, np.inf), seed=7
    )
    back = lj.load_scenario(lj.save_scenario(tmp_path / "s.toml", scen, seed=7))
    for f in lj.Scenario._fields:
        np.testing.assert_array_equal(np.asarray(getattr(back, f)), np.asarray(getattr(scen, f)))


def test_scenario_file_starts_from_a_named_one(tmp_path):
    (tmp_path / "s.toml").write_text(
        'schema = 1\nkind = "scenario"\n[scenario]\nname = "edge_steps"\npayload = 1.5\n'
    )
    s = lj.load_scenario(tmp_path / "s.toml")
    ref = lj.scenario("edge_steps", payload=1.5)
    np.testing.assert_array_equal(s.dist_t, ref.dist_t)
    assert float(s.payload) == 1.5


HEAD = {
    "arm": 'schema = 1\nkind = "arm"\n',
    "gains": 'schema = 1\nkind = "gains"\n',
    "scenario": 'schema = 1\nkind = "scenario"\n',
}
ARM_OK = "[arm]\nm1 = 0.85\nm2 = 0.15\nl1 = 0.3\nl2 = 0.2\n"


@pytest.mark.parametrize(
    "kind,body,pattern",
    [
        (
            "arm",
            ARM_OK.replace("0.85", '"abc"'),
            r"f.toml: \[arm\]\.m1 must be a positive number \(kg\), got 'abc'",
        ),
        (
            "arm",
            ARM_OK.replace("m1 = 0.85\n", ""),
            r"\[arm\]\.m1 is missing; it must be a positive",
        ),
        (
            "arm",
            ARM_OK + "armature = [0.1]\n",
            r"\[arm\]\.armature must be a list of 2 non-negative numbers \(kg m\^2\), got \[0.1\]",
        ),
        ("arm", ARM_OK + "mass = 3\n", r"\[arm\]\.mass is not allowed; allowed keys: m1, m2"),
        (
            "arm",
            ARM_OK + "[friction]\nviscous = [-1, 0]\n",
            r"\[friction\]\.viscous must be a list of 2 non-negative numbers \(N m s/rad\)",
        ),
        (
            "arm",
            ARM_OK + "[base]\nm11 = 1\n",
            r"\[base\]\.m11_c is missing; it must be a finite"
            r" number \(kg m\^2\)",
        ),
        (
            "arm",
            ARM_OK + "[base]\nm11 = 0.1\nm11_c = 0.5\nm12 = 0\nm22 = 0.1\na4 = 1\na5 = 1\n",
            r"f.toml: \[base\]: ArmParams.base=.* positive definite",
        ),
        ("arm", "[arm]\n", r"f.toml: schema must be the integer 1, got nothing"),
        ("arm", ARM_OK + "m2 = 1\n", r"f.toml: not valid TOML"),
        (
            "gains",
            "[ladrc]\nwc = [35, 30]\nwo = [500, 500]\n",
            r"\[ladrc\]\.b0 is missing; it must be a list of 2 finite numbers \(rad/s\^2 per N m\)",
        ),
        (
            "gains",
            "[pid]\nkp = [1, 1]\nki = [1, 1]\nkd = [1, true]\n",
            r"\[pid\]\.kd must be a list of 2 non-negative numbers \(N m s/rad\), got \[1, True\]",
        ),
        (
            "gains",
            "[ladrc]\nwc = [1, 1]\nwo = [1, 1]\nb0 = [1, 1]\n[pid]\n",
            r"exactly one of the tables \[ladrc\], \[pid\]",
        ),
        (
            "gains",
            "[ladrc]\nwc = [1, 1]\nwo = [1, 1]\nb0 = [1, 1]\nalpha = [1, 1, 5]\n",
            r"f.toml: \[ladrc\]: LADRCGains.alpha=.*Hurwitz",
        ),
        ("scenario", '[scenario]\nname = "windy"\n', r"\[scenario\]\.name must be one of"),
        ("scenario", "[scenario]\ndist_t = [1.0]\n", r"dist_t, dist_len and dist_amp go together"),
        (
            "scenario",
            "[scenario]\nu_max = [0, 1]\n",
            r"\[scenario\]\.u_max must be a list of 2 positive numbers \(N m, inf = off\)",
        ),
    ],
)
def test_bad_files_name_the_key_type_and_unit(tmp_path, kind, body, pattern):
    p = tmp_path / "f.toml"
    p.write_text(("" if body.startswith("[arm]\n") and body == "[arm]\n" else HEAD[kind]) + body)
    load = {
        "arm": lj.load_arm,
        "gains": lj.load_gains,
        "scenario": lj.load_scenario,
    }[kind]
    with pytest.raises(lj.FileFormatError, match=pattern):
        load(p)


def test_wrong_kind_is_named(tmp_path):
    p = lj.save_gains(tmp_path / "g.toml", lj.paper_gains()[0])
    with pytest.raises(lj.FileFormatError, match=r"g.toml: kind must be 'arm'.*got 'gains'"):
        lj.load_arm(p)


def test_save_refuses_a_batch(tmp_path):
    g = lj.paper_gains()[0]
    batch = g._replace(wc=np.ones((3, 2)))
    with pytest.raises(ValueError, match=r"LADRCGains.wc: shape \(3, 2\) .*expected \(2,\)"):
        lj.save_gains(tmp_path / "g.toml", batch)
    assert not (tmp_path / "g.toml").exists()
