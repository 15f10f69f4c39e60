"""Shared fixtures: paths to the repository's and the workplace's data."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
REFERENCE_DBC = REPO / "dbc" / "dbw_reference.dbc"
REFERENCE_CONFIG = REPO / "configs" / "reference.yaml"
SHARED = REPO.parent / "shared"
SHARED_DATA = SHARED / "data"
RAV4_DIR = SHARED_DATA / "real" / "toyota_rav4_comma2k19"
RAV4_DBC = RAV4_DIR / "toyota_2017.dbc"
RAV4_LOG = RAV4_DIR / "rav4_2018-08-02_segment40.log"
CYCLES_DIR = SHARED_DATA / "cycles"
SPEC = SHARED / "spec" / "reference-vehicle-can.md"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"needs {path} (the workplace's ../shared data, absent on a fresh clone)")
    return path


@pytest.fixture
def rav4_dbc() -> Path:
    """The real Toyota RAV4 DBC from ../shared (skips when absent)."""
    return _need(RAV4_DBC)


@pytest.fixture
def rav4_log() -> Path:
    """The real Toyota RAV4 candump log from ../shared (skips when absent)."""
    return _need(RAV4_LOG)


@pytest.fixture
def cycles_dir() -> Path:
    """The FASTSim drive cycles from ../shared (skips when absent)."""
    return _need(CYCLES_DIR)


@pytest.fixture
def spec_path() -> Path:
    """The reference vehicle's CAN spec from ../shared (skips when absent)."""
    return _need(SPEC)
