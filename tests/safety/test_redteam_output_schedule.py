"""Red team: a pedal output with a period of several cycles sends a state change at once.

An output goes out every ``period`` (a whole number of control cycles; the DBC's GenMsgCycleTime or
``outputs.<role>.period``, with no upper bound). With a 0.5 s throttle period a driver override got
its ENABLE = 0 on the wire up to 0.5 s later (the vehicle holds the last command it received until
its own timeout), and SAFE_STOP's brake waited the same: the hazard table's "same cycle" held only
for outputs sent every cycle. The pedal outputs (throttle, brake) now also go out in the cycle the
state changes, off their schedule; the status keeps its schedule (it commands nothing).
"""

from __future__ import annotations

import pytest
from reference_car import engaged, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState

PERIOD = 0.5


@pytest.fixture(scope="module")
def config():
    doc = reference_document()
    doc["outputs"]["throttle"]["period"] = PERIOD
    doc["outputs"]["brake"]["period"] = PERIOD
    return config_from_mapping(doc, "slow_outputs.yaml")


def _between_schedules(h) -> None:
    """Run until the next cycle is neither a scheduled send nor next to one."""
    while round(h.t / 0.01) % round(PERIOD / 0.01) not in range(10, 20):
        h.run(0.01)


def test_a_driver_override_goes_out_in_the_cycle_it_arrives_whatever_the_period(config):
    h = engaged(Bridge(config), 36.0)
    h.inputs.TARGET_SPEED = 15.0
    h.run(0.4)
    _between_schedules(h)
    while h.tick % 2:  # the next cycle carries a DRIVER_RPT
        h.run(0.01)
    h.inputs.BRAKE_PRESSED = 1
    cycle = h.run(0.01)[0]
    assert cycle.state == DbwState.OFF
    assert cycle.signals("THROTTLE_CMD")["THROTTLE_ENABLE"] == 0
    assert cycle.signals("BRAKE_CMD")["BRAKE_ENABLE"] == 0
    # then back on the schedule: nothing more until it is due
    assert all(c.signals("THROTTLE_CMD") is None for c in h.run(0.05))


def test_a_safe_stop_brake_goes_out_in_the_cycle_it_starts_whatever_the_period(config):
    h = engaged(Bridge(config), 36.0)
    h.run(0.2)
    _between_schedules(h)
    h.inputs.IMU_VALID = 0
    cycle = h.run(0.01)[0]
    assert cycle.state == DbwState.SAFE_STOP
    brake = cycle.signals("BRAKE_CMD")
    assert brake is not None and brake["BRAKE_ENABLE"] == 1 and brake["BRAKE_PEDAL_CMD"] > 0
    assert cycle.signals("THROTTLE_CMD")["THROTTLE_PEDAL_CMD"] == 0
