"""Paths to the repository's and the workplace's data (import as ``from paths import ...``).

Kept out of conftest.py because tests/socketcan has a conftest of its own and
``from conftest import`` would pick whichever was imported first.
"""

from __future__ import annotations

from pathlib import Path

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
