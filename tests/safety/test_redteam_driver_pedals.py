"""Red team: a driver pedal input whose DBC range never reaches its override threshold.

The driver override compares the pedal with ``driver_brake_override_pct`` (5 %) and
``driver_throttle_override_pct`` (10 %). A DBC that gives the pedal as a fraction ([0|1], no unit)
loads once the config says ``unit: "%"`` (the hint the loader gives for a unitless signal): the pedal
then tops out at 1 % and the driver standing on it never takes the car back. The loader now refuses
a pedal whose range ends at or below its threshold, naming the key.
"""

from __future__ import annotations

import re

import pytest
from dbc_variant import variant_document
from reference_car import engaged

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import ConfigError, config_from_mapping
from dbw_bridge.safety import DbwState

PEDALS = {
    "driver_brake_pedal": (' SG_ BRAKE_PEDAL_DRIVER : 0|8@1+ (0.5,0) [0|100] "%" DBW_BRIDGE',
                           "BRAKE_PEDAL_DRIVER", "driver_brake_override_pct"),
    "driver_throttle_pedal": (' SG_ THROTTLE_PEDAL_DRIVER : 8|8@1+ (0.5,0) [0|100] "%" DBW_BRIDGE',
                              "THROTTLE_PEDAL_DRIVER", "driver_throttle_override_pct"),
}


def _document(tmp_path, role: str, scale: str, top: str, unit: str):
    line, signal, _ = PEDALS[role]
    start = 0 if role == "driver_brake_pedal" else 8
    doc = variant_document(tmp_path, line, f' SG_ {signal} : {start}|8@1+ ({scale},0) [0|{top}] "{unit}" DBW_BRIDGE',
                           "pedal.dbc")
    doc["inputs"][role] = {"message": "DRIVER_RPT", "signal": signal, "required": True, "unit": "%"}
    return doc


@pytest.mark.parametrize("role", sorted(PEDALS))
def test_a_pedal_that_cannot_reach_its_override_threshold_is_refused(tmp_path, role):
    threshold_key = PEDALS[role][2]
    with pytest.raises(ConfigError, match=re.escape(f"pedal.yaml: inputs.{role}: ")) as error:
        config_from_mapping(_document(tmp_path, role, "0.004", "1", ""), "pedal.yaml")
    assert threshold_key in str(error.value)


@pytest.mark.parametrize("role", sorted(PEDALS))
def test_a_pedal_whose_range_reaches_past_its_threshold_loads_and_overrides(tmp_path, role):
    # the same unitless signal, scaled to percent: the unit override is legitimate and the driver wins
    config = config_from_mapping(_document(tmp_path, role, "0.4", "100", ""), "pedal.yaml")
    h = engaged(Bridge(config), 36.0)
    if role == "driver_brake_pedal":
        h.inputs.BRAKE_PEDAL_DRIVER = 40.0
    else:
        h.inputs.THROTTLE_PEDAL_DRIVER = 40.0
    h.run(0.05)
    assert h.bridge.state == DbwState.OFF
