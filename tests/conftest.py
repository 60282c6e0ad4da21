"""Test-wide settings: every cache and config goes to a temporary folder, never HOME."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import pytest

_SANDBOX = Path(tempfile.mkdtemp(prefix="smarla-tests-"))
for variable in ("XDG_CACHE_HOME", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "MPLCONFIGDIR"):
    os.environ[variable] = str(_SANDBOX / variable.lower())
os.environ["SMARLA_CACHE_DIR"] = str(_SANDBOX / "smarla-cache")
os.environ["MINARI_DATASETS_PATH"] = str(_SANDBOX / "minari")  # Minari's own default is HOME
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
# Recordings are timed from a pinned wall-clock start (the reproducible-builds convention), so
# two recordings of the same seeds are the same bytes; tests of the unpinned start unset it.
os.environ["SOURCE_DATE_EPOCH"] = "1798761600"  # 2027-01-01T00:00:00Z

sys.path.insert(0, str(Path(__file__).parent))

REPO = Path(__file__).resolve().parents[1]
SAMPLE_AGENTS = REPO / "recorders" / "shipped_agents"


@pytest.fixture(scope="session")
def cartpole_agent() -> Path:
    return SAMPLE_AGENTS / "cartpole.zip"


@pytest.fixture(scope="session")
def mountaincar_agent() -> Path:
    return SAMPLE_AGENTS / "mountaincar.zip"


# -- the README's command: the longest files start first ---------------------------------------
# `--dist loadfile` gives each worker whole files, and pytest-xdist by default hands them out in
# order of their number of tests: the doc runs (one or two tests of minutes each) came last, so
# one of them ran alone at the end while the other worker had nothing to do. These start first,
# longest first (as `--durations=40` measured them); the rest follow in pytest-randomly's order.
LONGEST_FIRST = (
    "tests/test_readme_quick_start.py",
    "tests/test_hybrid.py",
    "tests/test_your_own_environment_doc.py",
    "tests/test_reliability.py",
    "tests/test_ray_backend.py",
    "tests/test_cli.py",
    "tests/test_archived_runs_doc.py",
    "tests/test_viz.py",
    "tests/test_recorder.py",
    "tests/test_reliability_doors.py",
    "tests/test_kills.py",
    "tests/test_evaluation.py",
    "tests/test_own_environment.py",
    "tests/test_monitor.py",
    "tests/test_archived_runs.py",
)


def pytest_configure(config: pytest.Config) -> None:
    if getattr(config.option, "dist", "no") == "loadfile":  # the controller of the README's run
        config.option.loadscopereorder = False  # the files in the order the workers collect


@pytest.hookimpl(trylast=True)  # after pytest-randomly's shuffle, which this keeps within files
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not hasattr(config, "workerinput"):  # a run in one process keeps the random order
        return
    rank = {path: i for i, path in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], len(rank)))
