"""A boosted (hybrid or step) monitor file checked whole before anything in it is used.

The checksum proves a file unchanged since it was written, not that a fit wrote it: someone
with the format in hand can write any arrays and recompute it. So the file must describe one
design a fit can produce (its model, features, training rows and rule agree with each other
and with the arrays it holds, no array more or less), every array must have the dtype and
shape the writer gives it, and the trees must be trees the fit's settings can grow
(tree_checks.py). A consistent forgery (a rule made deaf with an in-range threshold) passes
all of this; only a file signed with SMARLA_MONITOR_KEY tells it apart (monitor_file.py).
"""

from __future__ import annotations

import math

import numpy as np

from ..holdout import HoldoutReport
from ..rule.calibration import AlarmRule
from .step_features import FEATURE_SETS, HYBRID, STEP, feature_names, q_statistics
from .tree_checks import NAMES, TreeLimits, check_tree_shapes, check_trees

TREE_PREFIX = "boost_"
STATE_ARRAYS = ("vocabulary", "state_risk_rate", "state_risk_known", "state_risk_prior")
COMBINATION_ARRAYS = ("combined_model_maxima", "combined_statistic_maxima")
MODELS = ("hybrid", "step")
SHARES = ("upper", "probability", "lower", "combined")  # P or a mean of shares: in [0, 1]


def check_shapes(header: dict, shapes: dict[str, tuple], settings: dict[str, dict]) -> None:
    """Before the arrays are read: the trees' shapes (from the npy headers) within what the
    settings of the file's training rows (`settings`: train_on -> the fit's settings) grow."""
    info = _info(header)
    limits = _limits(info, settings)
    check_tree_shapes(
        {name: shapes[TREE_PREFIX + name] for name in NAMES if TREE_PREFIX + name in shapes},
        limits,
    )


def check_boosted_file(header: dict, arrays: dict[str, np.ndarray], settings: dict[str, dict]):
    """Raises ValueError naming the first thing in the file no fit could have written."""
    info = _info(header)
    model, features = info["model"], info["features"]
    combined = "combined_with" in header
    if model == "step" and features != STEP:
        raise ValueError(f"a step model's file holds the {features} features' arrays")
    d = info["d"]
    if not _is_number(d) or not (d == 0 if features == STEP else math.isfinite(d) and d > 0):
        raise ValueError(f"abstraction level d={d!r} for the {features} features")
    expected = {TREE_PREFIX + name for name in NAMES}
    expected |= set(STATE_ARRAYS) if features == HYBRID else set()
    expected |= set(COMBINATION_ARRAYS) if combined else set()
    if set(arrays) != expected:
        extra, missing = sorted(set(arrays) - expected), sorted(expected - set(arrays))
        design = f"the {model} design ({features} features)"
        raise ValueError(
            f"an array {design} does not hold: {extra[0]!r}"
            if extra
            else f"{design} lacks its {missing[0]!r} array"
        )
    n_actions = info["n_actions"]
    n_features = len(feature_names(n_actions, features))
    if header.get("n_features") != n_features:
        raise ValueError(f"n_features {header.get('n_features')!r}, the design has {n_features}")
    check_trees(arrays, TREE_PREFIX, limits=_limits(info, settings), n_features=n_features)
    if info["trees"] != arrays[TREE_PREFIX + "feature"].shape[0]:
        held = arrays[TREE_PREFIX + "feature"].shape[0]
        raise ValueError(f"trees {info['trees']!r} where the file holds {held} trees")
    if features == HYBRID:
        _check_states(arrays, n_actions)
    if combined:
        for name in COMBINATION_ARRAYS:
            _dtype(arrays[name], "f", name)
    rule = AlarmRule.from_dict(info["alarm_rule"])
    statistics = ("upper", "probability", "lower", *q_statistics(np.zeros((1, 2))))
    if rule.statistic == "combined" and not combined:
        raise ValueError("its alarm rule reads a combination the file does not hold")
    rule.check_reads((*statistics, "combined") if combined else statistics, SHARES)


def _info(header: dict) -> dict:
    """The header's record, its fields the checks read of the types they read them as."""
    info = header["info"]
    if not isinstance(info, dict):
        raise ValueError("the header's info is not a record")
    if info.get("model") not in MODELS:
        raise ValueError(f"unknown boosted model {info.get('model')!r}")
    if info.get("features") not in FEATURE_SETS:
        raise ValueError(f"unknown feature set {info.get('features')!r}")
    for name in ("n_actions", "trees"):
        if not _is_whole(info.get(name)) or info[name] < 1:
            raise ValueError(f"{name} must be a positive whole number, got {info.get(name)!r}")
    names = info.get("action_names")
    if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
        raise ValueError("action_names must be a list of names")
    if len(names) != info["n_actions"]:  # so n_actions is as small as the header is
        raise ValueError(f"{len(names)} action names for {info['n_actions']} actions")
    shares = info.get("feature_importance", {})  # what evaluate's report sorts and prints
    if not isinstance(shares, dict) or not all(
        _is_number(share) and 0 <= share <= 1 for share in shares.values()
    ):
        raise ValueError("feature_importance must map features to shares in [0, 1]")
    HoldoutReport.from_record(info.get("holdout_report", {}))  # a ValueError if malformed
    return info


def _limits(info: dict, settings: dict[str, dict]) -> TreeLimits:
    train_on = info.get("train_on")
    if not isinstance(train_on, str) or train_on not in settings:
        raise ValueError(f"unknown training rows {train_on!r}")
    return TreeLimits.of_settings(settings[train_on])


def _check_states(arrays: dict[str, np.ndarray], n_actions: int) -> None:
    vocabulary = _dtype(arrays["vocabulary"], "i", "vocabulary")
    if vocabulary.ndim != 2 or vocabulary.shape[1] != n_actions:
        raise ValueError(f"the vocabulary must be (states, {n_actions}) abstract states")
    rows = np.ascontiguousarray(vocabulary, dtype=np.int64)
    keys = rows.view(np.dtype((np.void, 8 * n_actions))).ravel()
    if len(keys) > 1 and not np.array_equal(np.unique(keys), keys):
        raise ValueError("the vocabulary is not sorted and distinct (states would be misread)")
    _dtype(arrays["state_risk_rate"], "f", "state_risk_rate")
    _dtype(arrays["state_risk_known"], "b", "state_risk_known")
    prior = _dtype(arrays["state_risk_prior"], "f", "state_risk_prior")
    if prior.shape != ():
        raise ValueError("state_risk_prior must be one number")


def _dtype(array: np.ndarray, kind: str, name: str) -> np.ndarray:
    """The array if it has the writer's dtype: int64, float64 or bool by `kind`."""
    size = 1 if kind == "b" else 8
    if array.dtype.kind != kind or array.dtype.itemsize != size:
        wanted = {"i": "int64", "f": "float64", "b": "bool"}[kind]
        raise ValueError(f"{name} must be {wanted}, got {array.dtype}")
    return array


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
