"""What the `smarla` entry point does with a bug (an exception nobody raised on purpose)."""

from __future__ import annotations

import pytest

import smarla_logs.corpus
from smarla_logs.cli import EXIT_BUG, main


def broken(*args, **kwargs):
    raise ZeroDivisionError("a bug")


def test_a_bug_is_one_line_with_the_route_to_report_it(monkeypatch, capsys) -> None:
    monkeypatch.setattr(smarla_logs.corpus, "expand_paths", broken)
    monkeypatch.delenv("SMARLA_DEBUG", raising=False)
    with pytest.raises(SystemExit) as exit_info:
        main(["inspect", "anything.mcap"])
    assert exit_info.value.code == EXIT_BUG
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "internal error: ZeroDivisionError: a bug" in err and "--debug" in err


def test_debug_shows_the_traceback(monkeypatch) -> None:
    monkeypatch.setattr(smarla_logs.corpus, "expand_paths", broken)
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "inspect", "anything.mcap"])
