"""Start-up is part of every run (issue 50): `smarla --help`, each command's --help and a usage
error answer without importing scikit-learn, pandas or pyarrow; `import smarla_logs.api`
imports no verb, and a verb imports its own module when it is first named (the record extra
only when a recording verb runs). Each check is a fresh interpreter: sys.modules says what the
start-up imported."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import pytest
from repo_paths import REPO

from smarla_logs.base.imports import import_from_the_top

HEAVY = ("sklearn", "pandas", "pyarrow")
# The help pages that describe every registered model (--model's and --set's help) load each
# model's class: the registry describes a model only by its class.
HELP_DESCRIBES_MODELS = (("train",), ("analyse",))
USAGE_ERRORS = (
    ("bogus",),  # no such command
    ("replay", "--bogus"),  # no such option
    ("train",),  # a missing argument
    ("train", "logs", "--d", "-1"),  # a value its option refuses
    ("record", "cartpole", "--episodes", "many"),  # not a number
    ("export",),  # a group without its command
)

# Runs each command line in this interpreter (what each loaded is told apart by the order)
# and prints, per line, the heavy libraries loaded so far.
PROBE = """
import json, sys
import typer.main
from smarla_logs import cli

HEAVY = {heavy!r}

def loaded():
    return sorted(name for name in HEAVY if name in sys.modules)

report = {{"import smarla_logs.cli": loaded()}}
lines = {lines!r}
if lines is None:  # every command's --help, read from the app itself
    group = typer.main.get_command(cli.app)
    lines = [["--help"]]
    for name, command in group.commands.items():
        lines.append([name, "--help"])
        for sub in getattr(command, "commands", {{}}):
            lines.append([name, sub, "--help"])
    lines = [line for line in lines if tuple(line[:-1]) not in {skip!r}]
for line in lines:
    try:
        cli.main(line)
    except SystemExit:
        pass
    report[" ".join(line)] = loaded()
sys.stdout.flush()
print("\\nREPORT " + json.dumps(report))
"""


def probe(lines=None, skip=HELP_DESCRIBES_MODELS) -> dict[str, list[str]]:
    """{command line: the heavy libraries loaded once it had run}, in a fresh interpreter;
    lines None: `--help` and every command's and subcommand's, but `skip`'s."""
    code = PROBE.format(heavy=HEAVY, lines=lines, skip=tuple(tuple(s) for s in skip))
    ran = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**os.environ, "COLUMNS": "100"},
        timeout=600,
    )
    report = [line for line in ran.stdout.splitlines() if line.startswith("REPORT ")]
    assert report, ran.stdout[-2000:] + ran.stderr[-2000:]
    return json.loads(report[-1].removeprefix("REPORT "))


def first_heavy(report: dict[str, list[str]]) -> dict[str, list[str]]:
    """The command lines after which something heavy was loaded (the first culprit first)."""
    return {line: heavy for line, heavy in report.items() if heavy}


def test_help_pages_load_none_of_the_heavy_libraries() -> None:
    report = probe()
    assert "--help" in report and "replay --help" in report and "export minari --help" in report
    assert len(report) >= 18, sorted(report)  # import, --help, 14 commands, 2 groups, 2 subs
    assert first_heavy(report) == {}, first_heavy(report)


def test_usage_errors_load_none_of_the_heavy_libraries() -> None:
    report = probe([list(line) for line in USAGE_ERRORS])
    assert first_heavy(report) == {}, first_heavy(report)


def test_help_describing_the_models_loads_no_heavy_library() -> None:
    """train's and analyse's help describe every registered model by its class (the plug-in
    example's too): the models import scikit-learn where they fit, not at their top."""
    report = probe([[*command, "--help"] for command in HELP_DESCRIBES_MODELS], skip=())
    assert "train --help" in report and "analyse --help" in report
    assert first_heavy(report) == {}, first_heavy(report)


def test_the_api_imports_a_verb_when_it_is_named() -> None:
    """`import smarla_logs.api` imports no module of the pipeline and nothing heavy; naming
    a recording verb imports its module of the pipeline and not the record extra (recorders,
    gymnasium: a recording verb imports them when it runs)."""
    code = (
        "import json, sys\n"
        "import smarla_logs.api as api\n"
        "def seen(): return sorted(n for n in sys.modules if n.split('.')[0] in "
        "('sklearn', 'pandas', 'pyarrow', 'recorders', 'gymnasium', 'torch') or "
        "n.startswith('smarla_logs.pipeline.'))\n"
        "before = seen()\n"
        "api.annotate, api.import_minari\n"
        "print(json.dumps([before, seen()]))\n"
    )
    ran = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=600
    )
    assert ran.returncode == 0, ran.stderr
    before, after = json.loads(ran.stdout.splitlines()[-1])
    assert before == []
    assert after == ["smarla_logs.pipeline.annotate", "smarla_logs.pipeline.minari"]


def test_a_heavy_import_runs_in_a_thread_of_its_own(tmp_path, monkeypatch) -> None:
    """base/imports.py: the module is imported by another thread (the top of a fresh stack),
    once; its errors reach the caller."""
    (tmp_path / "smarla_probe_ok.py").write_text(
        "import threading\nTHREAD = threading.current_thread().name\nCOUNT = [1]\n"
    )
    (tmp_path / "smarla_probe_broken.py").write_text("raise ImportError('broken on purpose')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in ("smarla_probe_ok", "smarla_probe_broken"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    import_from_the_top("smarla_probe_ok")
    module = sys.modules["smarla_probe_ok"]
    assert module.THREAD != threading.current_thread().name
    module.COUNT.append(2)
    import_from_the_top("smarla_probe_ok")  # imported already: not again
    assert sys.modules["smarla_probe_ok"].COUNT == [1, 2]
    with pytest.raises(ImportError, match="broken on purpose"):
        import_from_the_top("smarla_probe_broken")
    with pytest.raises(ModuleNotFoundError):
        import_from_the_top("smarla_no_such_module")
