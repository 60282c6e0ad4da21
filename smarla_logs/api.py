"""The public surface: the pipeline's verbs (smarla_logs/pipeline/, one module each), their
results, and the settings and inputs a caller gives them; nothing is defined here.

Each verb returns its results and prints nothing; progress and warnings go to optional
callbacks; each makes its own refusals (a SettingsError naming the setting at fault, which the
CLI shows against its option). The `smarla` commands are these functions plus argument parsing
and printing (the checks they make before calling one, they take where those live: the
pipeline's preflights, io's output checks). The recording side (record, train_agent,
annotate, import_minari, export_minari, reproduce) needs the `record` extra, imported only
when one runs.

Names are imported on first use (PEP 562): `import smarla_logs.api` costs nothing, and a verb
imports its own module and what that needs, no other verb's (numpy, pandas, scikit-learn...
load with the verb that uses them).

    from smarla_logs import api
    fitted = api.fit(["logs/train"], out="my.monitor")
    replayed = api.replay(fitted.monitor, ["logs/test"], out="replay")
    api.viz(fitted.monitor, ["logs/test"], out="episodes.rrd")
"""

from .base.lazy import surface as _surface

# Each name -> its home, "module" or "module:name there" (relative to smarla_logs).
_HOME = {
    # the verbs
    "fit": "pipeline.fit",
    "select_level": "pipeline.fit",
    "replay": "pipeline.replay",
    "evaluate": "pipeline.evaluate",
    "compare": "pipeline.compare",
    "compare_page": "pipeline.compare",  # `smarla compare`: compare's files and its page
    "analyse": "pipeline.analyse",
    "calibrate": "pipeline.calibrate",
    "check": "pipeline.check",
    "viz": "pipeline.viz",
    "reproduce": "pipeline.reproduce",
    "record": "pipeline.record",
    "train_agent": "pipeline.train",
    "annotate": "pipeline.annotate",
    "import_minari": "pipeline.minari",
    "export_minari": "pipeline.minari",
    # their results
    "FitResult": "pipeline.fit",
    "ReplayResult": "pipeline.replay",
    "EvaluationResult": "pipeline.evaluate",
    "Analysis": "pipeline.analyse",
    "CaseAnalysis": "pipeline.analyse",
    "VizResult": "pipeline.viz",
    "TrainedAgent": "pipeline.train",
    # their settings: a fit's, where the per-file work runs (a backend opened around calls), and
    # whether a damaged log stops them (--strict)
    "FitSettings": "monitors",
    "open_backend": "io.backends:opened",
    "strict_reading": "corpus.damage",  # a damaged log stops the verbs read inside it
    # their inputs, loaded once for several verbs
    "load_logs": "corpus:load_corpus",
    "load_monitor": "monitors",
}

__all__ = sorted(_HOME)


__getattr__ = _surface("smarla_logs", _HOME, module=__name__, keep=globals())  # each asked once


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOME})
