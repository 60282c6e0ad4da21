"""The cost model of docs/scale.md, measured on the shipped sample corpora.

python benchmarks/cost_model.py        # prints the per-stage costs and the projection

Per step: recording (Cart-Pole, --no-scene, one process), reading MCAP into columns (no cache),
the abstraction (vocabulary + transform), replay (SMARLA, 100 trees); forest fits at two corpus
sizes and two levels, for how they grow; the memory each in-memory stage holds per step and per
abstract state. The projection multiplies these by the episode counts (single-core seconds,
then divided over cores; no overheads assumed beyond the measured ones).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("SMARLA_CACHE_DIR", tempfile.mkdtemp(prefix="smarla-cost-cache-"))

from smarla_logs.corpus import load_corpus  # noqa: E402
from smarla_logs.monitors.abstraction import QIrrelevanceAbstraction  # noqa: E402
from smarla_logs.monitors.boosted.model import BoostedMonitor  # noqa: E402
from smarla_logs.monitors.smarla.features import episode_matrix  # noqa: E402
from smarla_logs.monitors.smarla.model import SafetyMonitor, _fit_forest  # noqa: E402

SAMPLES = REPO / "sample_logs"
AGENTS = REPO / "recorders" / "shipped_agents"


def timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def recording_per_step(episodes: int = 100) -> float:
    import torch

    from recorders.agents import load_agent
    from recorders.cases import get_case
    from recorders.recorder import Shard, record_shard

    torch.set_num_threads(1)
    case, agent = get_case("cartpole"), load_agent(AGENTS / "cartpole.zip")
    path = Path(tempfile.mkdtemp()) / "r.mcap"
    record_shard(case, agent, Shard(path, 0, 2, with_scene=False))  # imports, first calls
    seconds = timed(lambda: record_shard(case, agent, Shard(path, 0, episodes, with_scene=False)))
    return seconds / load_corpus([path], use_cache=False).n_steps


def forest_fit_seconds(corpus, d: float, trees: int = 100) -> tuple[float, int, int]:
    abstraction = QIrrelevanceAbstraction.fit(corpus.q_values, d)
    states = abstraction.transform(corpus.q_values)
    matrix = episode_matrix(states, corpus.offsets, abstraction.n_states, "presence")
    seconds = timed(lambda: _fit_forest(matrix, corpus.unsafe, trees, 0))
    return seconds, abstraction.n_states, matrix.nnz


def main() -> None:
    rows = []
    record_step = recording_per_step()
    rows.append(("record (Cart-Pole, no scene)", f"{record_step * 1e6:.0f} us/step"))
    for case in ("cartpole", "highway"):
        logs = [SAMPLES / case / "train", SAMPLES / case / "test"]
        read = timed(lambda logs=logs: load_corpus(logs, use_cache=False))
        corpus = load_corpus(logs)
        steps = corpus.n_steps
        rows.append(
            (f"read MCAP -> columns ({case}, {steps} steps)", f"{read / steps * 1e6:.2f} us/step")
        )
        d = float(np.ptp(corpus.q_values)) / 200
        abstraction_seconds = timed(
            lambda c=corpus, d=d: QIrrelevanceAbstraction.fit(c.q_values, d).transform(c.q_values)
        )
        rows.append(
            (
                f"abstraction vocabulary + transform ({case})",
                f"{abstraction_seconds / steps * 1e6:.2f} us/step",
            )
        )
        half = corpus.subset(np.arange(corpus.n_episodes // 2))
        for level in (d, d / 4):
            small, states_small, _ = forest_fit_seconds(half, level)
            full, states, nnz = forest_fit_seconds(corpus, level)
            rows.append(
                (
                    f"forest fit, 100 trees ({case}, d={level:.3g})",
                    f"{half.n_episodes} episodes/{states_small} states: {small:.2f} s; "
                    f"{corpus.n_episodes}/{states}: {full:.2f} s (x{full / small:.2f} for x2 "
                    f"episodes); matrix {nnz / corpus.n_episodes:.1f} non-zeros/episode",
                )
            )
        monitor = SafetyMonitor.fit(corpus, d=d)
        replay = timed(lambda c=corpus, m=monitor: m.risk_curves(c))
        rows.append((f"replay, SMARLA 100 trees ({case})", f"{replay / steps * 1e6:.2f} us/step"))
        fitted = {}
        fit = timed(lambda c=corpus, d=d, f=fitted: f.update(m=BoostedMonitor.fit(c, d=d, seed=0)))
        replay = timed(lambda c=corpus, f=fitted: f["m"].risk_curves(c))
        rows.append(
            (
                f"hybrid (default monitor) fit at a given d, replay ({case})",
                f"fit {fit:.1f} s for {corpus.n_episodes} episodes; replay "
                f"{replay / steps * 1e6:.2f} us/step",
            )
        )
        n_actions, state = corpus.q_values.shape[1], corpus.states.shape[1]
        per_step = n_actions * 8 + state * corpus.states.itemsize + 16
        rows.append(
            (
                f"memory in the analyser ({case})",
                f"{per_step} bytes/step (Q float64, state, action, reward); vocabulary "
                f"{n_actions * 8} bytes/state; mean episode {steps / corpus.n_episodes:.0f} steps",
            )
        )
    print("| stage | measured |")
    print("|---|---|")
    for stage, value in rows:
        print(f"| {stage} | {value} |")


if __name__ == "__main__":
    main()
