"""Switching the direction-against-gear check off (``safety.direction_check: false``) is a reduction: it
needs ``acknowledge.checks_off: [direction_check]`` and warns at every start, as unprotected or optional
safety inputs do. Without a DIRECTION input the check has nothing to judge, so there is nothing to
acknowledge."""

from __future__ import annotations

import pytest
from reference_car import load_with_reduction_warnings, reference_document

from dbw_bridge.config import config_from_mapping
from dbw_bridge.errors import ConfigError


def test_the_direction_check_off_needs_an_acknowledgement_and_warns(caplog):
    doc = reference_document()
    doc.setdefault("safety", {})["direction_check"] = False
    with pytest.raises(ConfigError, match=r"^x\.yaml: safety\.direction_check: .*list 'direction_check' under "
                                          r"acknowledge\.checks_off"):
        config_from_mapping(doc, "x.yaml")
    doc["acknowledge"] = {"checks_off": ["direction_check"]}
    config, warnings = load_with_reduction_warnings(doc, caplog)
    assert config.safety.direction_check is False
    assert warnings == [
        "x.yaml: safety reduction acknowledged (acknowledge.checks_off: direction_check): DIRECTION is not checked "
        "against the gear (a car rolling against its gear, or a wrong DIRECTION report, is not seen)"]


def test_without_a_direction_input_there_is_nothing_to_acknowledge():
    doc = reference_document()
    del doc["inputs"]["direction"]
    doc.setdefault("safety", {})["direction_check"] = False
    config_from_mapping(doc, "x.yaml")
    doc["acknowledge"] = {"checks_off": ["direction_check"]}
    with pytest.raises(ConfigError, match=r"acknowledge\.checks_off\[0\]: 'direction_check': nothing to acknowledge"):
        config_from_mapping(doc, "x.yaml")
