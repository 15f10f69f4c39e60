"""A checksum without a counter on a safety input is a reduction too: it needs an acknowledgement.

Such a scheme (``e2e: toyota``) proves a frame was not corrupted but not that it is new: a sender or
gateway stuck repeating its last frame keeps the input fresh for ever, and a replayed frame is taken.
"""

from __future__ import annotations

import pytest
from reference_car import load_with_reduction_warnings, reference_document

from dbw_bridge.config import config_from_mapping
from dbw_bridge.errors import ConfigError


def test_a_checksum_only_scheme_on_a_safety_input_needs_an_acknowledgement(caplog):
    doc = reference_document()
    doc["messages"]["VEHICLE_SPEED_RPT"] = {"e2e": "toyota"}
    with pytest.raises(ConfigError, match=r"^x\.yaml: messages\.VEHICLE_SPEED_RPT\.e2e: VEHICLE_SPEED_RPT carries "
                                          r"speed.* a checksum and no counter.*acknowledge\.e2e_checksum_only"):
        config_from_mapping(doc, "x.yaml")
    doc["acknowledge"] = {"e2e_checksum_only": ["VEHICLE_SPEED_RPT"]}
    config, warnings = load_with_reduction_warnings(doc, caplog)
    assert config.messages["VEHICLE_SPEED_RPT"].e2e == "toyota"
    assert len(warnings) == 1 and "acknowledge.e2e_checksum_only: VEHICLE_SPEED_RPT" in warnings[0]


def test_a_checksum_only_scheme_on_a_message_without_safety_inputs_is_no_reduction():
    doc = reference_document()
    doc["messages"]["IMU_RPT"] = {"e2e": "toyota"}
    for role in ("pitch", "imu_valid"):  # neither a safety input nor (now) required: no reduction
        doc["inputs"][role]["required"] = False
    config_from_mapping(doc, "x.yaml")
    doc["acknowledge"] = {"e2e_checksum_only": ["IMU_RPT"]}
    with pytest.raises(ConfigError, match=r"acknowledge\.e2e_checksum_only\[0\]: 'IMU_RPT': nothing to acknowledge"):
        config_from_mapping(doc, "x.yaml")


def test_the_checksum_only_warning_names_every_input_it_carries_and_what_is_lost(caplog):
    doc = reference_document()
    doc["messages"]["VEHICLE_SPEED_RPT"] = {"e2e": "toyota"}
    doc["acknowledge"] = {"e2e_checksum_only": ["VEHICLE_SPEED_RPT"]}
    assert load_with_reduction_warnings(doc, caplog)[1] == [
        "x.yaml: safety reduction acknowledged (acknowledge.e2e_checksum_only: VEHICLE_SPEED_RPT): "
        "VEHICLE_SPEED_RPT carries speed, speed_valid with a checksum and no counter (e2e: toyota; a sender "
        "stuck repeating its last frame keeps them fresh, a replayed frame is taken as new)"]
