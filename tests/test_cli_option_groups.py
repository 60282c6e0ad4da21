"""Options that several commands share are declared once, as a group (cli/option_groups.py):
typer sees the group's options in the command's place for it, the command one record."""

from __future__ import annotations

from typing import Annotated

import typer
from typer.testing import CliRunner

from smarla_logs.cli.common import SmarlaTyper
from smarla_logs.cli.option_groups import OptionGroup


def pair(
    left: Annotated[int, typer.Option(help="the left one")] = 1,
    right: Annotated[int, typer.Option(help="the right one")] = 2,
) -> tuple[int, int]:
    if left > right:
        raise typer.BadParameter("left must not pass right", param_hint="'--left'")
    return left, right


PAIR = OptionGroup(pair)
RIGHT_ONLY = OptionGroup(pair, leave_out=("left",))


def app_with(command) -> SmarlaTyper:
    app = SmarlaTyper()
    app.command()(command)
    app.command("other")(lambda: None)  # two commands: invoked by name
    return app


def test_a_command_gets_the_groups_record_and_typer_its_options_in_place() -> None:
    got = {}

    def measure(name: Annotated[str, typer.Argument()], both=PAIR, last: int = 0) -> None:
        got.update(name=name, both=both, last=last)

    app = app_with(measure)
    runner = CliRunner()
    done = runner.invoke(app, ["measure", "x", "--right", "5", "--last", "3"])
    assert done.exit_code == 0, done.output
    assert got == {"name": "x", "both": (1, 5), "last": 3}
    shown = runner.invoke(app, ["measure", "--help"], terminal_width=100).output
    assert shown.index("--left") < shown.index("--right") < shown.index("--last")
    refused = runner.invoke(app, ["measure", "x", "--left", "9"])
    assert refused.exit_code == 2 and "left must not pass right" in refused.output


def test_a_group_can_leave_options_out_and_they_keep_their_defaults() -> None:
    got = {}

    def measure(both=RIGHT_ONLY) -> None:
        got["both"] = both

    app = app_with(measure)
    assert CliRunner().invoke(app, ["measure", "--right", "4"]).exit_code == 0
    assert got["both"] == (1, 4)
    assert CliRunner().invoke(app, ["measure", "--left", "0"]).exit_code == 2  # not an option


def test_the_command_stays_a_plain_function() -> None:
    def measure(both=PAIR) -> tuple:
        return both

    app = app_with(measure)
    assert app.registered_commands[0].callback is not measure  # typer's sees the options
    assert measure(both=(3, 4)) == (3, 4)  # the module's name is the function as written
