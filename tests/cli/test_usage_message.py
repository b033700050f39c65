"""tyro's usage errors become one ``qdot: error:`` line: the message between the box's title and
its first rule, joined when tyro wraps it (terminal and plain-text renderings)."""

import dataclasses
from typing import Literal

import pytest

from qdot.cli import _cli, _tyro_message
from qdot.errors import ConfigError

pytestmark = pytest.mark.fast

BOXED = ("╭─ Invalid choice ─────╮\n│ invalid choice 'bogus' for argument '--rt'. Expected one of ('iql', 'none',  │\n"
         "│ 'cql').              │\n│ ──────────── │\n│ For full helptext, run x --help │\n╰──────╯\n")
PLAIN = (" Value error   \n ------------- \n  Error parsing --beta: could not convert string to float: 'abc'  \n"
         "  -------------\n  Argument helptext:  \n      --beta FLOAT   ")


def test_message_is_the_text_between_title_and_rule():
    assert _tyro_message(BOXED) == "invalid choice 'bogus' for argument '--rt'. Expected one of ('iql', 'none', 'cql')."
    assert _tyro_message(PLAIN) == "Error parsing --beta: could not convert string to float: 'abc'"
    assert _tyro_message("") == "invalid arguments"


@dataclasses.dataclass
class Args:
    rt: Literal["iql", "none"] = "iql"
    """A choice."""
    beta: float = 3.0
    """A number."""


@pytest.mark.parametrize("argv, needles", [
    (["--rt", "bogus"], ["prog: invalid choice 'bogus'", "'--rt'", "('iql', 'none')"]),
    (["--beta", "x"], ["prog: Error parsing --beta", "'x'"]),
    (["--gamma", "1"], ["prog: Unrecognized options: --gamma"]),
])
def test_usage_errors_raise_one_config_error(argv, needles, capsys):
    with pytest.raises(ConfigError) as err:
        _cli(Args, argv, "prog")
    msg = str(err.value)
    assert "\n" not in msg and msg.endswith("(see prog --help)")
    for n in needles:
        assert n in msg
    assert capsys.readouterr().err == ""  # tyro's box is not printed


def test_good_arguments_parse():
    assert _cli(Args, ["--rt", "none", "--beta", "2"], "prog") == Args("none", 2.0)
