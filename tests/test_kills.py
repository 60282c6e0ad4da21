"""Kills (issue 48, item 4): every verb SIGKILLed at each moment of its write leaves the earlier
output under its name or the new one whole (with the atomic exchange, with the two-rename
fallback of NFS, SMB or FUSE, staged in place as a mount point is), and no process of its own
running; the next run recovers what the kill left (never deleting the earlier results) and
succeeds, leaving no hidden debris.

A verb is killed in a forked copy of this process (run_cli: no interpreter start-up), stopped
at a named moment of a commit (staged_moves.step) or half-way through writing a file (atomic's
sync of a temporary), then SIGKILLed; its descendants, found through /proc before the kill
(whatever their session), must all be gone within seconds. A few kills are of the real
`smarla` command in a process of its own."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from cli_run import run_cli
from fault_doc import document_row
from synthetic import write_log

from smarla_logs.io import atomic, staged_moves, staged_outputs
from smarla_logs.io.output_refusals import own_entry
from smarla_logs.io.staged_outputs import MANIFEST, read_manifest

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="/proc, fork and the parent-death signal"
)

REPO = Path(__file__).resolve().parents[1]
PAUSE_SECONDS = 600  # a stopped run waits to be killed; never this long


# -- processes ------------------------------------------------------------------------------
def _children() -> dict[int, list[int]]:
    found: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            with contextlib.suppress(OSError, ValueError, IndexError):
                stat = Path(f"/proc/{name}/stat").read_text()
                parent = int(stat.rsplit(")", 1)[1].split()[1])
                found.setdefault(parent, []).append(int(name))
    return found


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (children, theirs, ...), in any session."""
    children, found, todo = _children(), [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def running(pid: int) -> bool:
    """Alive and not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def command_of(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:160]
    except OSError:
        return "?"


def still_running(pids: list[int], seconds: float = 10.0) -> list[str]:
    """Those of `pids` still running after up to `seconds` (each killed then, as a cleanup)."""
    deadline = time.monotonic() + seconds
    while any(running(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [pid for pid in pids if running(pid)]
    named = [f"{pid} {command_of(pid)}" for pid in left]
    for pid in left:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    return named


# -- a verb stopped at a stage and killed there ---------------------------------------------
STAGES_BY_MODE = {
    "exchange": ("writing", "staged", "exchanged"),
    "no exchange": ("staged", "moved aside", "moved in"),
    "in place": ("staged", "noted", "manifest in", "entry in", "entries in"),
}
# What a kill at a stage leaves under the output's name, before any run recovers it.
LEFT = {
    "writing": "earlier",
    "staged": "earlier",
    "noted": "earlier",
    "exchanged": "new",
    "moved aside": "moved aside",
    "moved in": "new",
    "manifest in": "half moved",
    "entry in": "half moved",
    "entries in": "half moved",
}


@contextlib.contextmanager
def mode(name: str) -> Iterator[None]:
    """The filesystem's way of committing, in this process and its forks: the kernel's
    exchange, none (staged_outputs' two-rename fallback), or a mount point's (in place)."""
    saved = staged_moves._exchange, staged_outputs._staged_inside
    if name == "no exchange":
        staged_moves._exchange = lambda a, b: False
    elif name == "in place":
        staged_outputs._staged_inside = lambda out: Path(out).is_dir()
    try:
        yield
    finally:
        staged_moves._exchange, staged_outputs._staged_inside = saved


def _pausing(stage: str, marker: Path) -> Callable[[], None]:
    """Installs, in the forked child only, a stop at `stage`: a marker file, then sleep."""

    def stop() -> None:
        marker.write_text(stage)
        time.sleep(PAUSE_SECONDS)

    def install() -> None:
        if stage == "writing":  # a temporary written in full, not yet renamed
            real = atomic._sync

            def sync(path, strict):
                if strict:
                    stop()
                real(path, strict)

            atomic._sync = sync
        elif stage == "hdf5 writer":  # the forked writer has written, and stays
            from recorders import minari_io

            real_isolated = minari_io.isolated

            def isolated(work, folder, dataset_id):
                real_isolated(lambda: (work(), stop()), folder, dataset_id)

            minari_io.isolated = isolated
        else:
            real_step = staged_moves.step

            def step(name: str) -> None:
                if name == stage:
                    stop()
                real_step(name)

            staged_moves.step = step

    return install


# The real command in a process of its own, stopped at a stage as kill_at's fork is: for the
# verbs whose fits use OpenMP, which hangs in a fork of a process that has used it already.
_STOPPED_COMMAND = """
import os, sys
from pathlib import Path
sys.path.insert(0, {tests!r})
import test_kills
stage, marker, mode_name, cwd = sys.argv[1:5]
kept = test_kills.mode(mode_name)  # held: a collected one would restore the module
kept.__enter__()
test_kills._pausing(stage, Path(marker))()
os.chdir(cwd)
from smarla_logs.cli import main
main(sys.argv[5:])
"""


def kill_at(
    stage: str, args: list, cwd: Path, *, mode_name: str = "exchange", process: bool = False,
    timeout: float = 120,
) -> list[str]:  # fmt: skip
    """`smarla ARGS` in a forked copy of this process (in the `mode` the caller set), or with
    `process` the command in a process of its own (in `mode_name`), SIGKILLed once it reaches
    `stage`; returns its descendants still running 10 s later (none, or it left an orphan)."""
    marker = cwd / f".kill-{uuid.uuid4().hex[:8]}"
    if process:
        command = [sys.executable, "-c", _STOPPED_COMMAND.format(tests=str(Path(__file__).parent)),
                   stage, str(marker), mode_name, str(cwd), *map(str, args)]  # fmt: skip
        child = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE)  # fmt: skip
        pid, ended = child.pid, lambda: child.poll() is not None
    else:
        install = _pausing(stage, marker)
        pid = os.fork()
        if pid == 0:  # the child: never returns into pytest
            try:
                install()
                run_cli(args, cwd)
            finally:
                os._exit(0)
        ended = lambda: os.waitpid(pid, os.WNOHANG)[0] != 0  # noqa: E731
    try:
        deadline = time.monotonic() + timeout
        while not marker.exists():
            assert not ended(), f"{args[0]} ended before {stage!r}" + (
                f": {child.stderr.read().decode()[-2000:]}" if process else ""
            )
            assert time.monotonic() < deadline, f"{args[0]} never reached {stage!r}"
            time.sleep(0.02)
        below = descendants(pid)
    finally:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        if process:
            child.wait()
            child.stderr.close()
        else:
            with contextlib.suppress(OSError):
                os.waitpid(pid, 0)
    marker.unlink()
    return still_running(below)


# -- what is under the output's name --------------------------------------------------------
def held(folder: Path) -> dict[str, bytes]:
    """The files of the output at `folder` by name (not a lock or staging folder inside it,
    which debris() reports)."""
    return {
        path.relative_to(folder).as_posix(): path.read_bytes()
        for path in folder.rglob("*")
        if path.is_file() and not own_entry(path.relative_to(folder).parts[0])
    }


def whole_output(folder: Path) -> bool:
    """Every file under `folder` one its manifest lists, and every one it lists there."""
    manifest = read_manifest(folder)
    return manifest is not None and manifest["files"] == sorted(set(held(folder)) - {MANIFEST})


def debris(out: Path) -> list[str]:
    """What this package leaves beside or inside an output while it writes: locks, staging
    and moved-aside folders, temporaries."""
    places = [*out.parent.iterdir(), *(out.rglob("*") if out.is_dir() else [])]
    return sorted(
        p.name
        for p in places
        if (".smarla-" in p.name and p.name.endswith((".partial", ".old")))
        or p.name.endswith(".smarla.lock")
        or ".tmp" in p.name
    )


def left_by_the_kill(out: Path, earlier: dict[str, bytes]) -> str:
    """earlier: the earlier output byte for byte; new: a whole output of another run; moved
    aside: nothing under the name, the earlier output byte for byte in a hidden folder beside
    it; half moved: a folder staged in place past its manifest (what the next run finishes)."""
    if out.is_dir() and held(out) == earlier:
        return "earlier"
    if out.is_dir() and whole_output(out) and not list(out.glob(".smarla-*.partial")):
        return "new"
    if not out.exists():
        aside = list(out.parent.glob(f".{out.name}.smarla-*.partial.old"))
        if len(aside) == 1 and held(aside[0]) == earlier:
            return "moved aside"
        return "nothing"
    staged = list(out.glob(".smarla-*.partial"))
    if len(staged) == 1 and not (staged[0] / MANIFEST).exists() and (out / MANIFEST).is_file():
        return "half moved"
    return "mixed"


def recovered(args: list, out: Path, verb: str, earlier: dict[str, bytes], cwd: Path) -> str:
    """The next run into `out` without --overwrite: refused, as an earlier output is there
    (the earlier one, or the killed run's, whole); returns which, once nothing is left of
    the kill."""
    result = run_cli(args, cwd)
    assert result.returncode == 1, result.stderr
    assert f"holds the results of an earlier `smarla {verb}`" in result.stderr, result.stderr
    assert not debris(out), debris(out)
    if held(out) == earlier:
        return "earlier"
    assert whole_output(out) and read_manifest(out)["written_by"] == f"smarla {verb}"
    return "new"


# -- inputs ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """A small SMARLA monitor, its training log, a test log of other episodes, a SAMPLES
    folder of one case."""
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla import SafetyMonitor

    folder = tmp_path_factory.mktemp("kills")
    train = write_log(folder / "train.mcap", [(100 + i, 4 + i % 5, i % 3 == 0) for i in range(40)],
                      state_dim=4)  # fmt: skip
    test = write_log(folder / "test.mcap", [(500 + i, 4 + i % 5, i % 3 == 0) for i in range(12)],
                     state_dim=4)  # fmt: skip
    monitor = folder / "monitor.npz"
    SafetyMonitor.fit(load_corpus([train]), d=2.0, trees=2, holdout=0).save(monitor)
    for part, log in (("train", train), ("test", test)):
        (folder / "samples" / "case" / part).mkdir(parents=True)
        shutil.copy(log, folder / "samples" / "case" / part / log.name)
    return {"monitor": monitor, "train": train, "test": test, "samples": folder / "samples"}


@pytest.fixture
def dataset(inputs, tmp_path, monkeypatch) -> str:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    dataset_id = "kills/source-v0"
    result = run_cli(["export", "minari", inputs["test"], "--dataset-id", dataset_id], tmp_path)
    assert result.returncode == 0, result.stderr
    return dataset_id


def verb_args(verb: str, inputs: dict[str, Path], out: Path, dataset_id: str = "") -> list:
    """The verb's command line writing the folder `out`."""
    monitor, train, test = inputs["monitor"], inputs["train"], inputs["test"]
    return {
        "replay": ["replay", monitor, test, "--out", out],
        "evaluate": ["evaluate", monitor, test, "--out", out],
        "viz": ["viz", monitor, test, "--out", out.with_suffix(".rrd"), "--pictures", out],
        "compare": ["compare", train, "--test", test, "--out", out, "--seeds", "1"],
        "analyse": ["analyse", inputs["samples"], "--out", out],
        "annotate": ["annotate", test, "--agent", "door_agents:q", "--out", out],
        "import minari": ["import", "minari", dataset_id, "--out", out],
    }[verb]


def dated(out: Path) -> None:
    """The earlier output's manifest dated long ago: told apart from a new run's, whose files
    may be byte for byte the same (its manifest otherwise too, within a second)."""
    import json

    manifest = read_manifest(out)
    manifest["finished"] = "2000-01-01T00:00:00+00:00"
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")


def fresh_rrd(args: list) -> None:
    """viz's --out file removed before a run (its --overwrite is also its --pictures')."""
    if args[0] == "viz":
        Path(args[args.index("--out") + 1]).unlink(missing_ok=True)


IN_A_PROCESS = ("analyse", "compare")  # their fits use OpenMP (see _STOPPED_COMMAND)


def kill_each_stage(verb, args, out, cwd, stages) -> dict[str, list[str]]:
    """Kills `args` (writing `out` with --overwrite over an earlier output of its own) at each
    (mode, stage); checks what each kill left and what the next run recovered. Returns the
    stages by what they left."""
    seen: dict[str, list[str]] = {}
    for mode_name, stage in stages:
        dated(out)
        earlier = held(out)
        with mode(mode_name):
            fresh_rrd(args)
            orphans = kill_at(stage, [*args, "--overwrite"], cwd, mode_name=mode_name,
                              process=verb in IN_A_PROCESS)  # fmt: skip
            assert not orphans, (verb, stage, orphans)
            left = left_by_the_kill(out, earlier)
            assert left == LEFT[stage], (verb, mode_name, stage, left, debris(out))
            fresh_rrd(args)
            after = recovered(args, out, verb, earlier, cwd)
        # A kill after the commit point leaves the new output (finished by the next run).
        assert after == ("earlier" if LEFT[stage] in ("earlier", "moved aside") else "new")
        words = seen.setdefault(left, [])
        words += [] if STAGE_WORDS[stage] in words else [STAGE_WORDS[stage]]
    return seen


STAGE_WORDS = {
    "writing": "a file half written",
    "staged": "staged",
    "exchanged": "just exchanged",
    "moved aside": "between the two renames",
    "moved in": "after them",
    "noted": "the earlier entries noted",
    "manifest in": "its manifest in",
    "entry in": "one entry in",
    "entries in": "every entry in",
}
LEFT_WORDS = {
    "earlier": "the earlier output byte for byte",
    "new": "the new one whole",
    "moved aside": "nothing under the name, the earlier output byte for byte in "
    "`.OUT.smarla-PID.partial.old`, which the next run moves back",
    "half moved": "the new manifest in and entries still staged inside, which the next run "
    "moves in (the new output whole, the earlier files gone last)",
}
MODE_WORDS = {"exchange": "with exchange", "no exchange": "without (two renames: NFS, SMB, "
              "FUSE)", "in place": "staged in place (a mount point)"}  # fmt: skip


def stages_in_words(stages) -> str:
    by_mode: dict[str, list[str]] = {}
    for mode_name, stage in stages:
        by_mode.setdefault(mode_name, []).append(STAGE_WORDS[stage])
    return f"{len(stages)}: " + "; ".join(
        f"{MODE_WORDS[mode_name]}: {', '.join(words)}" for mode_name, words in by_mode.items()
    )


# -- every folder verb at every stage -------------------------------------------------------
ALL_STAGES = [(mode_name, stage) for mode_name, stages in STAGES_BY_MODE.items()
              for stage in stages]  # fmt: skip
SOME_STAGES = [("exchange", "writing"), ("exchange", "exchanged"), ("no exchange", "moved aside"),
               ("in place", "manifest in")]  # fmt: skip


@pytest.mark.slow  # forks and kills
@pytest.mark.parametrize(
    "verb, stages",
    [
        ("replay", ALL_STAGES),
        ("evaluate", SOME_STAGES),
        ("viz", SOME_STAGES),
        ("analyse", SOME_STAGES[1:2]),
        ("compare", SOME_STAGES[1:2]),
        ("annotate", ALL_STAGES),
        ("import minari", SOME_STAGES),
    ],
)
def test_a_verb_killed_at_each_stage_leaves_one_whole_output(
    verb, stages, inputs, dataset, tmp_path
) -> None:
    out = tmp_path / "out"
    args = verb_args(verb, inputs, out, dataset)
    first = [*args, "--csv"] if verb == "replay" else args  # risk.csv: an earlier file to go
    result = run_cli(first, tmp_path)
    assert result.returncode == 0, result.stderr
    seen = kill_each_stage(verb, args, out, tmp_path, stages)
    fresh_rrd(args)
    result = run_cli([*args, "--overwrite"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert whole_output(out) and not debris(out), debris(out)
    shown = {"viz": "viz --pictures"}.get(verb, verb)
    document_row(
        f"`smarla {shown}` killed with SIGKILL over its earlier output at each stage",
        stages_in_words(stages),
        "; ".join(f"{', '.join(words)}: {LEFT_WORDS[left]}" for left, words in seen.items())
        + f'; each time the next run without --overwrite refused in one line ("holds the '
        f'results of an earlier `smarla {verb}`") and no hidden folder, lock or temporary '
        "left, with it a whole new output; no process of the killed run's left",
        "nothing (the killed run's output, where it stopped before its commit)",
    )


@pytest.mark.slow  # forks and kills
def test_a_first_run_killed_leaves_nothing_under_the_name(inputs, tmp_path) -> None:
    stages = ("writing", "staged")
    for stage in stages:
        out = tmp_path / stage
        args = verb_args("replay", inputs, out)
        assert not kill_at(stage, args, tmp_path)
        assert not out.exists()  # hidden staging beside it at most: nothing that looks done
        result = run_cli(args, tmp_path)
        assert result.returncode == 0, result.stderr
        assert whole_output(out) and not debris(out), debris(out)
    document_row(
        "`smarla replay` into a new folder killed with SIGKILL before its commit",
        f"{len(stages)}: a file half written, staged",
        "no folder under the name, only its hidden staging folder beside it; the next replay "
        "removes it and succeeds",
        "the run's results",
    )


@pytest.mark.slow  # mounts a tmpfs (root), forks and kills
def test_a_mount_point_killed_mid_move_is_finished_by_the_next_run(inputs, tmp_path) -> None:
    """A real mount point as --out (staged in place, as no rename can move it): the earlier
    output as it was before the new manifest, the new one finished by the next run after it,
    which never says the folder holds files smarla did not write."""
    out = tmp_path / "mounted"
    out.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(out)],
                             capture_output=True)  # fmt: skip
    if mounted.returncode != 0:
        pytest.skip(f"mounting a tmpfs needs root ({mounted.stderr.decode().strip()[:80]})")
    stages = ("noted", "manifest in", "entry in", "entries in")
    try:
        args = verb_args("replay", inputs, out)
        for stage in stages:
            assert run_cli([*args, "--csv", "--overwrite"], tmp_path).returncode == 0
            dated(out)
            earlier = held(out)
            assert not kill_at(stage, [*args, "--overwrite"], tmp_path)
            assert left_by_the_kill(out, earlier) == LEFT[stage]
            after = recovered(args, out, "replay", earlier, tmp_path)
            assert after == ("earlier" if stage == "noted" else "new")
            assert ("risk.csv" in held(out)) == (after == "earlier")  # the earlier-only file
            assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [MANIFEST]
    finally:
        subprocess.run(["umount", str(out)], check=True)
    document_row(
        "`smarla replay --overwrite` into a mount point (a tmpfs) killed with SIGKILL mid-move",
        f"{len(stages)}: {', '.join(STAGE_WORDS[stage] for stage in stages)}",
        "before its new manifest, the earlier output byte for byte (and its risk.csv); after "
        "it, the next run moves the staged entries in and the earlier risk.csv out, then says "
        '"holds the results of an earlier `smarla replay`", never "holds files smarla did not '
        'write" (it found the earlier files deleted, the new manifest in and risk.parquet '
        "missing)",
        "nothing",
    )


# -- files: a monitor, a recording ------------------------------------------------------------
@pytest.mark.slow  # forks and kills
def test_a_killed_train_leaves_its_monitor_file_as_it_was(inputs, tmp_path) -> None:
    """The monitor file as it was (or absent) after the kill, the killed run's temporary (a
    full-size `.m.tmpPID.npz`, or its writer's own) removed by the next train to that name."""
    cases = (("file written", False), ("writing", True))
    for stage, earlier in cases:
        out = tmp_path / f"{stage.replace(' ', '-')}.npz"
        args = ["train", inputs["train"], "--out", out, "--model", "smarla", "--d", "2",
                "--overwrite"]  # fmt: skip
        if earlier:
            shutil.copy(inputs["monitor"], out)
        before = out.read_bytes() if earlier else None
        assert not kill_at(stage, args, tmp_path)
        assert debris(out), "the kill left no temporary: it missed its stage"
        assert (out.read_bytes() if out.exists() else None) == before
        result = run_cli(args, tmp_path)
        assert result.returncode == 0, result.stderr
        assert out.read_bytes() != before and not debris(out), debris(out)
    document_row(
        "`smarla train` killed with SIGKILL while it writes the monitor file",
        "2: its writer's temporary half written over an earlier monitor; a full-size "
        "`.M.tmpPID.npz` into a new name",
        "the monitor file as it was (or no file); the killed run's temporary removed by the "
        "next write to that name, its PID gone (it stayed for good before issue 48)",
        "the run's monitor",
    )


@pytest.mark.slow  # forks and kills
def test_a_killed_viz_leaves_its_recording_as_it_was(inputs, tmp_path) -> None:
    out = tmp_path / "v.rrd"
    args = ["viz", inputs["monitor"], inputs["test"], "--out", out]
    assert run_cli(args, tmp_path).returncode == 0
    before = out.read_bytes()
    assert not kill_at("file written", [*args, "--overwrite"], tmp_path)
    assert out.read_bytes() == before and debris(out)  # its temporary, for the next run
    assert run_cli([*args, "--overwrite"], tmp_path).returncode == 0 and not debris(out)
    document_row(
        "`smarla viz --overwrite` killed with SIGKILL once its .rrd is written, before the move",
        "1",
        "the earlier .rrd byte for byte; the temporary removed by the next viz to that name",
        "the run's recording",
    )


# -- children: none outlives its parent ---------------------------------------------------------
@pytest.mark.slow  # forks, and a forked writer killed with its parent
def test_a_killed_export_takes_its_hdf5_writer_and_blocks_no_retry(inputs, tmp_path, monkeypatch):
    """The forked HDF5 writer dies with the export (it kept the dataset's lock and wrote on,
    orphaned, for minutes); the retry is not told another run writes it, and succeeds."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    args = ["export", "minari", inputs["test"], "--dataset-id", "kills/killed-v0"]
    orphans = kill_at("hdf5 writer", args, tmp_path)
    assert not orphans, orphans
    result = run_cli(args, tmp_path)
    assert result.returncode == 0, result.stderr
    assert not list(tmp_path.glob(".smarla-export-*")) and not list(tmp_path.rglob("*.lock"))
    document_row(
        "`smarla export minari` killed with SIGKILL while its forked HDF5 writer writes",
        "1",
        "the writer dies with it (the kernel's parent-death signal): no dataset under the id, "
        "the lock released; the retry removes the staging folder and succeeds (the writer "
        "used to run on orphaned, holding the lock: every retry said another run writes it)",
        "the run's dataset",
    )


# Two pool workers each in one C call that never lets another thread of theirs run.
_GIL_HOLDING_MAP = (
    "from smarla_logs.io.backends import Processes; "
    "Processes(2).map(sum, [range(10**12), range(10**12 + 1)])"
)


@pytest.mark.slow  # spawns workers, kills their parent
def test_pool_workers_die_with_their_parent_even_while_holding_the_gil(tmp_path) -> None:
    """A watch thread in each worker could not run while its task held the GIL: killed, the
    parent left its workers and the resource tracker running (3 processes); the kernel's
    parent-death signal takes them at once."""
    process = subprocess.Popen([sys.executable, "-c", _GIL_HOLDING_MAP], start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(descendants(process.pid)) < 3:  # the tracker and both workers
            assert process.poll() is None and time.monotonic() < deadline, "no workers"
            time.sleep(0.05)
        time.sleep(1.0)  # in their task
        below = descendants(process.pid)
    finally:
        process.kill()
        process.wait()
    assert not still_running(below, seconds=5)
    document_row(
        "a process pool's parent killed with SIGKILL while its tasks hold the GIL",
        "1 (2 workers)",
        "the workers and the resource tracker gone within 5 s (a watch thread in each worker "
        "never ran: all 3 ran on)",
        "the tasks in flight",
    )


@pytest.mark.slow  # the real command in a process of its own, killed
def test_a_killed_parallel_replay_leaves_no_process(inputs, tmp_path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    for i in range(4):
        episodes = [(10_000 + 1000 * i + e, 40, e % 3 == 0) for e in range(300)]
        write_log(logs / f"t{i}.mcap", episodes, state_dim=4)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "smarla_logs.cli", "replay", str(inputs["monitor"]),
               str(logs), "--jobs", "2", "--out", str(out)]  # fmt: skip
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while len(descendants(process.pid)) < 3 and process.poll() is None:
            assert time.monotonic() < deadline, "the workers never started"
            time.sleep(0.02)
        below = descendants(process.pid)
    finally:
        process.kill()
        process.wait()
    assert len(below) >= 3, "the replay ended before its workers could be killed"
    assert not still_running(below, seconds=5)
    assert not out.exists()
    result = run_cli(["replay", inputs["monitor"], logs, "--jobs", "2", "--out", out], tmp_path)
    assert result.returncode == 0, result.stderr
    assert whole_output(out) and not debris(out)
    document_row(
        "`smarla replay --jobs 2` killed with SIGKILL while its workers replay",
        "1",
        "its 2 workers and the resource tracker gone within 5 s (they ran on), no folder "
        "under the name; the next replay succeeds",
        "the run's results",
    )


@pytest.mark.slow  # starts the rerun binary, kills the command
def test_a_killed_viz_web_takes_the_web_viewer_with_it(inputs, tmp_path) -> None:
    """Rerun's web server, in a session of its own, dies with the killed `smarla viz --web`
    (it stayed, listening on 127.0.0.1)."""
    if shutil.which("rerun") is None:
        pytest.skip("no rerun binary")
    command = [sys.executable, "-m", "smarla_logs.cli", "viz", str(inputs["monitor"]),
               str(inputs["test"]), "--out", str(tmp_path / "v.rrd"), "--web"]  # fmt: skip
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)  # fmt: skip
    try:
        for line in process.stdout:
            if "web viewer on 127.0.0.1" in line:
                break
        else:
            raise AssertionError("viz --web never served")
        below = descendants(process.pid)
        named = [command_of(pid) for pid in below]
    finally:
        process.kill()
        process.wait()
        process.stdout.close()
    assert any("--serve-web" in command for command in named), named
    assert not still_running(below, seconds=5)
    document_row(
        "`smarla viz --web` killed with SIGKILL while it serves",
        "1",
        "Rerun's web server (the rerun binary, in a session of its own) gone within 5 s: "
        "started as the binary itself with the kernel's parent-death signal (the `rerun` "
        "wrapper and the binary it started stayed, listening on 127.0.0.1)",
        "-",
    )


# -- what a kill left, planted: the next run's recovery, in this process ------------------------
DEAD_PID = 4194305  # above Linux's largest pid_max (2^22): no process has it


def test_a_failing_run_after_a_kill_between_the_renames_keeps_the_earlier_results(
    inputs, tmp_path, monkeypatch
) -> None:
    """What a kill between the two renames of a commit without exchange leaves (nothing
    under the name, the earlier results moved aside, the killed run's staging), then a run
    into the name that fails: it used to remove the moved-aside results too, leaving nothing;
    now the earlier results are back under their name, byte for byte."""
    import errno

    from smarla_logs.pipeline import replay as verb

    out = tmp_path / "out"
    args = verb_args("replay", inputs, out)
    assert run_cli(args, tmp_path).returncode == 0
    earlier = held(out)
    out.rename(tmp_path / f".out.smarla-{DEAD_PID}.partial.old")
    (tmp_path / f".out.smarla-{DEAD_PID}.partial").mkdir()
    (tmp_path / ".out.smarla.lock").write_bytes(b"")

    def failing(folder, name, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(verb, "write_output", failing)
    result = run_cli([*args, "--overwrite"], tmp_path)
    assert result.returncode == 1 and "No space left on device" in result.stderr, result.stderr
    assert held(out) == earlier and not debris(out), debris(out)


def test_a_move_in_place_past_its_manifest_is_finished_not_refused(inputs, tmp_path) -> None:
    """A folder staged in place whose new manifest is in but whose entries are not (planted
    as a kill leaves it): the next run's check finishes the move, then judges the folder as
    the output it is, not as files smarla did not write."""
    out = tmp_path / "out"
    args = verb_args("replay", inputs, out)
    assert run_cli([*args, "--csv"], tmp_path).returncode == 0
    staging = out / f".smarla-{DEAD_PID}.partial"
    going = out / f".smarla-{DEAD_PID}.partial.old"
    staging.mkdir()
    going.mkdir()
    (going / ".smarla-replaced.json").write_text('["risk.csv"]')
    (staging / "risk.parquet").write_bytes(b"the new risk")
    (staging / "decisions.csv").write_bytes(b"the new decisions")
    manifest = read_manifest(out)
    manifest["files"] = ["decisions.csv", "risk.parquet"]
    import json

    (out / MANIFEST).write_text(json.dumps(manifest))  # the commit point, passed
    result = run_cli(args, tmp_path)
    assert result.returncode == 1 and "earlier `smarla replay`" in result.stderr, result.stderr
    assert held(out) == {MANIFEST: (out / MANIFEST).read_bytes(), "risk.parquet": b"the new risk",
                         "decisions.csv": b"the new decisions"}  # fmt: skip
    assert not debris(out), debris(out)


def test_dead_writers_temporaries_go_and_live_ones_stay(tmp_path) -> None:
    """`.NAME.tmpPID.SUFFIX` (and its own writer's `..NAME.tmpPID.tmpPID.SUFFIX`) of a gone
    PID are removed by the next write to that name; a live process's, and other names, are
    kept."""
    target = tmp_path / "m.npz"
    names = {
        f".m.tmp{DEAD_PID}.npz": False,
        f"..m.tmp{DEAD_PID}.tmp{DEAD_PID}.npz": False,
        f".m.tmp{os.getppid()}.npz": True,  # a live process's (this one's parent)
        f".m.tmp{DEAD_PID}.zip": True,  # another name's
        f".mm.tmp{DEAD_PID}.npz": True,
        "m.npz.tmp1": True,
    }
    for name in names:
        (tmp_path / name).write_bytes(b"x")
    atomic.atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert {name: (tmp_path / name).exists() for name in names} == names


def test_a_dataset_an_export_moved_aside_when_killed_is_moved_back(tmp_path) -> None:
    """An export with --overwrite killed between the two renames of a replace without exchange
    (planted as it leaves it: the earlier dataset moved aside into the dead export's staging
    root, nothing under its name): the next export's clean-up moves it back before removing
    the staging root, instead of deleting it with the root. Where something took its place,
    that stays."""
    pytest.importorskip("minari")
    from recorders.minari_staging import STAGING_PREFIX, remove_stale_staging

    root = tmp_path / "datasets"
    staging = root / f"{STAGING_PREFIX}{DEAD_PID}-abcd1234"
    (staging / "ns" / "name-v0.old" / "data").mkdir(parents=True)
    (staging / "ns" / "name-v0.old" / "data" / "main_data.hdf5").write_bytes(b"the earlier")
    (staging / "ns" / "other-v0.old").mkdir()
    (staging / "ns" / "other-v0.old" / "x").write_bytes(b"moved aside")
    (root / "ns" / "other-v0").mkdir(parents=True)
    (root / "ns" / "other-v0" / "x").write_bytes(b"in its place")
    assert remove_stale_staging(root, restore_into=root) == [staging]
    assert (root / "ns/name-v0/data/main_data.hdf5").read_bytes() == b"the earlier"
    assert (root / "ns/other-v0/x").read_bytes() == b"in its place"
    assert not staging.exists()
