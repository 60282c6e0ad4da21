"""replay's overlay: its result as files a robotics viewer opens beside the logs: risk.mcap
(logformat/overlay.py) on the source logs' own times, and foxglove-layout.json (the case
plug-in's layout, or one made from the logs' names). The verb (__init__.py) writes them
through io.output_files.write_output, as its other files."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from ...base.case_plugins import registered_plugin
from ...corpus import Corpus, local_copy
from ...logformat.layout import channels_of, foxglove_layout, missing_paths, without_paths
from ...logformat.overlay import overlay_bytes
from ...logformat.scene_reader import read_scenes
from ...logformat.timeline import channels_in, times_of

OVERLAY_NAME = "risk.mcap"
LAYOUT_NAME = "foxglove-layout.json"


def step_log_times(corpus: Corpus, risk: pd.DataFrame) -> np.ndarray:
    """The source log's time of each row of the replay's risk frame (rows in corpus order)."""
    episode_of_row = corpus.step_episode
    if len(episode_of_row) != len(risk):
        raise ValueError("the risk frame has not one row per step of the corpus")
    file_of_row = corpus.file_index[episode_of_row]
    episode_id, t = risk["episode_id"].to_numpy(), risk["t"].to_numpy()
    times = np.empty(len(risk), dtype=np.uint64)
    for f, file in enumerate(corpus.files):
        rows = np.flatnonzero(file_of_row == f)
        if len(rows):
            times[rows] = times_of(local_copy(file), episode_id[rows], t[rows])
    return times


def case_layout(case_name: str) -> dict | None:
    """The Foxglove layout a registered case plug-in ships; None where it ships none, the
    name is no registered case, or the plug-in does not load here (without the record extra).
    The name is the logs': it is looked up among the registered plug-ins only, never imported
    (base.case_plugins, the case registry viz reads too)."""
    case = registered_plugin(case_name)
    layout = getattr(case, "layout", None)
    return layout() if callable(layout) else None


def default_layout(corpus: Corpus) -> dict:
    """The layout made from the logs' names, the camera on the first log's static scene."""
    meta = corpus.metadata[0]
    static = read_scenes(local_copy(corpus.files[0]), set()).static if corpus.files else None
    return foxglove_layout(meta.state_fields, meta.action_names, static and static.view)


def overlay_files(
    corpus: Corpus, risk: pd.DataFrame, rule, *, about: dict
) -> tuple[dict[str, bytes], list[str]]:
    """{file name: bytes} of risk.mcap and foxglove-layout.json, and warnings. What the
    layout names that neither the first log nor the overlay has (logs of a format before 1.3,
    or recorded with --no-scene or --no-foxglove, have no Foxglove channels) is left out of
    it, and said: a panel must not stay empty without a word."""
    overlay = overlay_bytes(
        risk,
        step_log_times(corpus, risk),
        statistic=rule.statistic,
        threshold=rule.threshold,
        about={key: str(value) for key, value in about.items()},
    )
    layout = case_layout(corpus.case)
    warnings = []
    if layout is None and ":" in corpus.case:  # a forged name, as no recorder writes one
        warnings.append(
            f"{LAYOUT_NAME}: the logs' case {corpus.case!r} is no registered case (a name in "
            "a log never chooses code to import): the layout is made from the logs' names"
        )
    layout = layout or default_layout(corpus)
    channels = channels_of(overlay) | channels_in(local_copy(corpus.files[0]))
    missing = missing_paths(layout, channels)
    if missing:
        layout = without_paths(layout, set(missing))
        warnings.append(
            f"{LAYOUT_NAME}: {len(missing)} of the layout's paths are not in the logs "
            f"(e.g. {missing[0]}; logs of a format before 1.3, or recorded without scenes or "
            "without Foxglove channels, have none): left out"
        )
    layout_text = json.dumps(layout, indent=2) + "\n"
    return {OVERLAY_NAME: overlay, LAYOUT_NAME: layout_text.encode()}, warnings
