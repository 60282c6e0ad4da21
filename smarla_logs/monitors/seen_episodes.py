"""The episodes a monitor has seen, by content: a digest per episode of its steps' states,
actions and Q-values, kept in the monitor file when it is fitted, calibrated or recalibrated,
so that a verb judging it on logs can count (and refuse) the ones it was fitted or calibrated
on, whatever the log file is called, wherever it lies and whoever rewrote it.

An episode's digest is the first 8 bytes of a blake2b over its steps as float64 states,
int64 actions and float64 Q-values (the dtypes a rewrite may change, not the values): two
episodes collide by chance with probability about n*m/2^64 for n seen and m judged. The file
keeps the sorted, distinct digests as one base64 string (8 bytes an episode: 2,000 episodes
take 21 KB of its JSON header). Episode ids, seeds and labels are left out: a log rewritten
with other ids holds the same episodes.

The record is the guard, so a file cannot switch it off by emptying it: a monitor file whose
fit recorded its episodes carries RECORD_MARK in its header, and a marked file without the
record, or any file whose record holds no episode where it was fitted (or recalibrated) on
some, is a damaged file, refused (check_record). What the guard cannot see: a file forged with
neither record nor mark reads as one written before digests were kept (its outputs say the
episodes cannot be checked), and a digest is of the exact float64 values, so episodes whose
Q-values were rewritten (re-annotated, even with the same agent: Q within 1e-5) or whose states
were rounded are new episodes to it.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import SmarlaError
from ..base.words import Named, Worded
from ..corpus import Corpus

if TYPE_CHECKING:
    import pandas as pd

DIGEST_BYTES = 8
ALLOW = Named("allow_training_episodes", True)  # what lets a verb report on them
RECORD_MARK = "episode_record"  # a monitor file's header: its fit recorded episode_digests


class TrainingEpisodesError(SmarlaError):
    """Logs given as test logs hold episodes the monitor was fitted or calibrated on."""


def episode_digests(corpus: Corpus) -> np.ndarray:
    """Per episode of `corpus`, the uint64 digest of its steps (in corpus order)."""
    states = np.ascontiguousarray(corpus.states, dtype="<f8")
    actions = np.ascontiguousarray(corpus.actions, dtype="<i8")
    q_values = np.ascontiguousarray(corpus.q_values, dtype="<f8")
    digests = np.empty(corpus.n_episodes, dtype="<u8")
    for i in range(corpus.n_episodes):
        steps = corpus.episode_slice(i)
        digest = hashlib.blake2b(digest_size=DIGEST_BYTES)
        for part in (states[steps], actions[steps], q_values[steps]):
            digest.update(part.tobytes())
        digests[i] = np.frombuffer(digest.digest(), dtype="<u8")[0]
    return digests


def encode(digests: np.ndarray) -> str:
    """The digests as a monitor file keeps them: sorted, distinct, base64 of 8 bytes each."""
    return base64.b64encode(np.unique(np.asarray(digests, dtype="<u8")).tobytes()).decode("ascii")


def decode(text: str) -> np.ndarray:
    """The digests of a monitor file's record; a ValueError for a malformed one."""
    if not isinstance(text, str):
        raise ValueError("episode_digests must be a base64 string")
    try:
        raw = base64.b64decode(text.encode("ascii"), validate=True)
    except (binascii.Error, UnicodeEncodeError):
        raise ValueError("episode_digests is not base64") from None
    if len(raw) % DIGEST_BYTES:
        raise ValueError(f"episode_digests must hold {DIGEST_BYTES} bytes an episode")
    return np.frombuffer(raw, dtype="<u8")


def marked(header: dict) -> dict:
    """A monitor file's header as written: RECORD_MARK where its info records digests."""
    header = {key: value for key, value in header.items() if key != RECORD_MARK}
    info = header.get("info")
    if isinstance(info, dict) and info.get("episode_digests") is not None:
        header[RECORD_MARK] = True
    return header


def check_record(header: dict) -> None:
    """Refuses (a ValueError: a malformed file) a monitor file whose record of the episodes it
    was fitted and calibrated on is missing though its fit wrote one, or holds no episode."""
    info = header.get("info")
    if not isinstance(info, dict):
        return
    digests, mark = info.get("episode_digests"), header.get(RECORD_MARK, False)
    if mark is not True and mark is not False:
        raise ValueError(f"{RECORD_MARK} must be true or false")
    if digests is None:
        if mark:
            raise ValueError(
                "its fit recorded the episodes it was fitted and calibrated on, but the record "
                "(episode_digests) is gone: a damaged file, refused rather than judged with "
                "the training-episode guard off"
            )
        return  # written before the digests were kept: its outputs say so
    fitted = info.get("train_episodes")
    if not len(decode(digests)) and isinstance(fitted, int) and fitted > 0:
        raise ValueError(
            f"episode_digests records no episode, where it was fitted on {fitted}: a damaged "
            "record, refused rather than judged with the training-episode guard off"
        )
    records = info.get("recalibrations")
    for number, record in enumerate(records if isinstance(records, list) else [], 1):
        if not isinstance(record, dict):
            continue
        if "episode_digests" not in record:
            if mark:
                raise ValueError(f"recalibration {number} lacks its episode_digests")
            continue
        episodes = record.get("episodes")
        if not len(decode(record["episode_digests"])) and isinstance(episodes, int) and episodes:
            raise ValueError(
                f"recalibration {number}'s episode_digests records no episode, where it was "
                f"calibrated on {episodes}: a damaged record"
            )


def corpus_record(corpus: Corpus, earlier: str | None = None) -> str:
    """The record of `corpus`'s episodes, joined to an `earlier` record (a fit's fit part,
    then its calibration episodes)."""
    digests = episode_digests(corpus)
    if earlier:
        digests = np.concatenate([decode(earlier), digests])
    return encode(digests)


@dataclass(frozen=True)
class SeenEpisodes:
    """Which episodes of judged logs the monitor was fitted or calibrated on."""

    known: bool  # False: its file records no digests (written before they were kept)
    mask: np.ndarray  # per episode of the judged corpus (all False when not known)
    ids: np.ndarray  # the judged episodes' ids, in the mask's order
    files: list[str]  # the judged episodes' log files, in the mask's order
    # True: of training logs given beside them (seen_in), not of the monitor's own record
    in_training_logs: bool = False

    @property
    def count(self) -> int:
        return int(self.mask.sum())

    @property
    def total(self) -> int:
        return len(self.mask)

    def count_or_none(self) -> int | None:
        """How many, for a JSON or a table (None: cannot be checked)."""
        return self.count if self.known else None

    def mark(self, decisions: pd.DataFrame) -> pd.DataFrame:
        """`decisions` (one row per episode, by episode_id) with the training_episode column:
        True for an episode the monitor was fitted or calibrated on, empty when not known."""
        import pandas as pd

        if not self.known:
            column = pd.array([pd.NA] * len(decisions), dtype="boolean")
        else:
            seen = set(self.ids[self.mask].tolist())
            column = pd.array(decisions["episode_id"].isin(seen).to_numpy(), dtype="boolean")
        return decisions.assign(training_episode=column)

    def to_dict(self) -> dict:
        return {"checked": self.known, "count": self.count_or_none(), "of": self.total}

    def note(self) -> str | None:
        """What every output says of them (None when there is nothing to say)."""
        if not self.known:
            return (
                "this monitor file records no digests of its training episodes (written "
                "before they were kept): whether these logs hold them cannot be checked"
            )
        if self.count and self.in_training_logs:
            return (
                f"{self.count} of the {len(self.mask)} test episodes are episodes of the "
                "training logs: they are not test results"
            )
        if self.count:
            return (
                f"{self.count} of {len(self.mask)} episodes are ones the monitor was fitted "
                "or calibrated on (marked training_episode): they are not test results"
            )
        return None


def monitor_digests(info) -> np.ndarray | None:
    """Every digest a monitor's record holds (its fit and calibration, then each
    recalibration's); None when its fit's were never recorded."""
    if info.episode_digests is None:
        return None
    parts = [decode(info.episode_digests)]
    parts += [decode(r["episode_digests"]) for r in info.recalibrations if "episode_digests" in r]
    return np.concatenate(parts)


def _seen(mask: np.ndarray, corpus: Corpus, known: bool = True) -> SeenEpisodes:
    files = [corpus.files[i] for i in corpus.file_index]
    return SeenEpisodes(known, mask, np.asarray(corpus.episode_id), files)


def seen_by(info, corpus: Corpus) -> SeenEpisodes:
    """Which episodes of `corpus` the monitor with record `info` has seen."""
    known = monitor_digests(info)
    if known is None:
        return _seen(np.zeros(corpus.n_episodes, dtype=bool), corpus, known=False)
    return _seen(np.isin(episode_digests(corpus), known), corpus)


def seen_in(training: Corpus, corpus: Corpus) -> SeenEpisodes:
    """Which episodes of `corpus` are episodes of `training` (a comparison's fit corpus)."""
    mask = np.isin(episode_digests(corpus), episode_digests(training))
    return replace(_seen(mask, corpus), in_training_logs=True)


def join_seen(parts: list[SeenEpisodes]) -> SeenEpisodes:
    """seen_by of log files judged one at a time (a replay by file: each task's, found where
    its log is in memory), joined in file order."""
    return SeenEpisodes(
        all(part.known for part in parts),
        np.concatenate([part.mask for part in parts]) if parts else np.zeros(0, bool),
        np.concatenate([part.ids for part in parts]) if parts else np.zeros(0, np.int64),
        [file for part in parts for file in part.files],
    )


def refuse_seen(seen: SeenEpisodes, allow: bool, *, verb: str) -> SeenEpisodes:
    """`seen` when the verb may report on these logs: a TrainingEpisodesError naming a file
    and the count when they hold seen episodes and `allow` is not given."""
    if seen.count and not allow:
        first = int(np.flatnonzero(seen.mask)[0])
        raise TrainingEpisodesError(
            Worded(
                f"{seen.files[first]}: {seen.count} of the {seen.total} episodes given to "
                f"{verb} are ones the monitor was fitted or calibrated on (by content; "
                f"episode {seen.ids[first]} is the first): judge it on episodes it never saw, "
                "or pass ",
                ALLOW,
                " to report them, marked",
            )
        )
    return seen
