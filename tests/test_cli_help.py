"""Every ``--help`` parses and lists the valid names and the defaults.

Generic over the parser, so that a new subcommand or option is checked without a new test.
"""

import argparse

import pytest

from ladrc_jax.cli import build_parser, main
from ladrc_jax.scenarios import descriptions

PARSER = build_parser()
SUBPARSERS = next(a for a in PARSER._actions if isinstance(a, argparse._SubParsersAction))
COMMANDS = sorted(SUBPARSERS.choices)


def _options(parser):
    return [
        a
        for a in parser._actions
        if a.option_strings and not isinstance(a, (argparse._HelpAction, argparse._VersionAction))
    ]


def test_every_command_is_listed_with_a_summary(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert {"demo", "simulate", "analyze"} <= set(COMMANDS)
    helps = {a.dest: a.help for a in SUBPARSERS._choices_actions}
    for cmd in COMMANDS:
        assert cmd in text and helps.get(cmd), cmd


@pytest.mark.parametrize("command", COMMANDS)
def test_help_lists_choices_and_defaults(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # unwrapped
    parser = SUBPARSERS.choices[command]
    formatter = parser._get_formatter()
    for action in _options(parser):
        name = action.option_strings[-1]
        assert action.help, f"{command} {name} has no help text"
        expanded = formatter._expand_help(action)
        assert " ".join(expanded.split()) in text
        if action.default not in (None, False, argparse.SUPPRESS):
            assert "default" in expanded, f"{command} {name}: default {action.default!r} unsaid"
        for choice in action.choices or ():
            assert str(choice) in text, f"{command} {name}: choice {choice!r} not listed"
        if action.dest in ("scenario", "scenarios"):
            for scen, what in descriptions().items():
                assert f"{scen} {what}" in text, f"{command}: scenario {scen} unexplained"
        if action.dest == "out":
            assert "--force" in text
