"""A monitor file's record (`MonitorInfo`): where the monitor came from (its case, agent,
training logs and episodes), what it learned, its alarm rule and hold-out report. The interface
writes it whole into the file's header and reads it back first (interface.py).

Every model's record has the provenance, the rule and the split. What SMARLA's vocabulary
names (its level d, abstract-state features, trees, training rows) a model fills in only if
it has it: None, and left out of the file, for one that has not (a logistic regression has no
trees; files written before kept every field and load as they were)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

from .. import __version__
from ..corpus import Corpus, CorpusSample
from .digests import file_records
from .holdout import HoldoutReport
from .rule.calibration import AlarmRule
from .seen_episodes import corpus_record, decode

# The model of files written before info.model existed: the first model had no name to write.
FILES_WITHOUT_MODEL = "smarla"
# The fields a model fills in only where it has them (None: left out of its file).
IF_ANY = ("d", "features", "trees", "train_on", "sample")


@dataclass(frozen=True)
class MonitorInfo:
    """A monitor file's record: where the monitor came from and what it learned (its level
    and trees where it has them, its alarm rule). Written whole into the file's header."""

    case: str
    n_actions: int
    action_names: list[str]
    seed: int
    agent_sha256: str
    corpus_fingerprint: str
    train_episodes: int
    train_unsafe: int
    d: float | None = None  # the abstraction level (a model reading abstract states; 0: none)
    features: str | None = None  # what its model reads, in a word (SMARLA's: presence...)
    trees: int | None = None  # the trees of its forest or boosting
    train_on: str | None = None  # its training rows (SMARLA's "episodes" or "prefixes"...)
    # How the fit split its episodes and scored the held-out ones (holdout.py); None: a fit on
    # every episode ({} in the file).
    holdout_report: HoldoutReport | None = None
    # The rule that decides an alarm (calibration.py); monitor files written before the rule
    # existed load with the paper's fixed one.
    alarm_rule: dict = field(default_factory=lambda: AlarmRule.fixed().to_dict())
    library_version: str = __version__
    model: str = FILES_WITHOUT_MODEL  # the registered name of its model (or a file_models name)
    feature_importance: dict = field(default_factory=dict)  # e.g. the hybrid's split gain
    # Each action's Q-value range on the training logs ({"low": [...], "high": [...]}), for
    # `smarla check` to tell how much of new logs lies outside it; {} in files written before.
    q_range: dict = field(default_factory=dict)
    state_dim: int | None = None  # observation size of the training logs (None: not recorded)
    # `smarla calibrate`'s records, oldest first: the logs that set each new rule, the rule it
    # replaced (recalibration.py)
    recalibrations: list = field(default_factory=list)
    # The training logs' files and sha256 ([] in files written before), so that `smarla
    # calibrate` can refuse the logs the model was fitted on.
    train_files: list = field(default_factory=list)
    # A digest per episode it was fitted or calibrated on, by content (seen_episodes.py), so
    # that the verbs judging it on logs count them whatever the files are called; None in
    # files written before.
    episode_digests: str | None = None
    # Where the logs held more steps than the fit's budget (--max-steps): the
    # episode-stratified sample it was fitted and calibrated on, of what
    # (corpus.CorpusSample's record); None: every episode of the logs.
    sample: dict | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.holdout_report, HoldoutReport | None):  # a file's record
            object.__setattr__(
                self, "holdout_report", HoldoutReport.from_record(self.holdout_report)
            )

    def to_record(self) -> dict:
        """As a monitor file's header holds it (the fields a model does not have left out)."""
        record = asdict(self)
        report = self.holdout_report
        record["holdout_report"] = {} if report is None else report.to_record()
        return {k: v for k, v in record.items() if not (k in IF_ANY and v is None)}

    @classmethod
    def from_record(cls, record: dict) -> MonitorInfo:
        """The record of a file's header (a TypeError naming a field no record has)."""
        if not isinstance(record, dict):
            raise ValueError("the header's info is not a record")
        unknown = sorted(set(record) - {f.name for f in fields(cls)})
        if unknown:
            raise TypeError(f"the monitor's record has an unknown field {unknown[0]!r}")
        return cls(**record)

    @classmethod
    def of(cls, corpus: Corpus, **learned) -> MonitorInfo:
        """The record of a monitor fitted on `corpus`: the corpus's provenance, and `learned`."""
        meta = corpus.metadata[0]
        return cls(
            case=corpus.case,
            n_actions=corpus.n_actions,
            action_names=list(meta.action_names),
            agent_sha256=meta.agent_sha256,
            corpus_fingerprint=corpus.fingerprint(),
            train_episodes=corpus.n_episodes,
            train_unsafe=int(corpus.unsafe.sum()),
            q_range=q_range_of(corpus),
            state_dim=meta.state_dim,
            train_files=file_records(
                sorted({corpus.files[i] for i in corpus.file_index}), names_only=True
            ),
            episode_digests=corpus_record(corpus),
            sample=None if corpus.sample is None else corpus.sample.to_record(),
            **learned,
        )

    @property
    def last_agent_sha256(self) -> str:
        """The agent of the logs that set the rule now in force (training or recalibration)."""
        if self.recalibrations:
            return self.recalibrations[-1]["agent_sha256"]
        return self.agent_sha256


def check_provenance(info: MonitorInfo) -> None:
    """The record's provenance fields have the shapes their readers expect (a ValueError
    otherwise: a malformed file, not a crash in `smarla check`)."""
    if info.q_range:
        low, high = info.q_range.get("low"), info.q_range.get("high")
        for values in (low, high):
            if not isinstance(values, list) or len(values) != info.n_actions:
                raise ValueError(f"q_range needs {info.n_actions} values per bound")
            if not all(_is_real(v) for v in values):
                raise ValueError("q_range values must be numbers")
    if info.state_dim is not None and (
        isinstance(info.state_dim, bool) or not isinstance(info.state_dim, int)
    ):
        raise ValueError(f"state_dim must be a whole number, got {info.state_dim!r}")
    for name, required in (("recalibrations", "agent_sha256"), ("train_files", "sha256")):
        records = getattr(info, name)
        if not isinstance(records, list) or not all(
            isinstance(record, dict) and required in record for record in records
        ):
            raise ValueError(f"{name} must be a list of records with {required!r}")
    if info.episode_digests is not None:
        decode(info.episode_digests)
    if info.sample is not None:
        CorpusSample.from_record(info.sample)
    for record in info.recalibrations:
        if "episode_digests" in record:
            decode(record["episode_digests"])
        if not isinstance(record["agent_sha256"], str):
            raise ValueError("a recalibration's agent_sha256 must be a string")
        AlarmRule.from_dict(record.get("replaced_rule") or AlarmRule.fixed().to_dict())


def _is_real(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def q_range_of(corpus: Corpus) -> dict:
    """Each action's Q-value range over the corpus's steps."""
    if corpus.n_steps == 0:
        return {}
    return {
        "low": [float(v) for v in corpus.q_values.min(axis=0)],
        "high": [float(v) for v in corpus.q_values.max(axis=0)],
    }
