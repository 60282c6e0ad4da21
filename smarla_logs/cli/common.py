"""What the commands share: the typer app, the consoles, progress bars, output checks, exit
codes. Its own module so that the command modules import it and the package's __init__ imports
them, with no import back into the package (no cycle)."""

from __future__ import annotations

import contextlib
import re
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Column
from typer.core import TyperCommand, TyperGroup, TyperOption

from .. import __version__
from ..base.errors import OutputError, SettingsError
from .option_groups import with_option_groups
from .words import option_of, plain_reason, running, said

EXIT_PROJECT_ERROR = 1
EXIT_RECALIBRATE, EXIT_RETRAIN = 4, 5  # `smarla check`'s verdicts other than "holds"
EXIT_BUG = 70
EXIT_INTERRUPTED = 130
BUG_REPORT = "the smarla-logs issue tracker"


def _plain_flags(params) -> None:
    for param in params:
        if isinstance(param, TyperOption) and param.is_flag and param.metavar is None:
            param.metavar = ""  # shown as nothing, not `<bool>`
        if isinstance(param, TyperOption) and param.is_flag and param.default is False:
            # An off-by-default flag needs no `--no-` twin: that column cut option names
            # at 80 columns ("--no-trust-age..."); --scene/--no-scene, on by default, keeps it.
            param.secondary_opts = []


NARROW_COLUMNS = 100  # below this, help is click's plain text: rich's table cut option names


def _narrow() -> bool:
    return shutil.get_terminal_size().columns < NARROW_COLUMNS


@contextlib.contextmanager
def _unescaped(command):
    """The help texts as written, for the plain formatter (they are escaped for rich's)."""
    saved = [(param, param.help) for param in command.params if hasattr(param, "_plain_help")]
    for param, _ in saved:
        param.help = param._plain_help
    text = command.help
    command.help = getattr(command, "_plain_help", text)
    try:
        yield
    finally:
        for param, help_text in saved:
            param.help = help_text
        command.help = text


# Help texts that cost something to write (the models' descriptions load every model's class):
# an option's help is its placeholder until a help page shows it (deferred_help).
_DEFERRED: dict[str, Callable[[], str]] = {}


def deferred_help(placeholder: str, write: Callable[[], str]) -> str:
    """`placeholder` as an option's help, replaced by `write()`'s text on a help page that
    shows the option (parsing a command line never calls `write`)."""
    _DEFERRED[placeholder] = write
    return placeholder


def _write_deferred(command) -> None:
    """The deferred help texts of `command`'s options written, for the page being shown."""
    _literal(command)
    for param in command.params:
        write = _DEFERRED.get(getattr(param, "_plain_help", None))
        if write is not None:
            param._plain_help = write()
            param.help = escape(param._plain_help)


def _plain_or_rich(command, ctx, formatter, rich_format) -> None:
    """Help in a terminal narrower than NARROW_COLUMNS as click's plain text (every option
    name whole, its help wrapped beneath); rich's panels otherwise."""
    _write_deferred(command)
    if not _narrow():
        return rich_format(ctx, formatter)
    _literal(command)
    with _unescaped(command):
        return click_format_help(command, ctx, formatter)


def _literal(command) -> None:
    """Help as written: rich markup would eat `[ray]` of `pip install -e ".[ray]"`, so every
    help text is escaped once; a flag shows no `<bool>` type."""
    if getattr(command, "_smarla_literal", False):
        return
    command._smarla_literal = True
    if command.help:
        command._plain_help = command.help
        command.help = escape(command.help)
    for param in command.params:
        if getattr(param, "help", None):
            param._plain_help = param.help
            param.help = escape(param.help)
    _plain_flags(command.params)


class LiteralHelpCommand(TyperCommand):
    def get_params(self, ctx) -> list:
        _literal(self)
        params = super().get_params(ctx)
        _plain_flags(params)  # --help, which is added here
        return params

    def parse_args(self, ctx, args):
        running(self)  # the command whose options a message names (words.py)
        try:
            return super().parse_args(ctx, args)
        except typer.BadParameter as exc:
            exc.message = plain_reason(exc)
            raise

    def format_help(self, ctx, formatter) -> None:
        _plain_or_rich(self, ctx, formatter, super().format_help)


class LiteralHelpGroup(TyperGroup):
    def get_params(self, ctx) -> list:
        _literal(self)
        params = super().get_params(ctx)
        _plain_flags(params)
        return params

    # Every usage error of a run is raised inside these two (the group's own options, then
    # the command named, its parsing and its body).
    def make_context(self, *args, **kwargs):
        with plain_usage_errors_when_piped():
            return super().make_context(*args, **kwargs)

    def invoke(self, ctx):
        with plain_usage_errors_when_piped():
            return super().invoke(ctx)

    def format_help(self, ctx, formatter) -> None:
        _plain_or_rich(self, ctx, formatter, super().format_help)


@contextlib.contextmanager
def plain_usage_errors_when_piped() -> Iterator[None]:
    """A usage error where stderr is no terminal (a pipe, a file, CI) said as click says it:
    the usage line, the help hint and `Error: ...` on one line. Typer's box, as rich draws it
    for a pipe, is 80 columns wide and broke a message (a path, a word) mid-word; a terminal
    keeps the box at its own width. No arguments at all: the help, as click shows it (typer's
    box prints nothing for it: a bare `smarla` said nothing), exit 2."""
    try:
        yield
    except typer.TyperException as exc:  # click's errors (typer's own copy of click)
        shown = getattr(exc, "show", None)
        no_arguments = type(exc).__name__ == "NoArgsIsHelpError"
        if not callable(shown) or (_is_terminal(sys.stderr) and not no_arguments):
            raise
        shown()
        sys.exit(exc.exit_code)


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # a closed or odd stream
        return False


def click_format_help(command, ctx, formatter) -> None:
    """click's own help of `command` (the class typer's command classes derive from)."""
    base = next(
        kind for kind in type(command).__mro__[1:] if kind.__module__.endswith("click.core")
    )
    base.format_help(command, ctx, formatter)


class SmarlaTyper(typer.Typer):
    """A Typer whose commands and groups render their help literally (LiteralHelpCommand) and
    whose commands may take a group of options as one parameter (option_groups.py)."""

    def __init__(self, **kwargs):
        super().__init__(cls=LiteralHelpGroup, **kwargs)

    def command(self, *args, cls=None, **kwargs):
        register = super().command(*args, cls=cls or LiteralHelpCommand, **kwargs)

        def decorator(function):
            register(with_option_groups(function))
            return function

        return decorator


app = SmarlaTyper(
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Record RL episodes to MCAP and monitor them with SMARLA.",
)
# Not a terminal (a pipe, a file, CI): tables at full width whatever COLUMNS says, so no value
# is ever cut (a terminal keeps its own width).
PIPED_WIDTH = 100_000


def _piped_width(stream) -> int | None:
    return None if _is_terminal(stream) else PIPED_WIDTH  # a closed or odd stream: piped


# markup=False: paths and messages are printed literally ("[bold]" in a folder name stays).
# Piped, neither wraps: a progress line or a warning cut at 80 columns broke words in two.
console = Console(markup=False, highlight=False, width=_piped_width(sys.stdout))
err_console = Console(stderr=True, markup=False, highlight=False, width=_piped_width(sys.stderr))

LogPaths = Annotated[
    list[str],
    typer.Argument(help="MCAP log files or folders of them, or URLs (s3://, gs://, file://)"),
]
_debug = {"on": False}  # set per run by main() and --debug
# --json: one JSON document on stdout and nothing else (console prints are muted); --quiet:
# the result lines only (no tables, no progress). Set per command by output_mode().
_output = {"json": False, "quiet": False}


def output_mode(*, quiet: bool = False, as_json: bool = False) -> None:
    """The --quiet/--json of this run: with --json, `console` says nothing (progress and
    warnings stay on stderr) and `emit_json` writes the one document."""
    _output["json"], _output["quiet"] = as_json, quiet or as_json
    console.quiet = as_json


def quiet() -> bool:
    """No tables, no progress bars: --quiet or --json."""
    return _output["quiet"]


def show_table(table) -> None:
    """A table of the results, unless --quiet or --json."""
    if not _output["quiet"]:
        console.print(table)


def print_rule(rule, meaning: str | None = None) -> None:
    """An alarm rule as train and calibrate print it: the rule, what it reads (`meaning`: the
    monitor's sentence for its statistic), its promise, and what it does on the calibration
    episodes."""
    from ..monitors import name_of, percent_text, rate_text, reads_text

    console.print(f"alarm rule: {rule.describe()}")
    if meaning:
        console.print(reads_text(rule.statistic, meaning), highlight=False)
    console.print(f"promise: {said(rule.guarantee())}")
    if rule.calibration_recall is not None:
        left = rule.calibration_remaining_pct
        console.print(
            f"on the calibration episodes: {name_of('recall')} "
            f"{rate_text(rule.calibration_recall)}"
            + ("" if left is None else f", {name_of('episode_left_pct')} {percent_text(left)}")
        )


def emit_json(document) -> None:
    """The one JSON document of a --json run (strict: NaN as null)."""
    from ..base import jsonout

    if _output["json"]:
        sys.stdout.write(jsonout.dumps(document, indent=2) + "\n")
        sys.stdout.flush()


def section(title: str) -> None:
    """A heading line between parts of the output (a rule only on a terminal)."""
    if console.is_terminal:
        console.rule(title)
    else:
        console.print(f"== {title} ==")


def _show_version(value: bool) -> None:
    if value:
        print(f"smarla {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    debug: Annotated[
        bool, typer.Option("--debug", help="show the traceback of an unexpected error")
    ] = False,
    version: Annotated[
        bool,
        typer.Option("--version", callback=_show_version, is_eager=True, help="print the version"),
    ] = False,
) -> None:
    if debug:
        _debug["on"] = True


def _progress_kind() -> type[Progress]:
    """rich's bar on a terminal; elsewhere (a CI log, a file) lines at a steady rate."""
    from .log_progress import LogProgress

    return Progress if err_console.is_terminal else LogProgress


def progress_bar(shown: bool = True) -> Progress:
    return _progress_kind()(
        TextColumn("{task.description}", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[note]}", markup=False),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
        disable=not shown or quiet(),
    )


def fit_progress_bar(quiet: bool = False) -> Progress:
    """A fit's progress: its phase and step ("design 3 of 10", "level 4 of 9"), the time so
    far and the time left at the rate so far (none before the first step), then what it is
    doing (cut short first on a narrow terminal); nothing with `quiet`."""
    from .log_progress import TimeLeftColumn

    fixed = {"no_wrap": True}
    return _progress_kind()(
        TextColumn("{task.description}", markup=False, table_column=Column(**fixed)),
        BarColumn(bar_width=12),
        TimeElapsedColumn(table_column=Column(**fixed)),
        TextColumn("elapsed", table_column=Column(**fixed)),
        TimeLeftColumn(table_column=Column(**fixed)),
        TextColumn(
            "{task.fields[note]}",
            markup=False,
            table_column=Column(no_wrap=True, overflow="ellipsis", ratio=1),
        ),
        console=err_console,
        transient=False,
        disable=quiet or _output["quiet"],
        expand=True,
    )


def fit_progress_updater(progress: Progress, where: Callable[[], str] | None = None):
    """The on_progress callback of a fit (api.fit) drawing on `progress`: one bar per phase
    (per `where()` and phase: analyse's case), its description the one count of its line
    ("design 3 of 10": the step under way; "design: all 10 done" once over)."""
    bars: dict[str, int] = {}

    def update(phase: str, done: int, total: int, doing: str) -> None:
        label = f"{where()}: {phase}" if where else phase
        if label not in bars:
            complete_bars(progress)  # the phase before is over
            bars[label] = progress.add_task("", total=total, note="")
        step = min(done + 1, total)
        progress.update(
            bars[label],
            completed=done,
            total=total,
            description=f"{label} {step} of {total}",
            note=doing,
        )

    return update


def complete_bars(progress: Progress) -> None:
    """Every bar full: the work they followed is done (the last report came before its
    last unit); a bar of a fit's phase says so, in place of the step it was at."""
    for task in progress.tasks:
        if task.total is None or task.finished:
            continue
        described = re.fullmatch(r"(.*) \d+ of (\d+)", task.description)
        done = f"{described[1]}: all {described[2]} done" if described else task.description
        progress.update(task.id, completed=task.total, description=done, note="")


def warn(text) -> None:
    """One warning line on stderr, in the command's words (a Worded one's settings as its
    options: words.py)."""
    err_console.print(f"warning: {said(text)}", soft_wrap=True)


def warn_lost(corpus) -> None:
    """One warning line per damaged file the corpus was read from (corpus/damage.py)."""
    for line in corpus.damage_warnings():
        warn(line)


def check_address(backend, address: str | None) -> None:
    if address is not None and (backend is None or backend.value != "ray"):
        from ..io.backends import ADDRESS_NEEDS_RAY

        raise typer.BadParameter(said(ADDRESS_NEEDS_RAY), param_hint="'--address'")


@contextlib.contextmanager
def settings_as_options(**options: str) -> Iterator[None]:
    """An api refusal that names its setting (SettingsError.setting, the api's name) as a
    usage error against that setting's option (or `options[setting]` where the command names
    it otherwise), in the command's words (words.py): the api refuses, the command says which
    option."""
    try:
        yield
    except SettingsError as exc:
        if exc.setting is None:
            raise
        raise usage_error(exc, options.get(exc.setting)) from None


def usage_error(exc: SettingsError, option: str | None = None) -> typer.BadParameter:
    """A refusal naming its setting, as a usage error against the setting's option (or
    `option`), its reason in the command's words."""
    hint = option or option_of(exc.setting)
    return typer.BadParameter(said(exc.reason), param_hint=f"'{hint}'")


@contextlib.contextmanager
def backend_opened(choice):
    """The --backend/--jobs/--address of a command (options.BackendChoice), open while it
    runs."""
    from .. import api

    name = None if choice.backend is None else choice.backend.value
    with api.open_backend(name, choice.jobs, choice.address) as opened_backend:
        yield opened_backend


def fresh_output_folder(out: Path) -> Path:
    """An output folder that may exist (its files are replaced) but must not be a file; it is
    locked for this run, so a second run into it is refused rather than mixed in."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder; give a folder for --out")
    from ..io.atomic import lock_output_folder

    lock_output_folder(out)
    return out


def recording_extra_modules() -> set[str]:
    """Import names of what `pip install -e ".[record]"` adds (the analyser runs without it),
    from the installed package's own requirements."""
    from importlib import metadata

    try:
        requirements = metadata.requires("smarla-logs") or []
    except metadata.PackageNotFoundError:
        return set()
    names = set()
    for requirement in requirements:
        if 'extra == "record"' in requirement:
            name = re.split(r"[<>=!~ ;\[]", requirement, maxsplit=1)[0]
            names.add(name.replace("-", "_").lower())
    return names
