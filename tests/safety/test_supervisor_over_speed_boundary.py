"""A car *faster* than ``vehicle_max_speed`` does not become READY; one exactly at it does (144 km/h is
exactly the reference car's 40 m/s after decoding). Kills `Supervisor.assess` 344 (``speed > vmax`` ->
``>=``). Driven with the scripted reference car (cantools, bitwise CRC).
"""

from __future__ import annotations

import pytest
from reference_car import Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState


@pytest.mark.parametrize("kmh, state", [(144.0, DbwState.READY), (144.01, DbwState.OFF)])
def test_ready_at_exactly_the_vehicle_max_speed_not_above(kmh, state):
    h = Harness(Bridge(load_reference_config()))
    assert h.bridge.config.control.vehicle_max_speed == 40.0
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.TARGET_SPEED = kmh, 1, 30.0
    h.run(0.3)
    assert h.bridge.state == state, h.bridge.last_cycle.faults
    assert h.bridge.last_cycle.faults == 0
