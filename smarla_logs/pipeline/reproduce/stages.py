"""`smarla reproduce`: the paper's whole pipeline per case, with cached stages and a run log.

Stages per case: agent -> record train/test -> level search -> fit -> evaluate (the project's
default prefix 0..t, the paper's one-step lag, and where the paper did, frequency features).
The cases, their corpus sizes and variants are the paper's data (evaluation/paper.py).
Each stage stores a key of its inputs; a rerun skips every stage whose key did not change.
The recording side is injected (`record`, `train_agent`) so this module never imports it:
pipeline/reproduce.py, the verb, hands it in (the one door of the analyser to recorders/ is
the pipeline's, imported only when a recording verb runs).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ... import __version__
from ...corpus import load_corpus
from ...evaluation.comparison import summarise, top_signals, write_comparison
from ...evaluation.report import evaluate, write_evaluation
from ...evaluation.results_doc import paper_table_rows
from ...io.atomic import atomic_write, atomic_write_text
from ...monitors import (
    PAPER_MODEL,
    LevelSearch,
    LevelTrial,
    fit,
    registered,
    search_levels,
    search_warning_levels,
)

TRAIN_SEED, TEST_SEED = 0, 1_000_000
DIGEST_VERSION = 2  # bump when _summary_digest quotes more, so cached evaluations rerun
# Per-stage code versions: bump a stage's number when its code changes what it writes, and
# every cached run of that stage reruns. Version 1 adds nothing to a key, so stamps written
# before versions existed stay valid. compare 2: the hybrid's combined design; 3: the Sidak
# margin; 4: design before level, the model on every step, fits on self-binned rows; 5: the
# hybrid's designs judged on a sample in 2 folds (issue 50).
STAGE_CODE = {"agent": 1, "record": 1, "level": 1, "fit": 1, "evaluate": 1, "compare": 5}


@dataclass
class StageRunner:
    """Runs named stages once per input key and logs their wall time."""

    root: Path
    log: Callable[[str], None]
    timings: list[dict] = field(default_factory=list)

    def run(
        self, case: str, name: str, key: dict, outputs: list[Path], *, work: Callable[[], object]
    ) -> dict:
        stamp_path = self.root / case / ".stages" / f"{name}.json"
        code = STAGE_CODE[name.split("-")[0]]
        if code > 1:
            key = key | {"code": code}
        digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()
        if stamp_path.is_file() and all(p.exists() for p in outputs):
            stamp = json.loads(stamp_path.read_text())
            if stamp["key"] == digest:
                self.log(f"{case}/{name}: cached ({stamp['seconds']:.1f} s when run)")
                self.timings.append(
                    {
                        "case": case,
                        "stage": name,
                        "seconds": 0.0,
                        "cached": True,
                        "first_run_seconds": stamp["seconds"],
                    }
                )
                return stamp.get("result", {})
        self.log(f"{case}/{name}: running")
        start = time.perf_counter()
        result = work() or {}
        seconds = time.perf_counter() - start
        atomic_write_text(  # a stamp half-written by a killed run must not read as done
            stamp_path,
            json.dumps({"key": digest, "seconds": seconds, "result": result}, default=str),
        )
        self.timings.append({"case": case, "stage": name, "seconds": seconds, "cached": False})
        self.log(f"{case}/{name}: done in {seconds:.1f} s")
        return result


def _search_from_dict(data: dict) -> LevelSearch:
    return LevelSearch(
        data["chosen_d"],
        [LevelTrial(**t) for t in data["trials"]],
        data["best_range"],
        data["operation_set"],
    )


def reproduce_case(
    case: str,
    runner: StageRunner,
    sizes: tuple[int, int],
    agent: Path,
    *,
    record: Callable,
    train_agent: Callable | None,
    jobs: int,
    variants: list[tuple[str, str, bool, str]],
    comparison_seeds: tuple[int, ...],
) -> dict:
    """variants: (name, features, lag, train_on). Returns everything results.md needs."""
    root = runner.root / case
    agent_path = root / "agent.zip"
    agent_key = {"agent": str(agent), "trained": train_agent is not None}
    agent_info = runner.run(
        case,
        "agent",
        agent_key,
        [agent_path],
        work=lambda: _agent_stage(agent, agent_path, train_agent),
    )
    n_train, n_test = sizes
    logs = {}
    for split, n, seed in (("train", n_train, TRAIN_SEED), ("test", n_test, TEST_SEED)):
        folder = root / "logs" / split
        key = {"agent": agent_info.get("sha256"), "n": n, "seed": seed, "version": __version__}

        def work(folder=folder, n=n, seed=seed):
            record(case, agent_path, n, seed, out_dir=folder)
            corpus = load_corpus([folder])
            return {
                "episodes": corpus.n_episodes,
                "unsafe": int(corpus.unsafe.sum()),
                "mean_length": float(corpus.lengths.mean()),
            }

        logs[split] = runner.run(case, f"record-{split}", key, [folder], work=work)
        logs[split]["folder"] = str(folder)
    train, test = load_corpus([root / "logs" / "train"]), load_corpus([root / "logs" / "test"])
    results = {"agent": agent_info, "logs": logs, "variants": {}}
    searches: dict[str, dict] = {}
    fitted: set[str] = set()
    for name, features, lag, train_on in variants:
        # Stage names and keys of the paper's whole-episode training stay as they were, so
        # adding the prefix variant reuses every cached stage.
        tag = features if train_on == "episodes" else f"{features}-prefixes"
        extra = {} if train_on == "episodes" else {"train_on": train_on}
        if tag not in searches:
            key = {
                "train": train.fingerprint(),
                "test": test.fingerprint(),
                "features": features,
                **extra,
            }
            searches[tag] = runner.run(
                case,
                f"level-search-{tag}",
                key,
                [],
                work=lambda features=features, train_on=train_on, tag=tag: search_levels(
                    train,
                    test,
                    registered(PAPER_MODEL).Params(features=features, train_on=train_on),
                    on_trial=lambda trial: runner.log(_trial_line(case, tag, trial)),
                ).to_dict(),
            )
        search = _search_from_dict(searches[tag])
        monitor_path = root / f"monitor-{tag}.npz"
        if tag not in fitted:
            runner.run(
                case,
                f"fit-{tag}",
                {"train": train.fingerprint(), "d": search.chosen_d, "features": features, **extra},
                [monitor_path],
                # The paper's fixed rule (no budget, false_alarm_rate=None): the model's own
                # fit, as `fit` fits only monitors with a calibrated rule.
                work=lambda d=search.chosen_d, f=features, path=monitor_path, on=train_on: (
                    registered(PAPER_MODEL)
                    .fit(train, d=d, features=f, train_on=on, false_alarm_rate=None)
                    .save(path)
                ),
            )
            fitted.add(tag)
        report_dir = root / f"report-{name}"
        summary = runner.run(
            case,
            f"evaluate-{name}",
            {
                "monitor": _file_digest(monitor_path),
                "test": test.fingerprint(),
                "lag": lag,
                "digest": DIGEST_VERSION,
            },
            [report_dir / "summary.json"],
            work=lambda path=monitor_path, report_dir=report_dir, lag=lag, search=search: (
                _summary_digest(
                    write_evaluation(
                        evaluate(registered(PAPER_MODEL).load(path), test, lag=lag, search=search),
                        report_dir,
                    )
                )
            ),
        )
        results["variants"][name] = summary | {
            "features": features,
            "lag": lag,
            "train_on": train_on,
            "report": str(report_dir),
        }
    results["calibrated"] = reproduce_calibrated(case, runner, train, test, seeds=comparison_seeds)
    return results


def reproduce_calibrated(
    case: str, runner: StageRunner, train, test, *, seeds: tuple[int, ...]
) -> dict:
    """Beyond the paper: the project's default monitor (level by calibrated early warning,
    rule calibrated to the 5% budget) and the side-by-side comparison at its level."""
    root = runner.root / case
    data = {"train": train.fingerprint(), "test": test.fingerprint(), "version": __version__}
    search = runner.run(
        case,
        "level-search-calibrated",
        {"train": train.fingerprint(), "version": __version__},
        [],
        work=lambda: search_warning_levels(
            train,
            registered(PAPER_MODEL).Params(),
            on_trial=lambda t: runner.log(
                f"{case}/level-search-calibrated: {t.stage} d={t.d:.4g} ({t.n_states} "
                f"states), recall {t.recall:.3f}, {t.remaining_pct:.1f}% left"
            ),
        ).to_dict(),
    )
    d = search["chosen_d"]
    monitor_path = root / "monitor-calibrated.npz"
    runner.run(
        case,
        "fit-calibrated",
        {"train": train.fingerprint(), "d": d, "version": __version__},
        [monitor_path],
        # the one default fit
        work=lambda: fit(train, registered(PAPER_MODEL).Params(d=d))[0].save(monitor_path),
    )
    report_dir = root / "report-calibrated"
    summary = runner.run(
        case,
        "evaluate-calibrated",
        {"monitor": _file_digest(monitor_path), **data, "digest": DIGEST_VERSION},
        [report_dir / "summary.json"],
        work=lambda: _summary_digest(
            write_evaluation(evaluate(registered(PAPER_MODEL).load(monitor_path), test), report_dir)
        ),
    )
    comparison_dir = root / "comparison"

    def compare_stage() -> dict:
        comparison_dir.mkdir(parents=True, exist_ok=True)
        return write_comparison(
            train,
            test,
            comparison_dir,
            d=d,
            features="presence",
            seeds=seeds,
            on_fit=lambda name, seed: runner.log(f"{case}/compare: {name}, seed {seed}"),
        )

    runner.run(
        case,
        "compare",
        {**data, "d": d, "seeds": list(seeds), "outputs": 5},
        [comparison_dir / "comparison.csv"],
        work=compare_stage,
    )
    return {
        "search": {k: search[k] for k in ("chosen_d", "at_edge", "false_alarm_rate")},
        "summary": summary,
        "report": str(report_dir),
        "comparison_folder": str(comparison_dir),
        # From the per-seed files, so a change in how they are summarised needs no rerun.
        "comparison": summarise(pd.read_csv(comparison_dir / "comparison.csv")).to_dict(
            orient="records"
        ),
        "signals": top_signals(pd.read_csv(comparison_dir / "comparison_gain.csv")).to_dict(
            orient="records"
        ),
    }


@dataclass
class Reproduced:
    """What a reproduce run produced: its folder, its results pages, and per case what every
    stage returned (reproduce_case's results, what results.md quotes)."""

    out: Path
    results_md: Path
    results_json: Path
    docs: Path | None
    total_seconds: float
    cases: dict[str, dict]

    def to_dict(self) -> dict:
        """The files and each case's headline numbers (`smarla reproduce --json`)."""
        return {
            "out": str(self.out),
            "results_md": str(self.results_md),
            "results_json": str(self.results_json),
            "docs": None if self.docs is None else str(self.docs),
            "total_seconds": self.total_seconds,
            "cases": {
                case: case_headline(result, self.out / case) for case, result in self.cases.items()
            },
        }


# The decisions quoted per variant at the paper's fixed threshold (results.md's Table 1).
_DECISION_FIELDS = ("TP", "FP", "FN", "unsafe", "decision_avg", "remaining_pct_avg")


def case_headline(result: dict, folder: Path) -> dict:
    """One case's headline from reproduce_case's results: its agent, corpora, and per
    monitor the level, the rule's decisions and (the paper's variants) those at T=0.5."""
    variants = {}
    for name, summary in result["variants"].items():
        variants[name] = {
            "report": summary["report"],
            "features": summary["features"],
            "lag": summary["lag"],
            "train_on": summary["train_on"],
            "d": summary["d"],
            "abstract_states": summary["n_states"],
            "holdout_macro_f1": summary["holdout"].get("f1-score"),
            "rule_decisions": summary["rule_decisions"],
            "paper_rule": [
                {"criterion": row["criterion"], **{k: row[k] for k in _DECISION_FIELDS}}
                for row in paper_table_rows(summary["decision_table"])
            ],
        }
    calibrated = result["calibrated"]
    agent = result["agent"]
    return {
        "folder": str(folder),
        "agent": {"source": agent["source"], "sha256": agent["sha256"]},
        "logs": result["logs"],
        "variants": variants,
        "calibrated": {
            "report": calibrated["report"],
            "d": calibrated["search"]["chosen_d"],
            "at_edge": calibrated["search"]["at_edge"],
            "abstract_states": calibrated["summary"]["n_states"],
            "rule_decisions": calibrated["summary"]["rule_decisions"],
            "comparison_folder": calibrated["comparison_folder"],
            "comparison": calibrated["comparison"],
        },
    }


def _trial_line(case: str, tag: str, trial: LevelTrial) -> str:
    line = (
        f"{case}/level-search-{tag}: {trial.stage} d={trial.d:.4g} ({trial.n_states} "
        f"states), hold-out macro F1 {trial.holdout_macro_f1:.3f}"
    )
    if trial.plateau_t is not None:
        line += f", plateau at t={trial.plateau_t}"
    return line


def _agent_stage(agent: Path, target: Path, train_agent: Callable | None) -> dict:
    target.parent.mkdir(parents=True, exist_ok=True)
    report = None
    if train_agent is not None:
        report = train_agent(target)
    else:
        data = Path(agent).read_bytes()
        atomic_write(target, lambda stream: stream.write(data))
    return {
        "sha256": _file_digest(target),
        "source": "trained" if train_agent else Path(agent).name,
        "training": report,
    }


def _file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _summary_digest(summary: dict) -> dict:
    """The parts of an evaluation summary that results.md quotes."""
    return {
        "decision_table": summary["decision_table"],
        "f1_milestones": summary["f1_milestones"],
        "d": summary["monitor"]["d"],
        "n_states": summary["monitor"]["n_states"],
        "holdout": summary["monitor"]["holdout_report"].get("macro avg", {}),
        "corpus": summary["corpus"],
        "rule": summary["alarm_rule"],
        "rule_decisions": summary["rule_decisions"],
    }
