"""The command's words for what a message names: the one translation from a setting's api name
(base/words.py's Named) to the option or argument of the command that runs, read from that
command's own parameters (its `train` is `--train`, its `logs` LOGS, `compare`'s `train`
TRAIN), so a message the api words as `allow_training_episodes=True` says
`--allow-training-episodes` here; and the parser's own complaints in plain words, not
click's ("'x' is not a valid integer.")."""

from __future__ import annotations

import re

from ..base.words import Named, in_words, message_of

_running: dict[str, object] = {"command": None}  # the click command of this run


def running(command) -> None:
    """`command` (a click command) is the one whose options messages name from now on."""
    _running["command"] = command


def option_of(name: str, command=None) -> str:
    """The word of `command` (default: the running one) for the api's setting `name`: the
    option of that name (`--false-alarm-rate`), or the argument (its metavar, else its name in
    capitals); a setting it has no option for, where it takes a model's own (`--set`), is one
    of those; else the option by the setting's name, as every command names one."""
    params = getattr(command or _running["command"], "params", None) or []
    for param in params:
        if param.name != name:
            continue
        if param.param_type_name == "argument":
            return getattr(param, "metavar", None) or name.upper()
        longs = [opt for opt in param.opts if opt.startswith("--")]
        return (longs or param.opts)[0]
    if any(param.name == "own" for param in params):
        return f"--set {name}"
    return "--" + name.replace("_", "-")


def option_words(named: Named, *, via_set=(), command=None) -> str:
    """`named` as the command line gives it: `--d 0.5`, `--allow-training-episodes` (a flag
    on), `--model smarla`; a model's own setting, or one in `via_set` (given by --set),
    `--set c=2.0`."""
    option = f"--set {named.name}" if named.name in via_set else option_of(named.name, command)
    if not named.has_value or named.value is True:
        return option
    value = named.value
    if isinstance(value, list | tuple):
        value = " ".join(str(item) for item in value)
    if option.startswith("--set "):
        return f"{option}={value}"
    return f"{option} {value}"


def said(text, *, via_set=(), command=None) -> str:
    """A message (a Worded one, or plain text) in the words of `command` (default: the
    running one); `via_set`: the settings it was given by --set."""
    return in_words(text, lambda named: option_words(named, via_set=via_set, command=command))


def reason_of(exc) -> str:
    """An error's message in the command's words (str(exc) where it names no setting)."""
    return said(message_of(exc))


# click's words for a value its types refuse (typer checks values with them)
_CHOICE = re.compile(r"^(?P<given>.*) is not one of (?P<choices>.*?)\.?$")
_NOT_A = re.compile(r"^(?P<given>.+) is not a valid (?P<kind>int|integer|float)(?: range)?\.$")
_OUT_OF_RANGE = re.compile(r"^(?P<given>\S+) is not in the range (?P<range>\S*x\S*)\.$")
_RANGE = re.compile(r"^(?:(?P<low>[^<>=x]+)(?P<low_op><=?))?x(?:(?P<high_op>[<>]=?)(?P<high>.+))?$")


def plain_reason(exc) -> str:
    """A usage error's message without click's wording ("'x' is not a valid integer.", "0
    is not in the range x>=1.", "'q' is not one of 'a', 'b'."): the value and what was
    expected, as the project's own checks say it."""
    text = exc.message
    not_a = _NOT_A.match(text)
    if not_a:
        kind = "number" if not_a["kind"] == "float" else "whole number"
        return f"{not_a['given']} is not a {kind}"
    out_of_range = _OUT_OF_RANGE.match(text)
    if out_of_range:
        given = out_of_range["given"]
        return f"must be {_violated_bound(float(given), out_of_range['range'])}, got {given}"
    choice = _CHOICE.match(text)
    if choice:
        choices = [part.strip().strip("'") for part in choice["choices"].split(",")]
        return f"{choice['given']} is not one of: {', '.join(choices)}"
    return text


def _violated_bound(value: float, described: str) -> str:
    """The bound of click's range ("x>=1", "1<=x<=20", "0<x<1") that `value` breaks, as
    ">= 1"."""
    parts = _RANGE.match(described)
    low, low_op = parts["low"], parts["low_op"]
    if low is not None and not (value > float(low) if low_op == "<" else value >= float(low)):
        return f"{'>' if low_op == '<' else '>='} {low}"  # "1<=x": the value must be >= 1
    return f"{parts['high_op']} {parts['high']}"
