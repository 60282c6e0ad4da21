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

sys.path.insert(0, str(Path(__file__).parent))

REPO = Path(__file__).resolve().parents[1]
SAMPLE_AGENTS = REPO / "recorders" / "shipped_agents"


@pytest.fixture(scope="session")
def cartpole_agent() -> Path:
    return SAMPLE_AGENTS / "cartpole.zip"


@pytest.fixture(scope="session")
def mountaincar_agent() -> Path:
    return SAMPLE_AGENTS / "mountaincar.zip"
