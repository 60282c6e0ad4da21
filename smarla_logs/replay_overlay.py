"""A replay's result as files a robotics viewer opens beside the logs: risk.mcap (the overlay,
logformat/overlay.py) on the source logs' own times, and foxglove-layout.json (the case's
layout, or one made from the logs' names) beside it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import atomic_write_text, save_with
from .corpus import Corpus, local_copy
from .errors import OutputError
from .logformat.layout import channels_of, foxglove_layout, missing_paths, without_paths
from .logformat.overlay import write_overlay
from .logformat.scene_reader import read_scenes
from .logformat.timeline import times_of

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


def default_layout(corpus: Corpus) -> dict:
    """The layout made from the logs' names, the camera on the first log's static scene."""
    meta = corpus.metadata[0]
    static = read_scenes(local_copy(corpus.files[0]), set()).static if corpus.files else None
    view = static.view if static is not None else None
    return foxglove_layout(meta.state_fields, meta.action_names, view)


def write_replay_overlay(
    out: Path, corpus: Corpus, risk: pd.DataFrame, rule, *, about: dict, layout: dict | None
) -> tuple[Path, Path, list[str]]:
    """risk.mcap and foxglove-layout.json into `out`, and warnings; `layout`: the case's
    (None: made from the names). What the layout names that neither the first log nor the
    overlay has (logs of a format before 1.3, or recorded with --no-scene, have no Foxglove
    channels) is left out of it, and said: a panel must not stay empty without a word."""
    overlay, layout_file = out / OVERLAY_NAME, out / LAYOUT_NAME
    times = step_log_times(corpus, risk)
    about = {key: str(value) for key, value in about.items()}
    try:
        save_with(
            overlay,
            lambda path: write_overlay(
                path, risk, times, statistic=rule.statistic, threshold=rule.threshold,
                about=about,
            ),
        )  # fmt: skip
    except OSError as exc:
        raise OutputError(f"{overlay}: cannot write the overlay ({exc.strerror or exc})") from None
    layout = layout if layout is not None else default_layout(corpus)
    channels = channels_of(overlay) | channels_of(local_copy(corpus.files[0]))
    missing = missing_paths(layout, channels)
    warnings = []
    if missing:
        layout = without_paths(layout, set(missing))
        warnings.append(
            f"{layout_file.name}: {len(missing)} of the layout's paths are not in the logs "
            f"(e.g. {missing[0]}; logs of a format before 1.3 or recorded with --no-scene "
            "have no Foxglove channels): left out"
        )
    atomic_write_text(layout_file, json.dumps(layout, indent=2) + "\n")
    return overlay, layout_file, warnings
