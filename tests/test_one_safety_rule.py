"""One safety rule per corpus (issue 48, item 5): logs labelled by different rules (metadata
`safety_rule`) are refused together, in one line naming both rules and a file of each, by every
verb that fits or judges, and by `record --append`, as logs of another case or agent are."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_misuses import message
from cli_run import run_cli
from synthetic import write_log

from smarla_logs import api
from smarla_logs.base.errors import RecordingError
from smarla_logs.pipeline.record import shipped_agent

REPO = Path(__file__).resolve().parents[1]
RULE, OTHER_RULE = "unsafe when told", "unsafe when terminated"


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    from smarla_logs.corpus import load_corpus
    from smarla_logs.monitors.smarla import SafetyMonitor

    folder = tmp_path_factory.mktemp("rules")
    logs = write_log(folder / "logs.mcap", [(i, 5, i % 3 == 0) for i in range(12)])
    SafetyMonitor.fit(load_corpus([logs]), d=5.0, trees=3, holdout=0).save(folder / "m.npz")
    mixed = folder / "mixed"
    mixed.mkdir()
    write_log(mixed / "a.mcap", [(100 + i, 5, i % 3 == 0) for i in range(12)])
    write_log(
        mixed / "b.mcap", [(200 + i, 5, i % 2 == 0) for i in range(12)], safety_rule=OTHER_RULE
    )
    for part, first, rule in (("train", 300, RULE), ("test", 400, OTHER_RULE)):
        (folder / "samples" / "synthetic" / part).mkdir(parents=True)
        episodes = [(first + i, 5, i % 3 == 0) for i in range(12)]
        write_log(folder / "samples" / "synthetic" / part / "logs.mcap", episodes, safety_rule=rule)
    return folder


VERBS = {
    "train": "train {t}/mixed --out {t}/new.npz --model smarla --d 5 --trees 3",
    "calibrate": "calibrate {t}/m.npz {t}/mixed --out {t}/cal.npz",
    "replay": "replay {t}/m.npz {t}/mixed --out {t}/r",
    "replay by file": "replay {t}/m.npz {t}/mixed --out {t}/rj --jobs 2",
    "evaluate": "evaluate {t}/m.npz {t}/mixed --out {t}/e",
    "evaluate --train": "evaluate {t}/m.npz {t}/mixed/b.mcap --train {t}/logs.mcap --out {t}/et",
    "check": "check {t}/m.npz {t}/mixed",
    "compare": "compare {t}/logs.mcap --test {t}/mixed/b.mcap --out {t}/c",
    "select-level": "select-level {t}/logs.mcap --test {t}/mixed/b.mcap --method paper",
    "viz": "viz {t}/m.npz {t}/mixed --out {t}/v.rrd",
}


@pytest.mark.parametrize(
    "verb",
    [pytest.param(v, marks=[pytest.mark.slow] if v == "replay by file" else []) for v in VERBS],
)  # by file starts a process pool: ~9 s
def test_every_verb_refuses_two_rules_in_one_line(scratch, verb) -> None:
    result = run_cli(VERBS[verb].format(t=scratch).split(), REPO)
    said = message(result, scratch)
    assert result.returncode == 1, (result.stdout, result.stderr)
    assert said.startswith("error: ") and "labelled by the safety rule" in said, said
    assert f"'{RULE}'" in said and f"'{OTHER_RULE}'" in said, said
    assert "b.mcap" in said, said
    assert "Traceback" not in result.stderr


def test_analyse_fails_the_case_whose_train_and_test_rules_differ(scratch) -> None:
    result = run_cli(["analyse", scratch / "samples", "--out", scratch / "an"], REPO)
    assert result.returncode == 1, (result.stdout, result.stderr)
    assert "labelled by the safety rule" in result.stdout + result.stderr


def test_the_same_rule_still_reads(scratch) -> None:
    result = run_cli(["inspect", scratch / "mixed" / "a.mcap", scratch / "logs.mcap"], REPO)
    assert result.returncode == 0, result.stderr
    assert api.load_logs([scratch / "mixed" / "a.mcap", scratch / "logs.mcap"]).n_episodes == 24


# -- record --append ---------------------------------------------------------------------------
def _shipped():
    from recorders.agents import file_sha256
    from recorders.cases import get_case

    agent = shipped_agent("cartpole")
    return get_case("cartpole"), agent, file_sha256(agent)


def test_record_append_refuses_another_rule_case_or_agent(tmp_path) -> None:
    case, agent, sha = _shipped()
    same = {"case": "cartpole", "agent_sha256": sha, "safety_rule": case.safety_rule}
    kinds = {
        "rule": ({**same, "safety_rule": OTHER_RULE}, "safety rule"),
        "case": ({**same, "case": "mountaincar"}, "case 'mountaincar'"),
        "agent": ({**same, "agent_sha256": "f" * 64}, "recorded with agent"),
    }
    for kind, (meta, says) in kinds.items():
        folder = tmp_path / kind
        folder.mkdir()
        held = write_log(folder / "held.mcap", [(1000, 3, False)], state_dim=4, **meta)
        with pytest.raises(RecordingError) as refused:
            api.record("cartpole", agent, 1, folder, append=True, seed=0)
        said = str(refused.value)
        assert says in said and str(held) in said and "\n" not in said, said
        assert sorted(p.name for p in folder.iterdir()) == ["held.mcap"]  # nothing recorded


def test_record_append_names_both_rules(tmp_path) -> None:
    case, agent, sha = _shipped()
    held = tmp_path / "held.mcap"
    write_log(held, [(1000, 3, False)], state_dim=4, case="cartpole", agent_sha256=sha,
              safety_rule=OTHER_RULE)  # fmt: skip
    with pytest.raises(RecordingError) as refused:
        api.record("cartpole", agent, 1, tmp_path, append=True, seed=0)
    said = str(refused.value)
    assert f"'{OTHER_RULE}'" in said and repr(case.safety_rule) in said, said


@pytest.mark.slow  # records an episode
def test_record_append_of_the_same_recording_appends(tmp_path) -> None:
    case, agent, sha = _shipped()
    write_log(tmp_path / "held.mcap", [(1000, 3, False)], state_dim=4, case="cartpole",
              agent_sha256=sha, safety_rule=case.safety_rule)  # fmt: skip
    files = api.record("cartpole", agent, 1, tmp_path, append=True, seed=0)
    assert len(files) == 1 and Path(files[0]).is_file()
