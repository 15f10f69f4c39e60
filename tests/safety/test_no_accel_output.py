"""No output role may send an acceleration command: it would have no enable and no envelope.

A vehicle taking an acceleration request would read the bridge's 0 m/s^2 while OFF as "hold this
speed", and the envelope's rate and pedal limits would not bound it. The bridge drives through the
throttle and brake outputs only; the request is reported in the status frame (``accel_cmd``).
"""

from __future__ import annotations

import pytest
from reference_car import reference_document

from dbw_bridge.config import config_from_mapping
from dbw_bridge.errors import ConfigError


def test_an_acceleration_command_output_is_refused_by_name():
    doc = reference_document()
    doc["outputs"]["accel"] = {"message": "DBW_STATUS", "command": "ACCEL_CMD"}
    with pytest.raises(ConfigError, match=r"^x\.yaml: outputs\.accel: unknown key"):
        config_from_mapping(doc, "x.yaml")
