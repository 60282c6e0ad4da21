"""The public surface: the pipeline's verbs (smarla_logs/pipeline/, one module each) and the
few things of the project a caller of them needs, re-exported; nothing is defined here.

Each verb returns its results and prints nothing; progress and warnings go to optional
callbacks; each makes its own refusals (a SettingsError naming the setting at fault, which the
CLI shows against its option). The `smarla` commands are these functions plus argument parsing
and printing: smarla_logs.cli imports this module, the settings' names for its option types,
and nothing else of the project (but the error hierarchy and the JSON it prints). The recording
side (record, train_agent, annotate, import_minari, export_minari, reproduce) needs the
`record` extra, imported only when one runs.

    from smarla_logs import api
    fitted = api.fit(["logs/train"], out="my.monitor")
    replayed = api.replay(fitted.monitor, ["logs/test"], out="replay")
    api.viz(fitted.monitor, ["logs/test"], out="episodes.rrd")
"""

from __future__ import annotations

from .corpus import DEFAULT_MAX_STEPS
from .corpus import load_corpus as load_logs
from .evaluation.describe import monitor_text
from .io.atomic import lock_output_folder
from .io.backends import opened as open_backend
from .io.staged_outputs import check_file_output, check_output_folder
from .io.storage import is_url
from .monitors import FitSettings, load_monitor
from .monitors import describe as describe_monitor
from .monitors import describe_file as describe_monitor_file
from .monitors import model_names as monitor_model_names  # their names, loading none
from .monitors import models as monitor_models  # the registered models' classes, by name
from .pipeline.analyse import Analysis, CaseAnalysis, analyse, analysis_table
from .pipeline.annotate import annotate
from .pipeline.calibrate import calibrate
from .pipeline.check import check
from .pipeline.compare import compare, compare_page, comparison_fits
from .pipeline.evaluate import EvaluationResult, evaluate
from .pipeline.fit import (
    FitResult,
    check_level_search,
    check_monitor_output,
    fit,
    level_edge_warning,
    select_level,
)
from .pipeline.inputs import Logs, open_monitor, read_logs, split_monitor_files
from .pipeline.minari import export_minari, import_minari
from .pipeline.preflight import check_monitor_first, check_output_file
from .pipeline.record import case, check_record, env_case, record, shipped_agent
from .pipeline.replay import ReplayResult, check_replay, fixed_rule, replay, replays_by_file
from .pipeline.reproduce import check_reproduce, reproduce
from .pipeline.train import TrainedAgent, train_agent
from .pipeline.viz import VizResult, viz

__all__ = [
    "DEFAULT_MAX_STEPS",
    "Analysis",
    "CaseAnalysis",
    "EvaluationResult",
    "FitResult",
    "FitSettings",
    "Logs",
    "ReplayResult",
    "TrainedAgent",
    "VizResult",
    "analyse",
    "analysis_table",
    "annotate",
    "calibrate",
    "case",
    "check",
    "check_file_output",
    "check_level_search",
    "check_monitor_first",
    "check_monitor_output",
    "check_output_file",
    "check_output_folder",
    "check_replay",
    "check_reproduce",
    "check_record",
    "compare",
    "compare_page",
    "comparison_fits",
    "describe_monitor",
    "describe_monitor_file",
    "env_case",
    "evaluate",
    "export_minari",
    "fit",
    "fixed_rule",
    "import_minari",
    "is_url",
    "level_edge_warning",
    "load_logs",
    "load_monitor",
    "lock_output_folder",
    "monitor_model_names",
    "monitor_models",
    "monitor_text",
    "open_backend",
    "open_monitor",
    "read_logs",
    "record",
    "replay",
    "replays_by_file",
    "reproduce",
    "select_level",
    "shipped_agent",
    "split_monitor_files",
    "train_agent",
    "viz",
]
