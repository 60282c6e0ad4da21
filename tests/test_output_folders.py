"""A failed command leaves no output folder it made (its files were staged: staged_outputs; the
entry point's atomic.remove_folders_left_empty and release_locks for the commands that lock a
folder they add to), and never deletes what is in a folder: --overwrite replaces the tool's
own earlier output (what its manifest lists) and nothing else, however a URL, a link or a mount
spells the output or the inputs (issue 48, item 3)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from cli_run import run_cli
from mounts import mounted
from synthetic import write_log

import smarla_logs.api
from smarla_logs.base.errors import SmarlaError
from smarla_logs.cli import EXIT_BUG


def test_a_failed_command_leaves_no_folder_it_made(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    result = run_cli(["analyse", "empty", "--out", "made/for/it"], tmp_path)
    assert result.returncode == 1 and "no CASE/train and CASE/test folders" in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1  # one error line (beside the progress bar's)
    assert not (tmp_path / "made").exists()  # nor the parents made for it


def test_a_folder_that_was_there_stays_with_its_files(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    there = tmp_path / "there"
    there.mkdir()
    (there / "notes.txt").write_text("mine")
    assert run_cli(["analyse", "empty", "--out", there], tmp_path).returncode == 1
    assert (there / "notes.txt").read_text() == "mine"


def raising(error: BaseException):
    def analyse(samples, out, **_):
        raise error

    return analyse


def writing_then_failing(samples, out, **_):
    from smarla_logs.io.staged_outputs import output_folder

    with output_folder(out, verb="analyse") as output:
        (output.folder / "part.md").write_text("half of it")
        raise SmarlaError("failed after writing")


@pytest.mark.parametrize(
    "analyse, code",
    [
        (raising(ZeroDivisionError("a bug")), EXIT_BUG),
        (raising(KeyboardInterrupt()), 130),
        (writing_then_failing, 1),  # what it wrote was staged, and goes with the run (issue 42)
    ],
)
def test_any_failure_leaves_no_folder_and_no_lock(tmp_path: Path, monkeypatch, analyse, code):
    monkeypatch.setattr(smarla_logs.api, "analyse", analyse)
    monkeypatch.delenv("SMARLA_DEBUG", raising=False)
    result = run_cli(["analyse", "anything", "--out", "out"], tmp_path)
    assert result.returncode == code, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [], list(tmp_path.iterdir())


# -- --overwrite replaces the tool's own output and nothing else (issue 48, item 3) ------------
@pytest.fixture(scope="module")
def made(tmp_path_factory) -> tuple[Path, Path]:
    """(a small SMARLA monitor, a test log of episodes it never saw)."""
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla import SafetyMonitor

    folder = tmp_path_factory.mktemp("made")
    train = write_log(folder / "train.mcap", [(100 + i, 4 + i % 5, i % 3 == 0) for i in range(12)])
    test = write_log(folder / "test.mcap", [(500 + i, 4 + i % 5, i % 3 == 0) for i in range(12)])
    monitor = folder / "monitor.npz"
    SafetyMonitor.fit(load_corpus([train]), d=2.0, trees=2, holdout=0).save(monitor)
    return monitor, test


def held(folder: Path) -> dict[str, bytes | str]:
    """Every entry under `folder` (hidden ones too): a file's bytes, a link's target."""
    return {
        path.relative_to(folder).as_posix(): os.readlink(path) if path.is_symlink() else
        path.read_bytes()
        for path in folder.rglob("*") if path.is_symlink() or path.is_file()
    }  # fmt: skip


def only_this_run(folder: Path) -> bool:
    from smarla_logs.io.staged_outputs import MANIFEST, read_manifest

    manifest = read_manifest(folder)
    return manifest is not None and manifest["files"] == sorted(set(held(folder)) - {MANIFEST})


def refused(result, *words: str) -> bool:
    """One error line saying `words`, and not suggesting --overwrite."""
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    return (
        result.returncode == 1
        and len(errors) == 1
        and all(word in errors[0] for word in words)
        and "give --overwrite" not in errors[0]
    )


def the_users(folder: Path, layout: str) -> None:
    if layout == "notes.txt":
        (folder / "notes.txt").write_text("mine")
    elif layout == "sub/keep.txt":
        (folder / "sub").mkdir()
        (folder / "sub" / "keep.txt").write_text("mine")
    elif layout == ".hidden":
        (folder / ".hidden").write_text("mine")
    elif layout == "a link":
        (folder.parent / "target.txt").write_text("mine")
        (folder / "link.txt").symlink_to(folder.parent / "target.txt")


@pytest.mark.parametrize("earlier", [False, True], ids=["alone", "beside an earlier output"])
@pytest.mark.parametrize("layout", ["notes.txt", "sub/keep.txt", ".hidden", "a link"])
def test_overwrite_never_deletes_a_file_the_tool_did_not_write(
    made, tmp_path: Path, layout: str, earlier: bool
) -> None:
    """A user's file in --out (alone, or added to an earlier replay's output): refused with
    and without --overwrite, named, never with the advice to give --overwrite; kept."""
    monitor, test = made
    out = tmp_path / "out"
    if earlier:
        assert run_cli(["replay", monitor, test, "--out", out], tmp_path).returncode == 0
    else:
        out.mkdir()
    the_users(out, layout)
    before = held(out)
    name = {"a link": "link.txt"}.get(layout, layout)
    for overwrite in ([], ["--overwrite"]):
        result = run_cli(["replay", monitor, test, "--out", out, *overwrite], tmp_path)
        assert refused(result, f"{out}: holds files smarla did not write ({name})",
                       "move them or choose another --out"), result.stderr  # fmt: skip
        assert held(out) == before
    if layout == "a link":
        assert (tmp_path / "target.txt").read_text() == "mine"


def test_evaluate_overwrite_keeps_a_users_file_in_a_sub_folder(made, tmp_path: Path) -> None:
    monitor, test = made
    out = tmp_path / "report"
    assert run_cli(["evaluate", monitor, test, "--out", out], tmp_path).returncode == 0
    (out / "sub").mkdir()
    (out / "sub" / "keep.txt").write_text("mine")
    result = run_cli(["evaluate", monitor, test, "--out", out, "--overwrite"], tmp_path)
    assert refused(result, "holds files smarla did not write (sub/keep.txt)"), result.stderr
    assert (out / "sub" / "keep.txt").read_text() == "mine"


def test_a_refusal_names_three_files_and_counts_the_rest(made, tmp_path: Path) -> None:
    monitor, test = made
    out = tmp_path / "out"
    out.mkdir()
    for name in ("a", "b", "c", "d", "e"):
        (out / name).write_text(name)
    result = run_cli(["replay", monitor, test, "--out", out, "--overwrite"], tmp_path)
    assert refused(result, "(a, b, c and 2 more)"), result.stderr
    assert len(held(out)) == 5


def test_overwrite_replaces_the_tools_own_output_whole(made, tmp_path: Path) -> None:
    """An earlier output (its manifest lists every file, a file it lists missing is fine):
    refused without --overwrite, saying to give it; replaced whole with it, by path and by
    file:// URL."""
    monitor, test = made
    out = tmp_path / "out"
    assert run_cli(["replay", monitor, test, "--out", out, "--csv"], tmp_path).returncode == 0
    result = run_cli(["replay", monitor, test, "--out", out], tmp_path)
    assert result.returncode == 1 and "give --overwrite to replace it" in result.stderr
    assert "risk.csv" in held(out)
    (out / "decisions.csv").unlink()  # listed, missing: still its own
    result = run_cli(["replay", monitor, test, "--out", out, "--overwrite"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert "risk.csv" not in held(out) and "decisions.csv" in held(out) and only_this_run(out)
    url = f"file://{out}"
    result = run_cli(["replay", monitor, test, "--out", url, "--overwrite"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert "risk/00000-test.parquet" in held(out) and "risk.parquet" not in held(out)
    assert only_this_run(out)
    (out / "notes.txt").write_text("mine")
    result = run_cli(["replay", monitor, test, "--out", url, "--overwrite"], tmp_path)
    assert refused(result, f"{url}: holds files smarla did not write (notes.txt)"), result.stderr
    assert (out / "notes.txt").read_text() == "mine" and "risk/00000-test.parquet" in held(out)


@pytest.mark.parametrize("spelled", ["path", "file:// URL"])
def test_the_home_folder_is_never_an_output(made, tmp_path, monkeypatch, spelled) -> None:
    monitor, test = made
    home = tmp_path / "home"
    (home / "work").mkdir(parents=True)
    (home / "keep.txt").write_text("mine")
    monkeypatch.setenv("HOME", str(home))
    out = str(home) if spelled == "path" else f"file://{home}"
    before = held(home)
    for overwrite in ([], ["--overwrite"]):
        result = run_cli(["replay", monitor, test, "--out", out, *overwrite], tmp_path)
        assert refused(result, f"{out}: is the working folder, one above it or the home folder"
                       ), result.stderr  # fmt: skip
        assert held(home) == before


def test_the_working_folder_as_a_file_url_is_never_an_output(made, tmp_path: Path) -> None:
    monitor, test = made
    work = tmp_path / "work"
    work.mkdir()
    (work / "keep.txt").write_text("mine")
    for out in (f"file://{work}", f"file://{tmp_path}"):  # it, and one above it
        result = run_cli(["replay", monitor, test, "--out", out, "--overwrite"], work)
        assert refused(result, "is the working folder"), result.stderr
        assert (work / "keep.txt").read_text() == "mine"


def test_an_input_log_given_as_a_file_url_inside_the_output_is_kept(made, tmp_path) -> None:
    monitor, test = made
    out = tmp_path / "in"
    (out / "sub").mkdir(parents=True)
    log = Path(shutil.copy(test, out / "sub" / "x.mcap"))
    url = f"file://{log}"
    for overwrite in ([], ["--overwrite"]):
        result = run_cli(["replay", monitor, url, "--out", out, *overwrite], tmp_path)
        assert refused(result, f"{out}: holds {url}, an input of this command"), result.stderr
        assert log.read_bytes() == test.read_bytes()


def test_a_logs_folder_holding_a_link_to_a_log_in_the_output_is_kept(made, tmp_path) -> None:
    """The logs folder is outside --out, one of its logs a link into --out."""
    monitor, test = made
    out, logs = tmp_path / "out", tmp_path / "logs"
    assert run_cli(["replay", monitor, test, "--out", out], tmp_path).returncode == 0
    (out / "kept").mkdir()
    log = Path(shutil.copy(test, out / "kept" / "x.mcap"))
    logs.mkdir()
    (logs / "x.mcap").symlink_to(log)
    result = run_cli(["replay", monitor, logs, "--out", out, "--overwrite"], tmp_path)
    assert refused(result, f"holds {logs / 'x.mcap'} ({log}), an input"), result.stderr
    assert log.read_bytes() == test.read_bytes()


def test_a_file_url_monitor_inside_the_output_is_kept(made, tmp_path: Path) -> None:
    monitor, test = made
    out = tmp_path / "out"
    out.mkdir()
    inside = Path(shutil.copy(monitor, out / "monitor.npz"))
    url = f"file://{inside}"  # replay's MONITOR may be a URL
    result = run_cli(["replay", url, test, "--out", out, "--overwrite"], tmp_path)
    assert refused(result, f"holds {url}, an input of this command"), result.stderr
    assert inside.read_bytes() == monitor.read_bytes()


def bind_mounted(folder: Path, at: Path):
    """`folder` also at `at` (a bind mount: needs root)."""
    return mounted(["--bind", str(folder)], at, "a bind mount")


def test_an_input_through_a_bind_mount_of_the_output_is_kept(made, tmp_path: Path) -> None:
    """The output and the input's folder are one folder, mounted at two names: either way
    round, refused (realpath alone sees two folders)."""
    monitor, test = made
    out = tmp_path / "out"
    assert run_cli(["replay", monitor, test, "--out", out], tmp_path).returncode == 0
    with bind_mounted(out, tmp_path / "alias"):
        log = Path(shutil.copy(test, tmp_path / "alias" / "x.mcap"))
        before = held(out)
        for given, into in ((log, out), (out / "x.mcap", tmp_path / "alias")):
            result = run_cli(["replay", monitor, given, "--out", into, "--overwrite"], tmp_path)
            assert refused(result, f"{into}: holds {given}, an input"), result.stderr
            assert held(out) == before


def test_a_store_output_is_refused_where_it_holds_a_file_no_manifest_lists(tmp_path) -> None:
    """A URL of another scheme (fsspec's memory://, as s3:// would be): the same ownership,
    through its filesystem."""
    import fsspec

    from smarla_logs.base.errors import OutputError
    from smarla_logs.io.staged_outputs import check_output_folder

    memory = fsspec.filesystem("memory")
    url = "memory://smarla-issue-48/out"
    memory.pipe("/smarla-issue-48/out/notes.txt", b"mine")
    try:
        for overwrite in (False, True):
            with pytest.raises(OutputError, match=r"holds files smarla did not write \(notes"):
                check_output_folder(url, overwrite=overwrite)
        with pytest.raises(OutputError, match="an input of this command"):
            check_output_folder(url, overwrite=True, inputs=[f"{url}/notes.txt"])
        memory.rm("/smarla-issue-48/out/notes.txt")
        memory.pipe("/smarla-issue-48/out/risk/0.parquet", b"its")
        memory.pipe("/smarla-issue-48/out/.smarla-output.json",
                    b'{"written_by": "smarla replay", "files": ["risk/0.parquet"]}')  # fmt: skip
        with pytest.raises(OutputError, match="earlier `smarla replay`; give overwrite=True"):
            check_output_folder(url, overwrite=False)
        check_output_folder(url, overwrite=True)
    finally:
        memory.rm("/smarla-issue-48", recursive=True)
