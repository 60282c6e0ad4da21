"""Misuses of the `smarla` command and what each must give: the source of docs/cli.md's table
(written by `python tools/cli_doc.py`) and of tests/test_cli.py."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "cli.md"
SAMPLE = "sample_logs/cartpole/train"


@dataclass(frozen=True)
class Misuse:
    args: str  # {tmp}: a scratch folder holding afile, bad.npz, starts.json, logs.mcap, monitor.npz
    exit_code: int
    says: str  # must appear in what it prints


MISUSES = [
    Misuse("", 2, "Usage: smarla"),
    Misuse("nosuch", 2, "No such command 'nosuch'"),
    Misuse("--bogus", 2, "No such option: --bogus"),
    Misuse(f"train {SAMPLE}", 2, "Missing option '--out'"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --trees notanint", 2, "'--trees'"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --trees 0", 2, "greater than or equal to 1"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --trees -3", 2, "greater than or equal to 1"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --seed -1", 2, "greater than or equal to 0"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --seed 4294967296", 2, "less than or equal"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --d inf", 2, "finite number > 0"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --d 0", 2, "finite number > 0"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --d 1e-300", 1, "too fine"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --d 1e9", 1, "gives 1 abstract state"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --features bogus", 2, "'bogus' is not one of"),
    Misuse(f"train {SAMPLE} --out {{tmp}}/m.npz --train-on steps", 2, "'steps' is not one of"),
    Misuse("train {tmp}/afile --out {tmp}/m.npz", 1, "not an MCAP file"),
    Misuse("train {tmp}/no[/]such --out {tmp}/m.npz", 1, "no[/]such: no such file or folder"),
    Misuse("replay {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/r --threshold 2", 2, "[0, 1]"),
    Misuse("replay {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/r --threshold -1", 2, "[0, 1]"),
    Misuse("replay {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/r --threshold nan", 2, "[0, 1]"),
    Misuse("replay {tmp}/nosuch.npz {tmp}/logs.mcap --out {tmp}/r", 1, "no such monitor file"),
    Misuse("replay {tmp}/afile {tmp}/logs.mcap --out {tmp}/r", 1, "not a smarla monitor file"),
    Misuse("replay {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/afile", 1, "not a folder"),
    Misuse("replay {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/r --csv --jobs 2", 2, "'--csv'"),
    Misuse("evaluate {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/afile", 1, "not a folder"),
    Misuse("viz {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/afile/x.rrd", 1, "not a folder"),
    Misuse("viz {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}", 1, "is a folder"),
    Misuse(
        "viz {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/x.rrd --episode 999",
        1,
        "episode 999 is not in the given logs",
    ),
    Misuse("select-level {tmp}/logs.mcap --trees 0", 2, "greater than or equal to 1"),
    Misuse("select-level {tmp}/logs.mcap --method guess", 2, "'guess' is not one of"),
    Misuse("select-level {tmp}/logs.mcap --test {tmp}/logs.mcap", 2, "--method paper"),
    Misuse("train {tmp}/logs.mcap --out {tmp}/m.npz --false-alarm-rate 0", 2, "strictly between"),
    Misuse("train {tmp}/logs.mcap --out {tmp}/m.npz --model forest", 2, "'forest' is not one of"),
    Misuse(
        "train {tmp}/logs.mcap --out {tmp}/m.npz --model hybrid --features frequency",
        2,
        "own features",
    ),
    Misuse("train {tmp}/logs.mcap --out {tmp}/m.npz --trees 50", 2, "chooses its own trees"),
    Misuse("analyse sample_logs --out {tmp}/a --train-on prefixes", 2, "own training rows"),
    Misuse("evaluate {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/e --seeds 0", 2, "--seeds"),
    Misuse(
        "evaluate {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/e --train {tmp}/afile",
        1,
        "not an MCAP file",
    ),
    Misuse("record pong --out {tmp}/x", 1, "unknown case 'pong'; known cases: cartpole"),
    Misuse("record --out {tmp}/x", 2, "give a CASE, or --env ENV_ID --unsafe-when RULE"),
    Misuse("record --env CartPole-v1 --out {tmp}/x --agent a:b", 2, "--env needs --unsafe-when"),
    Misuse("record cartpole --unsafe-when terminated --out {tmp}/x", 2, "goes with --env"),
    Misuse("record cartpole --start-states {tmp}/afile --out {tmp}/x", 1, "not JSON"),
    Misuse("train-agent pong --out {tmp}/a.zip", 1, "unknown case 'pong'"),
    Misuse("record cartpole --out {tmp}/x --episodes 0", 2, "greater than or equal to 1"),
    Misuse("record cartpole --out {tmp}/x --shard-size 0", 2, "greater than or equal to 1"),
    Misuse("record cartpole --out {tmp}/x --seed -1", 2, "greater than or equal to 0"),
    Misuse("record cartpole --out {tmp}/x --seed 9223372036854775808", 2, "less than or equal"),
    Misuse(
        "record cartpole --out {tmp}/x --seed 9223372036854775800 --episodes 10",
        2,
        "largest episode id",
    ),
    Misuse("record cartpole --out {tmp}/x --jobs 0", 2, "greater than or equal to 1"),
    Misuse("record cartpole --out {tmp}/x --resume --overwrite", 2, "give one"),
    Misuse(
        "record cartpole --out {tmp}/x --resume --start-states {tmp}/starts.json",
        1,
        "--resume needs a local --out folder and no --start-states",
    ),
    Misuse("reproduce --out {tmp}/run --scale huge", 2, "'huge' is not one of"),
    Misuse("reproduce --out {tmp}/run --case pong", 2, "'pong' is not one of"),
    Misuse("inspect {tmp}/missing.mcap", 1, "missing.mcap: no such file"),
    Misuse("inspect {tmp}/bad.npz", 1, "bad.npz: not a smarla monitor file"),
    Misuse("annotate {tmp}/logs.mcap --out {tmp}/a", 2, "Missing option '--agent'"),
    Misuse(
        "annotate {tmp}/logs.mcap --agent recorders/shipped_agents/cartpole.zip --out {tmp}/a",
        1,
        "logged states have 3 numbers, the agent 'cartpole.zip' expects 4",
    ),
    Misuse(
        "annotate {tmp}/logs.mcap --agent recorders/shipped_agents/cartpole.zip --out {tmp}",
        1,
        "is one of the logs to annotate",
    ),
    Misuse("import minari nobody/nothing-v0 --out {tmp}/m", 1, "no such local Minari dataset"),
    Misuse("train {tmp}/logs.mcap --out {tmp}/m.npz --confidence 1", 2, "strictly between"),
    Misuse("train {tmp}/logs.mcap --out {tmp}/m.npz --confidence 0", 2, "strictly between"),
    Misuse(
        f"train {SAMPLE} --out {{tmp}}/m.npz --false-alarm-rate 0.01 --confidence 0.99",
        1,
        "at 99% confidence needs 459 safe calibration episodes",
    ),
    Misuse("calibrate {tmp}/monitor.npz {tmp}/other.mcap", 2, "Missing option '--out'"),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/other.mcap --out {tmp}/n.npz --confidence 1.5",
        2,
        "strictly between",
    ),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/other.mcap --out {tmp}/n.npz --false-alarm-rate 1",
        2,
        "strictly between",
    ),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/other.mcap --out {tmp}/n.npz --confidence 0.9 "
        "--marginal",
        2,
        "not both",
    ),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/other.mcap --out {tmp}/n.npz",
        1,
        "8 safe episodes; a 5.0% false-alarm budget needs at least 19",
    ),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/logs.mcap --out {tmp}/n.npz",
        1,
        "one of the logs the monitor's model was fitted on",
    ),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/wide.mcap --out {tmp}/n.npz",
        1,
        "observations of size 5, the monitor's training logs had 3",
    ),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/three.mcap --out {tmp}/n.npz",
        1,
        "logs have 3 actions, monitor expects 2",
    ),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/empty.mcap --out {tmp}/n.npz",
        1,
        "empty.mcap: no complete episodes",
    ),
    Misuse("calibrate {tmp}/afile {tmp}/other.mcap --out {tmp}/n.npz", 1, "not a smarla monitor"),
    Misuse("calibrate {tmp}/monitor.npz {tmp}/afile --out {tmp}/n.npz", 1, "not an MCAP file"),
    Misuse("calibrate {tmp}/monitor.npz {tmp}/other.mcap --out {tmp}", 1, "is a folder"),
    Misuse(
        "calibrate {tmp}/monitor.npz {tmp}/other.mcap --out {tmp}/monitor.npz",
        1,
        "is the monitor being recalibrated",
    ),
    Misuse("check {tmp}/monitor.npz", 2, "Missing argument"),
    Misuse("check {tmp}/afile {tmp}/other.mcap", 1, "not a smarla monitor file"),
    Misuse("check {tmp}/monitor.npz {tmp}/afile", 1, "not an MCAP file"),
    Misuse("check {tmp}/monitor.npz {tmp}/empty.mcap", 1, "empty.mcap: no complete episodes"),
    Misuse("check {tmp}/monitor.npz {tmp}/wide.mcap", 1, "observations of size 5"),
    Misuse("check {tmp}/monitor.npz {tmp}/three.mcap", 1, "logs have 3 actions"),
    Misuse("check {tmp}/monitor.npz {tmp}/unsafe.mcap", 1, "no safe episodes"),
    Misuse("inspect {tmp}/nosuch.npz", 1, "nosuch.npz: no such file"),
    Misuse(
        "export minari {tmp}/logs.mcap --dataset-id x/cartpole-v0", 1, "not a Minari dataset id"
    ),
    Misuse("import minari ns/name --out {tmp}/m", 1, "'ns/name': not a Minari dataset id"),
    Misuse(
        "annotate {tmp}/logs.mcap --agent {tmp}/logs.mcap --out {tmp}/a",
        1,
        "not a stable-baselines3 DQN zip",
    ),
]


def smarla_command() -> list[str]:
    """The installed console script beside this Python (the real entry point)."""
    script = Path(sys.executable).parent / "smarla"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "smarla_logs.cli"]


def prepare(folder: Path) -> None:
    """afile (not a log), bad.npz (not a monitor), starts.json (one Cart-Pole start),
    logs.mcap (a small synthetic corpus) and monitor.npz (fitted on it); for calibrate and
    check: other.mcap (more of the same source), wide.mcap (observations of size 5),
    three.mcap (3 actions), empty.mcap (no episodes), unsafe.mcap (no safe episode)."""
    sys.path.insert(0, str(REPO / "tests"))
    from synthetic import write_log

    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla import SafetyMonitor

    (folder / "afile").write_text("not a log")
    (folder / "bad.npz").write_text("not a monitor")
    (folder / "starts.json").write_text("[[0.0, 0.0, 0.0, 0.0]]")
    logs = write_log(folder / "logs.mcap", [(i, 5, i % 3 == 0) for i in range(12)])
    SafetyMonitor.fit(load_corpus([logs]), d=5.0, n_trees=3, holdout=0).save(folder / "monitor.npz")
    episodes = [(100 + i, 5, i % 3 == 0) for i in range(12)]
    write_log(folder / "other.mcap", episodes)
    write_log(folder / "wide.mcap", episodes, state_dim=5)
    write_log(folder / "three.mcap", episodes, n_actions=3)
    write_log(folder / "empty.mcap", [])
    write_log(folder / "unsafe.mcap", [(200 + i, 5, True) for i in range(4)])


def run(misuse: Misuse, folder: Path) -> subprocess.CompletedProcess:
    """The misuse through the `smarla` entry point in this process (cli_run.py), from the
    repository's folder."""
    from cli_run import run_cli

    return run_cli(misuse.args.format(tmp=folder).split(), REPO)


def message(result: subprocess.CompletedProcess, folder: Path) -> str:
    """The line a user reads: the error box's text for a usage error, else the first line."""
    lines = (result.stderr or result.stdout).replace(str(folder), "TMP").splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("╭─ Error")), None)
    if start is not None:
        box = []
        for line in lines[start + 1 :]:
            if line.startswith("╰"):
                break
            box.append(line.strip("│ "))
        return " ".join(part for part in box if part)
    return next((line.strip() for line in lines if line.strip()), "")


def row_line(misuse: Misuse, said: str) -> str:
    command = f"smarla {misuse.args.replace('{tmp}', 'TMP')}".strip()
    return f"| `{command}` | {said.replace('|', '/')} | {misuse.exit_code} |"
