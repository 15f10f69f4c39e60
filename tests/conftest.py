"""Shared fixtures: paths to the repository's and the workplace's data."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

from paths import CYCLES_DIR, RAV4_DBC, RAV4_LOG, SPEC  # noqa: F401  (re-exported)
from paths import RAV4_EXCERPT, RAV4_FULL, RealLog
from paths import REFERENCE_CONFIG, REFERENCE_DBC, REPO, SHARED, SHARED_DATA, RAV4_DIR  # noqa: F401

# The codec's DBC layouts cache (dbw_bridge.codec_cache) of this test run: a fresh folder, never the
# user's ~/.cache; the processes the tests start inherit it.
os.environ.pop("DBW_BRIDGE_NO_CACHE", None)
os.environ["DBW_BRIDGE_CACHE_DIR"] = tempfile.mkdtemp(prefix="dbw-bridge-test-cache.")
atexit.register(shutil.rmtree, os.environ["DBW_BRIDGE_CACHE_DIR"], ignore_errors=True)

#: Long property runs, by hand (not in tools/test): ``--hypothesis-profile=attack`` (tests/test_bridge_invariants.py)
settings.register_profile("attack", max_examples=2000, stateful_step_count=80)


def _need(path: Path, what: str) -> Path:
    if not path.exists():
        pytest.skip(f"needs {path} ({what}; only the workplace's ../shared has it, a clone does not)")
    return path


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty DBC layouts cache of the test's own (DBW_BRIDGE_CACHE_DIR), switched on."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("DBW_BRIDGE_CACHE_DIR", str(folder))
    monkeypatch.delenv("DBW_BRIDGE_NO_CACHE", raising=False)
    return folder


@pytest.fixture
def rav4_dbc() -> Path:
    """The real Toyota RAV4 DBC (opendbc's, committed in tests/data)."""
    return RAV4_DBC


@pytest.fixture
def rav4_log() -> Path:
    """The committed 2.6 s excerpt of the real Toyota RAV4 candump log."""
    return RAV4_LOG


@pytest.fixture(params=[RAV4_EXCERPT, pytest.param(RAV4_FULL, marks=pytest.mark.shared)], ids=lambda log: log.name)
def real_log(request: pytest.FixtureRequest) -> RealLog:
    """The committed excerpt of the real RAV4 log, then the whole 60 s log (skips without ../shared)."""
    log: RealLog = request.param
    if log is RAV4_FULL:
        _need(log.path, "the whole 60 s RAV4 log")
    return log


@pytest.fixture
def cycles_dir() -> Path:
    """The FASTSim drive cycles (``configs/cycles``, committed)."""
    return CYCLES_DIR


@pytest.fixture
def spec_path() -> Path:
    """The reference vehicle's CAN spec from ../shared (skips when absent)."""
    return _need(SPEC, "the reference vehicle's CAN spec")
