"""The parser's building blocks: value types at the edges of their ranges, one-line errors
with exit status 2, defaults shown in help, and the ``--out`` rules."""

import argparse
import math

import pytest

from ladrc_jax import cli_args as ca

EDGES = {  # type: (accepted, refused)
    "positive_float": (["1e-300", "2", "1e300"], ["0", "-1e-300", "inf", "nan", "x"]),
    "nonneg_float": (["0", "-0", "1e300"], ["-1e-300", "inf", "nan", "x"]),
    "nonzero_float": (["-1", "1e-300"], ["0", "-0", "inf", "-inf", "nan"]),
    "finite_float": (["-1e300", "0", "1e300"], ["inf", "-inf", "nan", "1e400", ""]),
}


@pytest.mark.parametrize("name", sorted(EDGES))
def test_float_types_accept_and_refuse_at_the_edges(name):
    parse = getattr(ca, name)
    ok, bad = EDGES[name]
    for text in ok:
        assert parse(text) == float(text)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError, match="out of range|invalid float"):
            parse(text)
    assert math.isfinite(parse(ok[0]))


def test_int_at_least():
    parse = ca.int_at_least(2)
    assert parse("2") == 2 and parse("40") == 40
    for text in ("1", "-3", "2.5", "two"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)


def test_parser_errors_are_one_line_with_status_2_and_help_shows_defaults(capsys):
    p = ca.Parser(prog="x")
    p.add_argument("--dt", type=ca.positive_float, default=1e-3, help="control period (s)")
    ca.out_options(p, "x_out")
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["--dt", "0"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["x: error: argument --dt: 0 is out of range; allowed (0, inf)"]
    text = p.format_help()
    assert "control period (s) (default: 0.001)" in " ".join(text.split())
    assert p.parse_args([]).out.name == "x_out"


def test_prepare_out_refuses_files_and_non_empty_directories(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(ca.UsageError, match="not a writable directory"):
        ca.prepare_out(tmp_path / "file", force=True)
    full = tmp_path / "full"
    full.mkdir()
    (full / "a").write_text("")
    with pytest.raises(ca.UsageError, match="--force"):
        ca.prepare_out(full, force=False)
    assert ca.prepare_out(full, force=True) == full
    assert ca.prepare_out(full, force=False, resume=True) == full
    assert ca.prepare_out(tmp_path / "new" / "dir", force=False).is_dir()
