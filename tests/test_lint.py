"""The code passes ruff's checks (pyproject.toml [tool.ruff]): unused imports, undefined names, syntax."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from paths import REPO


def test_ruff_finds_nothing() -> None:
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed (the dev extra; tools/test installs it)")
    result = subprocess.run([ruff, "check", "--no-cache", "dbw_bridge", "tests", "tools"], cwd=REPO,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
