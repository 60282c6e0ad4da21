"""Options that several commands share, declared once as a group: the parameters of a function
that builds one record from them (the fit's settings, the backend). A command takes the group
as one parameter whose default is the group (`settings=FIT_OPTIONS`); typer sees the group's
options in its place (in --help, parsing and usage errors alike), and the command gets the
record the group builds from their values."""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable


class OptionGroup:
    """The options of `build`'s parameters (typer options, each with its default), less those
    `leave_out` names (they keep their defaults); a command taking the group gets build()'s
    record."""

    def __init__(self, build: Callable, *, leave_out: tuple[str, ...] = ()):
        self.build = build
        every = inspect.signature(build, eval_str=True).parameters.values()
        self.parameters = [p for p in every if p.name not in leave_out]

    def record(self, values: dict):
        """The record of the group's options, taken out of a command's `values`."""
        return self.build(**{p.name: values.pop(p.name) for p in self.parameters})


def with_option_groups(command: Callable) -> Callable:
    """`command` as typer should see it: each parameter whose default is an OptionGroup stands
    for the group's options, in its place; the command is called with the group's record
    there. A command without a group is itself."""
    signature = inspect.signature(command, eval_str=True)
    groups = {
        name: param.default
        for name, param in signature.parameters.items()
        if isinstance(param.default, OptionGroup)
    }
    if not groups:
        return command
    parameters = []
    for param in signature.parameters.values():
        parameters += groups[param.name].parameters if param.name in groups else [param]
    names = [param.name for param in parameters]
    if len(set(names)) < len(names):
        raise TypeError(f"{command.__name__}: an option group repeats an option's name")

    @functools.wraps(command)
    def run(**values):
        for name, group in groups.items():
            values[name] = group.record(values)
        return command(**values)

    run.__signature__ = signature.replace(parameters=parameters)
    return run
