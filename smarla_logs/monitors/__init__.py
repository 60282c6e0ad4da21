"""What a monitor is and how it is fitted: the public surface of smarla_logs.monitors.

Other packages import these names from here, never the submodules:
- the registry: models found by the `smarla.monitors` entry point (model_names, registered,
  model_class: the class of a file's info.model, models);
- the interface (interface.py: what a model supplies, what every model gets): Monitor (base
  of every model; what callers ask of a model), Params (base of every settings record),
  Scores (a model's per-step numbers), read_arrays and step_t (a model's helpers), Corpus
  (what a model reads), SettingsError and MonitorError (what it raises), MonitorInfo (its file
  record; HoldoutReport, its hold-out record), RiskCurves, OnlineMonitor and StickyAlarms
  (the online rule's bookkeeping), CRITERIA, load_monitor, check_corpus_fits, check_fittable;
  describe, describe_file (what a monitor is, as a record), is_monitor_file;
- the author's kit: check_monitor (conformance.py: every duty a model owes the interface,
  MonitorDutyError naming the one broken, DUTIES), corpus_of and gap_corpus (corpora made
  from arrays);
- the models: SafetyMonitor (SMARLA: abstraction, features, forest, incremental online
  step) and BoostedMonitor (the hybrid and the step classifier: step features, boosting);
- their settings records (SmarlaParams, HybridParams, the DEFAULT_* values) and FitSettings
  and params_for, a fit's settings in the API's and the CLI's names whatever the model;
- fitting: fit (the one default policy: design first, the level only for a design that
  reads abstract states), fit_at_level, fit_uncalibrated (for a measurement that calibrates
  its own rule), the level searches (search_warning_levels, search_levels);
- the alarm rule: AlarmRule, calibrate, rule_warnings, episodes_needed; the promise measured
  (rule/promise.py: false_alarms, calibration_fit); a new rule on new logs (recalibration.py)
  and whether a monitor still holds on them (drift.py: check_drift); per-step curves for reports;
- its decisions (rule/decisions.py, the one home of them): first alarms (first_flagged),
  confusion, rates, decision_row (Table 1), summary_row and SUMMARY_COLUMNS (the summary);
- the episodes it has seen, by content (seen_episodes.py: seen_by, refuse_seen);
- the words every surface shows of them (vocabulary.py: one name and one sentence per
  statistic, one format per kind of number, signals by the case's action names).

Names are imported on first use (PEP 562), so `import smarla_logs.monitors` costs nothing
and no submodule imports this package back.
"""

from ..base.lazy import surface as _surface

_HOME = {
    # interface (what a model supplies, what every model gets), its record and its numbers
    "Monitor": "interface",
    "Progress": "interface",
    "load_monitor": "interface",
    "fit_at_level": "interface",
    "read_arrays": "interface",
    "step_t": "interface",
    "MonitorInfo": "info",
    "HoldoutReport": "holdout",
    "Scores": "scores",
    "RiskCurves": "scores",
    "CRITERIA": "scores",
    "OnlineMonitor": "online",
    "Corpus": "interface",
    "check_corpus_fits": "corpus_checks",
    "check_fittable": "corpus_checks",
    "describe": "description",
    "describe_file": "description",
    "is_monitor_file": "description",
    # the author's kit
    "check_monitor": "conformance",
    "MonitorDutyError": "conformance",
    "DUTIES": "conformance",
    "corpus_of": "episodes",
    "gap_corpus": "episodes",
    # errors a model raises (the package's hierarchy: smarla_logs.base.errors)
    "SettingsError": "interface",
    "MonitorError": "interface",
    # models
    "SafetyMonitor": "smarla.model",
    "BoostedMonitor": "boosted.model",
    "Design": "boosted.design",
    "STATISTIC": "boosted.design",
    "provisional_level": "abstraction",
    "QIrrelevanceAbstraction": "abstraction",
    "STEP": "boosted.step_features",
    "HYBRID_FEATURES": "boosted.settings",
    "q_statistics": "q_values",
    "Risk": "rule.decisions",
    # settings
    "Params": "settings",
    "SmarlaParams": "smarla.settings",
    "HybridParams": "boosted.settings",
    "params_for": "fit_settings",
    "FitSettings": "fit_settings",
    "DEFAULT_MAX_STEPS": "settings",  # the memory bound (corpus.sampling draws its sample)
    "PAPER_MODEL": "registry",
    "MODELS": "registry",
    "COMMON_SETTINGS": "settings",
    "model_class": "registry",
    "model_names": "registry",
    "models": "registry",
    "registered": "registry",
    "StickyAlarms": "rule.decisions",
    "confusion": "rule.decisions",
    "rates": "rule.decisions",
    "decision_row": "rule.decisions",
    "summary_row": "rule.decisions",
    "SUMMARY_COLUMNS": "rule.decisions",
    "SUMMARY_NAMES": "rule.decisions",
    "KINDS": "smarla.features",  # SMARLA's abstract-state features
    "TRAIN_ON": "smarla.features",  # SMARLA's training rows
    "DEFAULT_FEATURES": "settings",
    "DEFAULT_HOLDOUT": "settings",
    "DEFAULT_MODEL": "registry",
    "DEFAULT_SEED": "settings",
    "DEFAULT_TRAIN_ON": "settings",
    "DEFAULT_TREES": "settings",
    "PREFIXES_PER_EPISODE": "settings",
    # fitting
    "fit": "fit_policy",
    "fit_uncalibrated": "fit_policy",
    "search_warning_levels": "warning_level_search",
    "WarningLevelSearch": "warning_level_search",
    "WarningTrial": "warning_level_search",
    "search_levels": "level_search",
    "LevelSearch": "level_search",
    "LevelTrial": "level_search",
    # the alarm rule
    "AlarmRule": "rule.calibration",
    "DEFAULT_FALSE_ALARM_RATE": "rule.calibration",
    "PAPER_THRESHOLD": "rule.calibration",
    "calibrate": "rule.calibration",
    "first_flagged": "rule.calibration",
    "share_left": "rule.calibration",
    "rule_warnings": "rule.checks",
    "calibration_warnings": "rule.checks",
    "episodes_needed": "rule.calibration",
    "percent": "rule.calibration",
    "false_alarm_quantile": "rule.calibration",
    # the promise measured, a new rule on new logs, does a monitor still hold
    "false_alarms": "rule.promise",
    "FalseAlarms": "rule.promise",
    "clopper_pearson": "rule.promise",
    "calibration_fit": "rule.promise",
    "recalibrate": "recalibration",
    "Recalibration": "recalibration",
    "check_drift": "drift",
    "DriftCheck": "drift",
    # the episodes a monitor was fitted or calibrated on, by content
    "SeenEpisodes": "seen_episodes",
    "TrainingEpisodesError": "seen_episodes",
    "seen_by": "seen_episodes",
    "seen_in": "seen_episodes",
    "join_seen": "seen_episodes",
    "refuse_seen": "seen_episodes",
    "ALLOW": "seen_episodes",
    # the words every surface shows: statistics' names and sentences, numbers' formats
    "Statistic": "vocabulary",
    "STATISTICS": "vocabulary",
    "ALARM_STEP_COLUMN": "vocabulary",
    "RECALL_COLUMN": "vocabulary",
    "FALSE_ALARMS_COLUMN": "vocabulary",
    "EPISODE_LEFT_COLUMN": "vocabulary",
    "SUMMARY": "vocabulary",
    "DECISION_TABLE": "vocabulary",
    "EPISODE": "vocabulary",
    "name_of": "vocabulary",
    "is_number": "vocabulary",
    "shown": "vocabulary",
    "shown_as": "vocabulary",
    "threshold_text": "vocabulary",
    "rate_text": "vocabulary",
    "percent_text": "vocabulary",
    "steps_text": "vocabulary",
    "counted": "vocabulary",
    "signal_name": "vocabulary",
    "reads_text": "vocabulary",
    "timing_text": "vocabulary",
    "in_words": "vocabulary",
    "signals_text": "vocabulary",
    "episode_alarm_text": "vocabulary",
    # per-step curves
    "per_step_curves": "curves",
    "per_step_rule_curve": "curves",
    "first_step_above": "curves",
    "plateau_step": "curves",
}
__all__ = sorted(_HOME)


__getattr__ = _surface(__name__, _HOME, keep=globals())  # later lookups skip it


def __dir__():
    return __all__
