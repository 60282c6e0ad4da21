"""What one recorded episode looks like to the visualisation: its steps, risk and decisions."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.case_plugins import registered_plugin
from ..corpus import Corpus, local_copy
from ..logformat.scene import SceneFrame, frames_of_states
from ..logformat.scene_reader import read_scenes
from ..monitors import CRITERIA, AlarmRule, RiskCurves
from ..scoring import alarm_flags, as_rule, first_alarm_steps

SAFE, WARNING, ALARM = "safe", "warning", "alarm"
LANE_COLORS = {SAFE: (46, 160, 67), WARNING: (230, 160, 20), ALARM: (214, 39, 40)}


@dataclass
class EpisodeView:
    index: int  # in the corpus
    episode_id: int
    role: str  # "safe", "unsafe", "false positive", or "chosen"
    unsafe: bool
    termination: str
    file: str
    states: np.ndarray
    q_values: np.ndarray
    final_state: np.ndarray
    p: np.ndarray
    low: np.ndarray
    up: np.ndarray
    unseen: np.ndarray
    # First crossing of the rule's threshold: the rule's own statistic first, then (only where
    # the model has a band, so they differ) SMARLA's other criteria at that threshold.
    first_alarm: dict[str, int | None]
    score: np.ndarray  # what the rule reads (up for SMARLA; a hybrid may read a Q statistic)
    statistic: str = "upper"  # the rule's own
    has_band: bool = True  # Low < Up somewhere (SMARLA); the hybrid's Low = P = Up
    abstract_states: bool = True  # the monitor reads abstract states (counts unseen ones)
    # The logged scene (none in logs without one): what never moves, and each step's shapes.
    static_scene: SceneFrame | None = None
    scene_frames: list[SceneFrame] = field(default_factory=list)

    def frame(self, step: int) -> SceneFrame | None:
        return self.scene_frames[step] if step < len(self.scene_frames) else None

    @property
    def length(self) -> int:
        return len(self.p)

    @property
    def alarm(self) -> int | None:
        """The step of the rule's first alarm, None if it never alarms."""
        return self.first_alarm[self.statistic]

    def lane(self, rule: AlarmRule | float) -> list[str]:
        """alarm from the rule's first alarm to the episode's end (the decision is sticky, as
        in decisions.csv); before it, warning where the band straddles the rule's threshold
        (a bound crosses it, the rule's statistic not yet) and safe elsewhere."""
        rule = as_rule(rule)
        fired = np.flatnonzero(rule.fires(self.score))
        first = int(fired[0]) if len(fired) else self.length
        if rule.statistic in CRITERIA and self.has_band:
            crossing = rule.fires(self.low) | rule.fires(self.up)
        else:  # no band to straddle
            crossing = np.zeros(self.length, dtype=bool)
        return [
            ALARM if step >= first else WARNING if crossing[step] else SAFE
            for step in range(self.length)
        ]

    @property
    def steps_left(self) -> int | None:
        """Steps after the rule's first alarm before the episode ends (n - j - 1)."""
        return None if self.alarm is None else self.length - self.alarm - 1


def episode_views(
    corpus: Corpus,
    curves: RiskCurves,
    indices: list[int],
    roles: list[str],
    *,
    rule: AlarmRule | float,
    abstract_states: bool = True,
) -> list[EpisodeView]:
    """first_alarm: the rule's own statistic's first crossing of its threshold, then SMARLA's
    other criteria at that threshold where the curves have a band (they would repeat it).
    abstract_states: whether the monitor reads abstract states."""
    rule = as_rule(rule)
    has_band = bool(np.any(curves.low != curves.up))
    criteria = (rule.statistic,)
    if has_band and rule.statistic in CRITERIA:
        criteria += tuple(c for c in CRITERIA if c != rule.statistic)
    first = {c: first_alarm_steps(corpus, alarm_flags(curves, c, rule)) for c in criteria}
    score = curves.value(rule.statistic)
    views = []
    for index, role in zip(indices, roles, strict=True):
        part = corpus.episode_slice(index)
        views.append(
            EpisodeView(
                index=index,
                episode_id=int(corpus.episode_id[index]),
                role=role,
                unsafe=bool(corpus.unsafe[index]),
                termination=str(corpus.termination[index]),
                file=corpus.files[corpus.file_index[index]],
                states=corpus.states[part],
                q_values=corpus.q_values[part],
                final_state=corpus.final_state[index],
                p=curves.p[part],
                low=curves.low[part],
                up=curves.up[part],
                unseen=curves.unseen[part],
                first_alarm={
                    c: (int(first[c][index]) if first[c][index] >= 0 else None) for c in criteria
                },
                score=score[part],
                statistic=rule.statistic,
                has_band=has_band,
                abstract_states=abstract_states,
            )
        )
    return views


def attach_scenes(views: list[EpisodeView], corpus: Corpus) -> None:
    """Reads each view's scene from its log (one pass per file). A format-1.0 log without scene
    topics (1.0 had none but a driving case's vehicles) is drawn as its viewer drew it, by the
    case's plug-in where one is installed (its static scene and `scene_of_states`)."""
    by_file: dict[str, list[EpisodeView]] = {}
    for view in views:
        by_file.setdefault(view.file, []).append(view)
    metadata = dict(zip(corpus.files, corpus.metadata, strict=True))
    for path, in_file in by_file.items():
        scenes = read_scenes(local_copy(path), {v.episode_id for v in in_file})
        meta = metadata.get(path)
        plugin = None
        if scenes.empty and meta is not None and meta.format_version == "1":
            plugin = _case_drawing(meta.case)
        for view in in_file:
            if plugin is not None:
                view.static_scene = plugin.static_scene() if plugin.static_scene else None
                view.scene_frames = frames_of_states(plugin.scene_of_states, view.states)
                continue
            view.static_scene = scenes.static
            view.scene_frames = scenes.frames.get(view.episode_id, [])


def _case_drawing(case_name: str):
    """The case plug-in registered under `case_name` that draws its scene from the states, or
    None (none registered, one that does not load here, as without the record extra, or one
    whose frames need the env): found by its entry point (base.case_plugins), read by its
    public attributes (static_scene, scene_of_states); viz never imports recorders."""
    case = registered_plugin(case_name)
    return case if getattr(case, "scene_of_states", None) is not None else None
