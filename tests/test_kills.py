"""Kills (issue 48, item 4): every verb SIGKILLed at each moment of its write leaves the earlier
output under its name or the new one whole (with the atomic exchange, with the two-rename
fallback of NFS, SMB or FUSE, staged in place as a mount point is), and no process of its own
running; the next run recovers what the kill left (never deleting the earlier results) and
succeeds, leaving no hidden debris.

A verb is killed in a forked copy of this process (run_cli: no interpreter start-up), stopped
at a named moment of staged_outputs (its `_step`) or half-way through writing a file (atomic's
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
from fault_doc import document_count
from synthetic import write_log

from smarla_logs.io import atomic, backends, staged_outputs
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
    saved = staged_outputs._exchange, staged_outputs._staged_inside
    if name == "no exchange":
        staged_outputs._exchange = lambda a, b: False
    elif name == "in place":
        staged_outputs._staged_inside = lambda out: Path(out).is_dir()
    try:
        yield
    finally:
        staged_outputs._exchange, staged_outputs._staged_inside = saved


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
            real_step = staged_outputs._step

            def step(name: str) -> None:
                if name == stage:
                    stop()
                real_step(name)

            staged_outputs._step = step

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


def kill_each_stage(verb, args, out, cwd, stages) -> list[str]:
    """Kills `args` (writing `out` with --overwrite over an earlier output of its own) at each
    (mode, stage); checks what each kill left and what the next run recovered. Returns a line
    per kill."""
    seen = []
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
        seen.append(f"{mode_name}: {stage} -> {left} -> {after}")
    return seen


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
        ("analyse", SOME_STAGES[1:3]),
        ("compare", SOME_STAGES[1:3]),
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
    assert len(seen) == len(stages)
    fresh_rrd(args)
    result = run_cli([*args, "--overwrite"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert whole_output(out) and not debris(out), debris(out)
