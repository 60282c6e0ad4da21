"""A fit's hold-out record: how it split the training episodes, and how its whole-episode
predictions scored on the held-out part where the model makes them (SMARLA's forest; the
hybrid scores steps, so its record has the split alone).

Monitor files hold it as one JSON object (`info.holdout_report`): the classification rows
first (scikit-learn's classification_report), then n_train, n_test and test_episodes; {} for a
fit on every episode. Files written before test_episodes existed load without it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CLASS_ROWS = ("safe", "unsafe", "macro avg", "weighted avg")
_SPLIT = ("n_train", "n_test", "test_episodes")


@dataclass(frozen=True, kw_only=True)
class HoldoutReport:
    n_train: int | None  # episodes fitted on (None: not in the file)
    n_test: int | None  # episodes held out
    test_episodes: list[int] | None  # their indices in the training corpus
    # classification_report(output_dict=True) of whole-episode predictions on the held-out
    # episodes ("safe", "unsafe", "accuracy", "macro avg", "weighted avg"); {} where the model
    # makes none (the hybrid).
    classification: dict = field(default_factory=dict)

    @classmethod
    def of_split(cls, fit_part, set_aside, probability, unsafe) -> HoldoutReport:
        """The record of a split (episode indices) and of the whole-episode predictions on its
        held-out episodes (`probability`, None where the model makes none; `unsafe`, theirs)."""
        return cls(
            n_train=len(fit_part),
            n_test=len(set_aside),
            test_episodes=[int(i) for i in set_aside],
            classification=classification_of(probability, unsafe),
        )

    @property
    def rows(self) -> list[tuple[str, dict]]:
        """The classification's per-class and average rows, as (name, row), those present."""
        return [
            (name, self.classification[name]) for name in CLASS_ROWS if name in self.classification
        ]

    def macro_f1(self, missing: float) -> float:
        """The held-out macro F1 of whole-episode predictions; `missing` where none was made."""
        return self.classification.get("macro avg", {}).get("f1-score", missing)

    def to_record(self) -> dict:
        """As a monitor file holds it."""
        split = {
            "n_train": self.n_train,
            "n_test": self.n_test,
            "test_episodes": self.test_episodes,
        }
        return self.classification | {
            name: value for name, value in split.items() if value is not None
        }

    @classmethod
    def from_record(cls, record) -> HoldoutReport | None:
        """The record of a monitor file ({}: no hold-out, None); a ValueError if malformed."""
        if not isinstance(record, dict):
            raise ValueError("holdout_report is not a record")
        if not record:
            return None
        for name in ("n_train", "n_test"):
            if name in record and not _is_count(record[name]):
                raise ValueError(f"holdout_report's {name} must be a whole number")
        episodes = record.get("test_episodes")
        if episodes is not None and not (
            isinstance(episodes, list) and all(_is_count(i) for i in episodes)
        ):
            raise ValueError("holdout_report's test_episodes must be a list of episode indices")
        return cls(
            n_train=record.get("n_train"),
            n_test=record.get("n_test"),
            test_episodes=episodes,
            classification={k: v for k, v in record.items() if k not in _SPLIT},
        )


def holdout_f1(report: HoldoutReport | None, missing: float) -> float:
    """A fit's held-out macro F1 (`missing` where it held none out or made no such prediction)."""
    return missing if report is None else report.macro_f1(missing)


def _is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def classification_of(probability, unsafe) -> dict:
    """classification_report of whole-episode predictions (P >= 0.5 is unsafe) against the
    episodes' labels; {} where the model makes none (`probability` None)."""
    if probability is None:
        return {}
    from sklearn.metrics import classification_report  # only a model that predicts episodes

    return classification_report(
        unsafe,
        np.asarray(probability) >= 0.5,
        output_dict=True,
        zero_division=0,
        target_names=["safe", "unsafe"],
    )
