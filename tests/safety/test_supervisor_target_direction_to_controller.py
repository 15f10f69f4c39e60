"""The supervisor hands the controller the target's direction: reversing with the nose up is going
downhill, so the controller's slope compensation takes acceleration off (negative), where driving forwards
on the same pitch adds it. Kills `Supervisor.assess` 355 (the direction of the assessment dropped: the
controller took a reverse target for a forward one). Driven with the scripted reference car (cantools,
bitwise CRC).
"""

from __future__ import annotations

import pytest
from reference_car import engaged, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping


def slope_compensating_config():
    doc = reference_document()
    doc.setdefault("control", {})["enable_slope_offset"] = True
    return config_from_mapping(doc, "slope.yaml")


@pytest.mark.parametrize("reverse, sign", [(False, 1.0), (True, -1.0)])
def test_the_slope_compensation_follows_the_direction_of_travel(reverse, sign):
    h = engaged(Bridge(slope_compensating_config()), 5.0, pitch_deg=5.0, reverse=reverse)
    h.run(0.5)
    assert h.bridge.last_cycle.debug.slope_offset_compensation * sign > 0.3
