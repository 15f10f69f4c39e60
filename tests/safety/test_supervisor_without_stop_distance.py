"""``stop_distance`` is an optional input: a config without it builds a bridge that engages and drives
(the controller then has no stop to plan for). Kills `Supervisor.__init__` 96 (the input's DBC maximum read
from an input that is not configured). Driven with the scripted reference car (cantools, bitwise CRC).
"""

from __future__ import annotations

from reference_car import engaged, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState


def test_a_config_without_stop_distance_engages():
    doc = reference_document()
    del doc["inputs"]["stop_distance"]
    config = config_from_mapping(doc, "no_stop.yaml")
    assert "stop_distance" not in config.inputs
    h = engaged(Bridge(config), 36.0)
    h.run(0.5)
    assert h.bridge.state == DbwState.ENGAGED
    assert h.bridge.last_cycle.faults == 0
