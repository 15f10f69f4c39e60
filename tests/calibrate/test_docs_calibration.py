"""docs/calibration.md's parameter table is the one CalibrationConf generates."""

from __future__ import annotations

from paths import REPO

from dbw_bridge.calibrate.conf import parameter_table_markdown
from dbw_bridge.docgen import current_block


def test_parameter_table_matches_the_dataclass():
    text = (REPO / "docs" / "calibration.md").read_text(encoding="utf-8")
    assert current_block(text, "calibration-params") == parameter_table_markdown()
