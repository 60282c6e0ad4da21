"""What a monitor is, as one record: the model and its design, the level (where it reads
abstract states), the alarm rule and its budget, the training corpus and the agent it was
fitted for, and the library versions that wrote its file (`smarla inspect MONITOR`)."""

from __future__ import annotations

from pathlib import Path

from .interface import Monitor, load_monitor
from .monitor_file import read_monitor_file
from .rule.calibration import AlarmRule
from .vocabulary import reads_text, signal_name, threshold_text


def describe(monitor: Monitor, *, versions: dict | None = None) -> dict:
    """`monitor` as a JSON-ready record; `versions`: those its file names (None: not known)."""
    info, rule = monitor.info, monitor.rule
    return {
        "model": info.model,
        "design": monitor.design,
        "case": info.case,
        "actions": list(info.action_names),
        # The level only means something where the design reads abstract states.
        "level_d": info.d if monitor.n_states else None,
        "abstract_states": monitor.n_states or None,
        "trees": info.trees,  # None: a model without trees
        "alarm_rule": {
            "description": rule.describe(),
            "statistic_meaning": monitor.statistic_description(rule.statistic),
            # as every surface says them: what the rule reads, its threshold
            "reads": reads_text(rule.statistic, monitor.statistic_description(rule.statistic)),
            "threshold_text": threshold_text(rule.threshold),
            **rule.to_dict(),
        },
        "false_alarm_budget": rule.false_alarm_rate,
        "guarantee": rule.guarantee(),
        # the signals' shares of split gain (a boosted model's), by the case's action names
        "signals": [
            {"feature": feature, "name": signal_name(feature, info.action_names), "share": share}
            for feature, share in sorted(
                (info.feature_importance or {}).items(), key=lambda item: -item[1]
            )
        ],
        "q_range_recorded": bool(info.q_range),
        "recalibrations": [
            {**record, "replaced_rule": AlarmRule.from_dict(record["replaced_rule"]).describe()}
            for record in info.recalibrations
        ],
        "train_episodes": info.train_episodes,
        "train_unsafe": info.train_unsafe,
        # Fitted on a sample of logs over the fit's budget (--max-steps): of what; else None.
        "sample": info.sample,
        "corpus_fingerprint": info.corpus_fingerprint,
        "agent_sha256": info.agent_sha256,
        "seed": info.seed,
        "written_by": versions if versions is not None else {"smarla_logs": info.library_version},
    }


def describe_file(path: str | Path) -> dict:
    """The record of the monitor file at `path` (MonitorError naming the problem if it is
    not one), with the versions its header names."""
    path = Path(path)
    monitor = load_monitor(path)  # every check of a monitor file first
    header, _ = read_monitor_file(path)
    return {"file": str(path), **describe(monitor, versions=header.get("versions"))}


def is_monitor_file(path: str | Path) -> bool:
    """An .npz archive (a monitor file, or one to refuse as a damaged one), not a log."""
    import zipfile

    path = Path(path)
    return path.is_file() and (path.suffix == ".npz" or zipfile.is_zipfile(path))
