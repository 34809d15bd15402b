"""Every `quadopt SUBCOMMAND --help` ends with examples, and every example there is a command line
the parser accepts (so the help cannot drift from the options it documents)."""

import argparse
import re
import shlex

import pytest

from quadopt.cli import build_parser


def _subparsers(parser, prefix=()):
    """(words, parser) for every sub-command, nested ones (`model show`) included."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name), sub
                yield from _subparsers(sub, (*prefix, name))


COMMANDS = list(_subparsers(build_parser()))


def _examples(help_text: str) -> list:
    """The `quadopt ...` lines of the help's examples section (a comment follows after 2+ spaces)."""
    _, _, tail = help_text.partition("\nexample")
    return [shlex.split(re.split(r"\s{2,}", line.strip())[0])[1:] for line in tail.splitlines()
            if line.strip().startswith("quadopt ")]


def test_every_subcommand_is_covered():
    names = {" ".join(w) for w, _ in COMMANDS}
    assert {"models", "model", "model show", "simulate", "solve", "list", "track", "lqr", "export-c",
            "calibrate", "sweep", "bench", "cache"} <= names


@pytest.mark.parametrize("words,sub", COMMANDS, ids=[" ".join(w) for w, _ in COMMANDS])
def test_help_has_examples_that_parse(words, sub):
    examples = _examples(sub.format_help())
    assert examples, f"`quadopt {' '.join(words)} --help` has no example"
    for argv in examples:
        assert argv[:len(words)] == list(words), argv  # an example of this command
        args = build_parser().parse_args(argv)  # a usage error exits 2 (SystemExit): the test fails
        assert callable(args.handler)


def test_the_top_level_examples_parse():
    examples = _examples(build_parser().format_help())
    assert len(examples) >= 5
    for argv in examples:
        build_parser().parse_args(argv)
